// The parts of the SOLOFusion baseline (spec §3.12): necks, BEV ResNet, the LSS view transformer's frustum
// and splat, the occupancy head's z-major split, the long-term fusion's warp, the stereo hypotheses.
#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/geometry/rigid_transform.h"
#include "cvtocc/models/backbone/bevdet_resnet.h"
#include "cvtocc/models/decoder/solo_occupancy_head.h"
#include "cvtocc/models/fusion/long_term_bev_fusion.h"
#include "cvtocc/models/neck/second_fpn.h"
#include "cvtocc/models/stereo/depth_hypotheses.h"
#include "cvtocc/models/stereo/short_term_stereo.h"
#include "cvtocc/models/view_transformer/lss_view_transformer.h"

namespace cvtocc {
namespace {

using I = std::vector<int64_t>;
using R = std::vector<double>;
bool has_name(const torch::nn::Module& m, const std::string& key) {
  for (const auto& p : m.named_parameters()) if (p.key() == key) return true;
  for (const auto& b : m.named_buffers()) if (b.key() == key) return true;
  return false;
}

// 32 x 32 m, 1 m cells: 32 x 32 BEV.
VoxelGrid small_grid() {
  GridConfig g;
  g.point_cloud_range = {-16.0, -16.0, -1.0, 16.0, 16.0, 3.0};
  g.voxel_size = {1.0, 1.0, 1.0};
  return VoxelGrid(g);
}

// A pinhole camera at ego (0, 0, 1.5) looking along +x (image right = −y, image down = −z), focal f, principal
// point (cx, cy): ego2img = K · ego2cam.
torch::Tensor forward_camera(double f, double cx, double cy) {
  auto m = torch::zeros({4, 4}, torch::kFloat64);
  // cam x = −y, cam y = −(z − 1.5), cam z = x.
  m[0][1] = -1.0;
  m[1][2] = -1.0;
  m[1][3] = 1.5;
  m[2][0] = 1.0;
  m[3][3] = 1.0;
  auto K = torch::eye(4, torch::kFloat64);
  K[0][0] = f;
  K[1][1] = f;
  K[0][2] = cx;
  K[1][2] = cy;
  return torch::matmul(K, m);
}

TEST(SecondFPN, BringsEveryLevelToOneStrideAndConcatenates) {
  SecondFPN neck(I{8, 16, 32, 64}, I{4, 4, 4, 4}, R{0.25, 0.5, 1.0, 2.0});
  const auto out = neck->forward({torch::randn({2, 8, 16, 24}), torch::randn({2, 16, 8, 12}), torch::randn({2, 32, 4, 6}),
                                  torch::randn({2, 64, 2, 3})});
  EXPECT_EQ(out.sizes(), (std::vector<int64_t>{2, 16, 4, 6}));
  EXPECT_EQ(neck->out_channels(), 16);
  EXPECT_TRUE(has_name(*neck, "deblocks.0.0.weight"));  // the stride-4 conv
  EXPECT_TRUE(has_name(*neck, "deblocks.3.1.running_var"));
  EXPECT_EQ(neck->named_parameters()["deblocks.0.0.weight"].sizes(), (std::vector<int64_t>{4, 8, 4, 4}));
  EXPECT_EQ(neck->named_parameters()["deblocks.3.0.weight"].sizes(), (std::vector<int64_t>{64, 4, 2, 2}));  // transposed
  EXPECT_THROW(SecondFPN(I{8}, I{4}, R{0.3}), c10::Error);
}

TEST(BEVDetResNet, StagesStridesAndNames) {
  BEVDetResNet net(10, I{2, 2, 2}, I{12, 24, 48}, I{2, 2, 2});
  const auto outs = net->forward(torch::randn({1, 10, 16, 16}));
  ASSERT_EQ(outs.size(), 3u);
  EXPECT_EQ(outs[0].sizes(), (std::vector<int64_t>{1, 12, 8, 8}));
  EXPECT_EQ(outs[2].sizes(), (std::vector<int64_t>{1, 48, 2, 2}));
  EXPECT_TRUE(has_name(*net, "layers.0.0.downsample.weight"));
  EXPECT_TRUE(has_name(*net, "layers.0.0.downsample.bias"));  // a plain conv with bias
  EXPECT_FALSE(has_name(*net, "layers.0.1.downsample.weight"));
  EXPECT_TRUE(has_name(*net, "layers.2.1.bn2.running_mean"));
  EXPECT_EQ(net->named_parameters()["layers.1.0.conv1.weight"].sizes(), (std::vector<int64_t>{24, 12, 3, 3}));
}

ViewTransformerConfig small_view_config() {
  ViewTransformerConfig c;
  c.depth_bins = {1.0, 9.0, 1.0};  // 8 bins at 1, 2, ..., 8 m
  c.channels = 6;
  c.downsample = 4;
  c.z_range = {-5.0, 5.0};
  c.depth_channels = 8;
  c.depth_blocks = 1;
  return c;
}

TEST(LSSViewTransformer, FrustumPointsProjectBackToTheirPixelCentresAtTheirDepth) {
  const auto grid = small_grid();
  LSSViewTransformer vt(16, small_view_config(), grid);
  ASSERT_EQ(vt->bin_depths().size(0), 8);
  EXPECT_DOUBLE_EQ(vt->bin_depths()[7].item<double>(), 8.0);
  const auto ego2img = torch::stack({forward_camera(20.0, 16.0, 12.0), forward_camera(10.0, 15.0, 11.0)});
  const int64_t h = 6, w = 8;  // a 24 x 32 image at stride 4
  const auto p = vt->frustum_points(ego2img, h, w);  // (2, 8, 6, 8, 3)
  ASSERT_EQ(p.sizes(), (std::vector<int64_t>{2, 8, h, w, 3}));
  for (int64_t n = 0; n < 2; ++n) {
    const auto hom = torch::cat({p[n], torch::ones({8, h, w, 1}, torch::kFloat64)}, -1);
    const auto img = torch::einsum("ij,dhwj->dhwi", {ego2img[n], hom});
    const auto d = img.select(-1, 2);
    EXPECT_LT((d - vt->bin_depths().view({8, 1, 1})).abs().max().item<double>(), 1e-9);
    const auto u = img.select(-1, 0) / d, v = img.select(-1, 1) / d;
    const auto uc = (torch::arange(w, torch::kFloat64) + 0.5) * 4.0, vc = (torch::arange(h, torch::kFloat64) + 0.5) * 4.0;
    EXPECT_LT((u - uc.view({1, 1, w})).abs().max().item<double>(), 1e-9);
    EXPECT_LT((v - vc.view({1, h, 1})).abs().max().item<double>(), 1e-9);
  }
  // The ray through the principal point of camera 0 (16, 12): feature pixel (2, 3)'s centre is (14, 10), so
  // the point at depth 5 sits at ego x = 5, y = (16 − 14) · 5 / 20 = 0.5, z = 1.5 + (12 − 10) · 5 / 20 = 2.
  const auto q = p[0][4][2][3];
  EXPECT_NEAR(q[0].item<double>(), 5.0, 1e-12);
  EXPECT_NEAR(q[1].item<double>(), 0.5, 1e-12);
  EXPECT_NEAR(q[2].item<double>(), 2.0, 1e-12);
  // Its cell: i = floor((5 + 16) / 1) = 21, j = floor((0.5 + 16) / 1) = 16 -> 16 · 32 + 21.
  const auto cells = vt->frustum_cells(ego2img, h, w);
  EXPECT_EQ(cells[0][4][2][3].item<int64_t>(), 16 * 32 + 21);
}

TEST(LSSViewTransformer, CellsOutsideTheBevAndItsZBinAreMinusOne) {
  auto cfg = small_view_config();
  cfg.depth_bins = {1.0, 41.0, 1.0};  // out to 40 m: beyond the 16 m grid
  cfg.z_range = {0.0, 2.0};
  const auto grid = small_grid();
  LSSViewTransformer vt(16, cfg, grid);
  const auto ego2img = forward_camera(20.0, 16.0, 12.0).unsqueeze(0);
  const auto p = vt->frustum_points(ego2img, 6, 8);
  const auto cells = vt->frustum_cells(ego2img, 6, 8);
  const auto x = p.select(-1, 0), y = p.select(-1, 1), z = p.select(-1, 2);
  const auto inside = (x >= -16) & (x < 16) & (y >= -16) & (y < 16) & (z >= 0) & (z < 2);
  EXPECT_TRUE(torch::equal(cells >= 0, inside));
  EXPECT_GT(inside.sum().item<int64_t>(), 0);
  EXPECT_GT((~inside).sum().item<int64_t>(), 0);
  EXPECT_EQ(cells.max().item<int64_t>() < 32 * 32, true);
}

TEST(LSSViewTransformer, SplatPutsAOneHotDepthsContextInItsCell) {
  const auto grid = small_grid();
  LSSViewTransformer vt(16, small_view_config(), grid);
  const auto ego2img = forward_camera(20.0, 16.0, 12.0).unsqueeze(0);
  const auto cells = vt->frustum_cells(ego2img, 6, 8);
  // Only pixel (2, 3) has context (channel c = c + 1) and all its probability in bin 4 (depth 5).
  auto depth = torch::zeros({1, 8, 6, 8});
  depth[0][4][2][3] = 1.0;
  auto context = torch::zeros({1, 6, 6, 8});
  context.select(2, 2).select(2, 3).copy_(torch::arange(1, 7, torch::kFloat32).view({1, 6}));
  const auto bev = vt->splat(depth, context, cells);  // (6, 32, 32)
  ASSERT_EQ(bev.sizes(), (std::vector<int64_t>{6, 32, 32}));
  EXPECT_TRUE(torch::equal(bev.select(1, 16).select(1, 21), torch::arange(1, 7, torch::kFloat32)));
  EXPECT_EQ(bev.sum().item<double>(), 21.0);
}

TEST(LSSViewTransformer, ForwardShapesAndTheDepthBranchNames) {
  const auto grid = small_grid();
  LSSViewTransformer vt(16, small_view_config(), grid);
  const auto ego2img = torch::stack({forward_camera(20.0, 16.0, 12.0), forward_camera(10.0, 15.0, 11.0)});
  const auto out = vt->forward(torch::randn({2, 16, 6, 8}), ego2img, 24, 32);
  EXPECT_EQ(out.depth_logits.sizes(), (std::vector<int64_t>{2, 8, 6, 8}));
  EXPECT_EQ(out.context.sizes(), (std::vector<int64_t>{2, 6, 6, 8}));
  for (const char* key : {"se.input_conv.weight", "se.fc.0.running_mean", "se.fc.1.weight",
                          "extra_depthnet.layers.0.0.conv1.weight", "dcn.0.weight", "dcn.0.conv_offset.weight",
                          "dcn.1.weight", "depthnet.weight", "featnet.weight"}) {
    EXPECT_TRUE(has_name(*vt, key)) << key;
  }
  EXPECT_EQ(vt->named_parameters()["se.fc.1.weight"].sizes(), (std::vector<int64_t>{8, 12}));
  const auto params = LSSViewTransformerImpl::camera_parameters(ego2img, 24, 32);
  EXPECT_EQ(params.sizes(), (std::vector<int64_t>{2, 12}));
  EXPECT_FLOAT_EQ(params[0][0].item<float>(), static_cast<float>(ego2img[0][0][0].item<double>() / 32.0));
}

TEST(SoloOccupancyHead, SplitsTheChannelsZMajor) {
  DecoderConfig cfg;
  cfg.conv_num = 1;
  cfg.aspp_dilations = {1, 2};
  cfg.pillar_h = 2;  // E = 12 -> 24 = Z 4 x F 6
  SoloOccupancyHead head(12, 4, 5, cfg);
  EXPECT_EQ(head->voxel_channels(), 6);
  // Channel k = z·F + c holds 100·z + c at every cell.
  const auto k = torch::arange(24, torch::kFloat32);
  const auto value = (torch::floor(k / 6) * 100 + torch::fmod(k, 6)).view({1, 24, 1, 1}).expand({1, 24, 3, 7});
  const auto v = head->voxel_features(value.contiguous());  // (W 7, H 3, Z 4, F 6)
  ASSERT_EQ(v.sizes(), (std::vector<int64_t>{7, 3, 4, 6}));
  for (int64_t z = 0; z < 4; ++z) {
    for (int64_t c = 0; c < 6; ++c) EXPECT_EQ(v[5][1][z][c].item<float>(), static_cast<float>(100 * z + c));
  }
  const auto logits = head->forward(torch::randn({1, 12, 3, 7}));
  EXPECT_EQ(logits.sizes(), (std::vector<int64_t>{7, 3, 4, 5}));
  EXPECT_EQ(head->named_parameters()["predicter.0.weight"].sizes(), (std::vector<int64_t>{3, 6}));  // F / 2
  EXPECT_THROW(SoloOccupancyHead(12, 5, 5, cfg), c10::Error);  // 24 channels do not split over 5 voxels
}

TEST(LongTermBevFusion, AHistoryBevLandsWhereTheEgoMotionPutsIt) {
  const auto grid = small_grid();
  // A static hot cell at history cell (i, j) = (20, 9). The ego has since driven 3 m forward (+x) and 2 m left
  // (+y): the current frame sees the cell 3 cells back and 2 cells right, at (17, 7).
  auto hist = torch::zeros({1, 2, 32, 32});
  hist[0][0][9][20] = 1.0;
  hist[0][1][9][20] = -2.0;
  const auto past = torch::eye(4, torch::kFloat64).unsqueeze(0);
  const auto now = RigidTransform::translation({3.0, 2.0, 0.0}).to_tensor();
  const auto warped = warp_bev_history(hist, past, now, grid);
  // (The grid is float32, as grid_sample takes it: a cell centre lands within 1e-5 of a cell of its map.)
  EXPECT_NEAR(warped[0][0][7][17].item<float>(), 1.0f, 1e-5);
  EXPECT_NEAR(warped[0][1][7][17].item<float>(), -2.0f, 2e-5);
  EXPECT_NEAR(warped.abs().sum().item<float>(), 3.0f, 3e-5);
  // The same pose: the identity.
  EXPECT_LT((warp_bev_history(hist, past, torch::eye(4, torch::kFloat64), grid) - hist).abs().max().item<float>(), 1e-5);
  // A quarter turn to the left (yaw +90°) about the ego origin: what was ahead (+x) is now to the right (−y).
  // Cell (20, 16) (x = 4.5, y = 0.5) -> current (x, y) = (0.5, −4.5): cell (16, 11).
  auto ahead = torch::zeros({1, 1, 32, 32});
  ahead[0][0][16][20] = 1.0;
  const auto turned = RigidTransform::from_yaw(M_PI / 2).to_tensor();
  const auto w = warp_bev_history(ahead, past, turned, grid);
  EXPECT_NEAR(w[0][0][11][16].item<float>(), 1.0f, 1e-5);
  EXPECT_NEAR(w.sum().item<float>(), 1.0f, 1e-5);
}

TEST(LongTermBevFusion, FusesTheTimedMapsIntoTheOutputWidth) {
  LongTermBevFusion fusion(4, 3, 6, 0.5);
  const auto out = fusion->forward(torch::randn({1, 4, 5, 7}), torch::randn({2, 4, 5, 7}), {1, 2});
  EXPECT_EQ(out.sizes(), (std::vector<int64_t>{1, 6, 5, 7}));
  EXPECT_EQ(fusion->named_parameters()["history_keyframe_time_conv.0.weight"].sizes(), (std::vector<int64_t>{4, 5, 1, 1}));
  EXPECT_EQ(fusion->named_parameters()["history_keyframe_cat_conv.0.weight"].sizes(), (std::vector<int64_t>{6, 12, 1, 1}));
  // The time channel, through forward: with the time conv passing only the time input (weight 1) to channel 3
  // and the cat conv passing channel 3 of map k to output k, output k is map k's age · 0.5 (0 for the current
  // map; two BatchNorms of a fresh module in eval mode divide by 1 + ε).
  LongTermBevFusion fresh(4, 3, 6, 0.5);
  fresh->eval();
  torch::NoGradGuard no_grad;
  auto& time_conv = *fresh->history_keyframe_time_conv[0]->as<torch::nn::Conv2dImpl>();
  time_conv.weight.zero_();
  time_conv.bias.zero_();
  time_conv.weight[3][4].fill_(1.0);
  auto& cat_conv = *fresh->history_keyframe_cat_conv[0]->as<torch::nn::Conv2dImpl>();
  cat_conv.weight.zero_();
  cat_conv.bias.zero_();
  for (int64_t k = 0; k < 3; ++k) cat_conv.weight[k][k * 4 + 3].fill_(1.0);
  const auto fused = fresh->forward(torch::randn({1, 4, 5, 7}), torch::randn({2, 4, 5, 7}), {3, 7});
  const std::vector<double> ages = {0, 3, 7};
  for (int64_t k = 0; k < 3; ++k) {
    EXPECT_NEAR(fused[0][k][2][3].item<float>(), 0.5 * ages[static_cast<size_t>(k)] / (1.0 + 1e-5), 1e-6) << k;
  }
  EXPECT_EQ(fused[0][4].abs().sum().item<float>(), 0.0f);
  EXPECT_THROW(fusion->forward(torch::randn({1, 4, 5, 7}), torch::randn({3, 4, 5, 7}), {1, 2, 3}), c10::Error);
  EXPECT_THROW(fusion->forward(torch::randn({1, 4, 5, 7}), torch::randn({2, 4, 5, 7}), {1}), c10::Error);
}

TEST(DepthHypotheses, AHandWorkedCase) {
  // Ten bins; mass 0.5 at bin 3, 0.3 at bin 4, 0.2 at bin 8; σ = 1 bin.
  auto prob = torch::zeros({1, 10, 1, 1}, torch::kFloat64);
  prob[0][3][0][0] = 0.5;
  prob[0][4][0][0] = 0.3;
  prob[0][8][0][0] = 0.2;
  // b1 = 3; bin 4 keeps 0.3 · (1 − e^−½) = 0.118, bin 8 keeps 0.2 · (1 − e^−12.5) ≈ 0.2 -> b2 = 8; then b3 = 4.
  const auto b = sample_depth_hypotheses(prob, 3, 1.0);
  ASSERT_EQ(b.sizes(), (std::vector<int64_t>{1, 3, 1, 1}));
  EXPECT_EQ(b[0][0][0][0].item<int64_t>(), 3);
  EXPECT_EQ(b[0][1][0][0].item<int64_t>(), 8);
  EXPECT_EQ(b[0][2][0][0].item<int64_t>(), 4);
  // With σ = 3 bins bin 4 falls to 0.3 · (1 − e^−1/18) = 0.016 and bin 5 (empty) stays empty: still 3, 8, 4.
  // A wide σ suppresses the neighbours of a peak harder than far bins: a smooth distribution yields spread bins.
  const auto smooth = torch::softmax(-torch::pow(torch::arange(20, torch::kFloat64) - 7.0, 2) / 8.0, 0).view({1, 20, 1, 1});
  const auto s = sample_depth_hypotheses(smooth, 3, 2.0);
  EXPECT_EQ(s[0][0][0][0].item<int64_t>(), 7);
  // The next two are on either side of 7, at least two bins away.
  const auto b2 = s[0][1][0][0].item<int64_t>(), b3 = s[0][2][0][0].item<int64_t>();
  EXPECT_GE(std::abs(b2 - 7), 2);
  EXPECT_GE(std::abs(b3 - 7), 2);
  EXPECT_LT((b2 - 7) * (b3 - 7), 0);
  EXPECT_THROW(sample_depth_hypotheses(prob, 11, 1.0), c10::Error);
}

TEST(ShortTermStereo, InterpolatesTheHypothesisCostsOntoTheBins) {
  // Hypotheses at bins 2, 6, 4 (drawn in that order) with costs 1, 3, 0: sorted (2: 1), (4: 0), (6: 3).
  const auto costs = torch::tensor({1.0, 3.0, 0.0}, torch::kFloat64).view({1, 3, 1, 1});
  const auto bins = torch::tensor({2, 6, 4}, torch::kInt64).view({1, 3, 1, 1});
  const auto out = interpolate_onto_bins(costs, bins, 8).view(-1);
  // Zero below the first hypothesis and above the last (the authors' interp_zeroends), exact at both ends.
  const std::vector<double> expected = {0.0, 0.0, 1.0, 0.5, 0.0, 1.5, 3.0, 0.0};
  for (int64_t b = 0; b < 8; ++b) EXPECT_NEAR(out[b].item<double>(), expected[static_cast<size_t>(b)], 1e-12) << b;
}

TEST(ShortTermStereo, SamplingFollowsTheEgoMotion) {
  const auto cam = forward_camera(20.0, 16.0, 12.0).unsqueeze(0);  // a 32 x 24 image, stride 4: 8 x 6
  // Stereo pixel (row 1, col 2): centre (10, 6) at depth 5 is ego (5, (16 − 10)·5/20, 1.5 + (12 − 6)·5/20) =
  // (5, 1.5, 3). The earlier ego stood 1 m behind: there the point is (6, 1.5, 3), seen at
  // u = 16 − 20·1.5/6 = 11, v = 12 − 20·1.5/6 = 7.
  auto depths = torch::full({1, 1, 6, 8}, 5.0, torch::kFloat64);
  const auto cur2prev = RigidTransform::translation({1.0, 0.0, 0.0}).to_tensor();
  const auto s = stereo_sampling(depths, cam, cam[0], cur2prev, 4, 24, 32);
  ASSERT_EQ(s.grid.sizes(), (std::vector<int64_t>{6, 8, 2}));
  EXPECT_NEAR(s.grid[1][2][0].item<float>(), 11.0 / 16.0 - 1.0, 1e-6);
  EXPECT_NEAR(s.grid[1][2][1].item<float>(), 7.0 / 12.0 - 1.0, 1e-6);
  EXPECT_TRUE(s.valid[0][0][1][2].item<bool>());
  // No motion: every pixel samples its own centre.
  const auto same = stereo_sampling(depths, cam, cam[0], torch::eye(4, torch::kFloat64), 4, 24, 32);
  EXPECT_NEAR(same.grid[3][5][0].item<float>(), 22.0 / 16.0 - 1.0, 1e-6);
  EXPECT_NEAR(same.grid[3][5][1].item<float>(), 14.0 / 12.0 - 1.0, 1e-6);
  EXPECT_TRUE(same.valid.all().item<bool>());
  // A camera looking backwards sees none of it.
  const auto back = torch::matmul(forward_camera(20.0, 16.0, 12.0), RigidTransform::from_yaw(M_PI).to_tensor());
  EXPECT_FALSE(stereo_sampling(depths, cam, back, torch::eye(4, torch::kFloat64), 4, 24, 32).valid.any().item<bool>());
}

TEST(ShortTermStereo, CorrelationOfAFrameWithItselfIsTheGroupNorms) {
  StereoConfig cfg;
  cfg.groups = 2;
  cfg.channels = 6;
  cfg.hypotheses = 3;
  ShortTermStereo stereo(cfg);
  const auto cam = forward_camera(20.0, 16.0, 12.0).unsqueeze(0);
  const auto f = torch::nn::functional::normalize(torch::randn({1, 6, 6, 8}, torch::kFloat64),
                                                  torch::nn::functional::NormalizeFuncOptions().dim(1));
  const auto depths = torch::rand({1, 3, 6, 8}, torch::kFloat64) * 20 + 2;
  const auto corr = stereo->correlation(depths, f, cam, f, cam, torch::eye(4, torch::kFloat64), 24, 32);
  ASSERT_EQ(corr.sizes(), (std::vector<int64_t>{1, 2, 3, 6, 8}));
  const auto norms = f.view({1, 2, 3, 6, 8}).pow(2).sum(2).unsqueeze(2);  // (1, 2, 1, 6, 8)
  EXPECT_LT((corr - norms).abs().max().item<double>(), 1e-6);
}

TEST(ShortTermStereo, ForwardGivesLogitsOverTheBinsAndGradientsToTheCurrentFeaturesOnly) {
  StereoConfig cfg;
  cfg.groups = 2;
  cfg.channels = 6;
  cfg.hypotheses = 3;
  cfg.sigma_bins = 1.0;
  ShortTermStereo stereo(cfg);
  const auto cams = torch::stack({forward_camera(20.0, 16.0, 12.0), forward_camera(18.0, 15.0, 12.5)});
  const auto mono = torch::randn({2, 8, 3, 4});  // 1/8 of a 24 x 32 image
  auto cur = torch::randn({2, 6, 6, 8}).requires_grad_();
  const auto prev = torch::randn({2, 6, 6, 8});
  const auto bins = torch::arange(8, torch::kFloat64) + 1.0;
  const auto cur2prev = RigidTransform::translation({0.5, 0.0, 0.0}).to_tensor();
  const auto logits = stereo->forward(mono, bins, cur, cams, prev, cams, cur2prev, 24, 32);
  ASSERT_EQ(logits.sizes(), mono.sizes());
  logits.pow(2).sum().backward();
  ASSERT_TRUE(cur.grad().defined());
  EXPECT_GT(cur.grad().abs().sum().item<double>(), 0.0);
  EXPECT_TRUE(stereo->named_parameters()["similarity_net.6.weight"].grad().defined());
  EXPECT_EQ(stereo->named_parameters()["similarity_net.0.weight"].sizes(), (std::vector<int64_t>{16, 2, 1, 1, 1}));
}

}  // namespace
}  // namespace cvtocc
