// SOLOFusion as a whole (spec §3.12): it trains, it streams (the history the stream keeps is the one a fresh
// forward would be given), it restarts at a new scene from copies of the frame, and the paper config builds.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/losses/occupancy_losses.h"
#include "cvtocc/core/error.h"
#include "cvtocc/models/occupancy_network.h"
#include "cvtocc/models/solofusion_network.h"
#include "tiny_network.h"

namespace cvtocc {
namespace {

// A 25 x 25 x 4 grid and 64 x 96 images (1/16: 4 x 6, 1/4: 16 x 24), a short history (6 BEVs, 2 fused; stereo
// against t − 2) so that a few frames fill it.
GridConfig small_grid() {
  GridConfig g;
  g.voxel_size = {3.2, 3.2, 1.6};
  return g;
}

ModelConfig small_model() {
  ModelConfig m = testing::tiny_solofusion_model();
  m.solofusion.history_length = 6;
  m.solofusion.history_indices = {1, 4};
  m.solofusion.stereo.prev_step = 2;
  m.solofusion.bev_encoder_strides = {1, 1};  // 25 is odd
  return m;
}

struct Frame {
  torch::Tensor images, ego2img, ego2global;
};

// A drive forward at 1.5 m per frame with a slight turn; the images are random.
std::vector<Frame> drive(int n, uint64_t seed) {
  torch::manual_seed(static_cast<int64_t>(seed));
  std::vector<Frame> frames;
  for (int k = 0; k < n; ++k) {
    Frame f;
    f.images = torch::rand({5, 3, 64, 96}) * 255;
    f.ego2img = testing::waymo_rig_ego2img(96, 64);
    f.ego2global = torch::eye(4, torch::kFloat64);
    const double yaw = 0.03 * k;
    f.ego2global[0][0] = std::cos(yaw);
    f.ego2global[0][1] = -std::sin(yaw);
    f.ego2global[1][0] = std::sin(yaw);
    f.ego2global[1][1] = std::cos(yaw);
    f.ego2global[0][3] = 1.5 * k;
    f.ego2global[1][3] = 0.1 * k;
    frames.push_back(f);
  }
  return frames;
}

SoloFusionOutput run(SoloFusionNetworkImpl& net, const Frame& f, const SoloFusionHistory& h) {
  return net.forward(f.images, f.ego2img, 64, 96, f.ego2global, h);
}

// A SOLOFusion model config of the given parts, backbone and 16 classes.
ModelConfig solofusion_model(const SoloFusionConfig& parts, const BackboneConfig& backbone) {
  ModelConfig m;
  m.type = ModelType::SoloFusion;
  m.solofusion = parts;
  m.backbone = backbone;
  m.num_classes = 16;
  return m;
}

TEST(SoloFusion, BuildsAsItsOwnNetworkUnderTheOfficialNames) {
  const OccupancyModel model = make_occupancy_model(small_model(), small_grid());  // chosen by model.type
  ASSERT_NE(dynamic_cast<SoloFusionNetworkImpl*>(model.get()), nullptr);
  ASSERT_TRUE(model->trains_by_streaming());
  SoloFusionNetwork net(small_model(), small_grid());
  const auto params = net->named_parameters();
  for (const char* key : {"img_backbone.conv1.weight", "img_neck.deblocks.0.0.weight", "stereo_neck.deblocks.3.0.weight",
                          "img_view_transformer.depthnet.weight", "stereo.similarity_net.0.weight",
                          "pre_process_net.layers.0.0.conv1.weight", "embed.0.weight",
                          "history_fusion.history_keyframe_cat_conv.0.weight",
                          "img_bev_encoder_backbone.layers.1.0.downsample.weight",
                          "img_bev_encoder_neck.deblocks.1.0.weight", "pts_bbox_head.predicter.0.weight"}) {
    EXPECT_TRUE(params.contains(key)) << key;
  }
  EXPECT_FALSE(params.contains("pts_bbox_head.bev_embedding.weight"));
  EXPECT_EQ(params.size(), model->named_parameters().size());
  // Each network builds its own type only, with a message naming the type.
  EXPECT_THROW(OccupancyNetwork(small_model(), small_grid()), Error);
  EXPECT_THROW(SoloFusionNetwork(testing::tiny_model(), small_grid()), Error);
}

// The network is the module that train() and eval() set: its own is_training() and every part's follow them (it
// is no longer parts registered under another network, whose own flag stayed as it was built).
TEST(SoloFusion, IsTrainingFollowsTrainAndEval) {
  SoloFusionNetwork net(small_model(), small_grid());
  net->eval();
  EXPECT_FALSE(net->is_training());
  for (const auto& m : net->modules()) EXPECT_FALSE(m->is_training());
  net->train();
  EXPECT_TRUE(net->is_training());
  for (const auto& m : net->modules()) EXPECT_TRUE(m->is_training());
  net->train(false);
  EXPECT_FALSE(net->is_training());
}

TEST(SoloFusion, TinyModelLowersItsLossByAThirdInAFewSteps) {
  torch::manual_seed(7);
  SoloFusionNetwork net(small_model(), small_grid());
  net->train();
  OccupancyLossConfig loss_cfg;
  torch::optim::AdamW opt(net->parameters(), torch::optim::AdamWOptions(2e-3).weight_decay(0.01));
  const auto labels = testing::toy_labels();
  // The same frame again and again, streamed: the history fills with it as in a parked car.
  const auto frame = drive(1, 2)[0];
  SoloFusionHistory history;
  std::vector<double> losses;
  for (int step = 0; step < 8; ++step) {
    auto out = run(*net, frame, history);
    history = net->advance(history, out, frame.ego2img, frame.ego2global, "parked", step);
    losses.push_back(testing::overfit_step(opt, loss_cfg, out.network, labels));
    ASSERT_TRUE(std::isfinite(losses.back()));
  }
  EXPECT_LT(losses.back(), 0.7 * losses.front()) << losses.front() << " -> " << losses.back();
  // The history is detached: nothing in it holds a graph.
  for (const auto& b : history.bevs) EXPECT_FALSE(b.requires_grad());
  for (const auto& s : history.stereo_features) EXPECT_FALSE(s.requires_grad());
}

TEST(SoloFusion, StreamingEqualsAFreshForwardGivenTheSameHistoryByHand) {
  torch::manual_seed(3);
  SoloFusionNetwork net(small_model(), small_grid());
  net->eval();
  torch::NoGradGuard no_grad;
  const auto frames = drive(5, 4);
  // Stream frames 0..3 and keep what each gave.
  SoloFusionHistory h;
  std::vector<SoloFusionOutput> outs;
  for (int k = 0; k < 4; ++k) {
    outs.push_back(run(*net, frames[static_cast<size_t>(k)], h));
    h = net->advance(h, outs.back(), frames[static_cast<size_t>(k)].ego2img,
                                 frames[static_cast<size_t>(k)].ego2global, "drive", k);
  }
  const auto streamed = run(*net, frames[4], h);
  // The history of frame 4 by hand: entry i is frame 3 − i, and the slots before the scene's first frame hold
  // copies of frame 0 (6 BEVs: frames 3, 2, 1, 0, 0, 0; stereo 2 maps: frames 3, 2).
  SoloFusionHistory byhand;
  byhand.scene = "drive";
  for (int i = 0; i < 6; ++i) {
    const int k = std::max(3 - i, 0);
    byhand.bevs.push_back(outs[static_cast<size_t>(k)].bev.clone());
    byhand.bev_ego2global.push_back(frames[static_cast<size_t>(k)].ego2global.clone());
    byhand.ages.push_back(3 - k);  // frames before frame 3: 0, 1, 2, 3, 3, 3
  }
  for (int i = 0; i < 2; ++i) {
    const int k = 3 - i;
    byhand.stereo_features.push_back(outs[static_cast<size_t>(k)].stereo_features.clone());
    byhand.stereo_ego2img.push_back(frames[static_cast<size_t>(k)].ego2img.clone());
    byhand.stereo_ego2global.push_back(frames[static_cast<size_t>(k)].ego2global.clone());
  }
  SoloFusionNetwork fresh(small_model(), small_grid());
  {
    auto dst = fresh->named_parameters(), src = net->named_parameters();
    for (const auto& p : src) dst[p.key()].copy_(p.value());
    auto dbuf = fresh->named_buffers(), sbuf = net->named_buffers();
    for (const auto& b : sbuf) dbuf[b.key()].copy_(b.value());
  }
  fresh->eval();
  const auto direct = run(*fresh, frames[4], byhand);
  EXPECT_TRUE(torch::equal(direct.network.logits, streamed.network.logits));
  // And the history matters: without it (a new scene) frame 4 comes out otherwise.
  EXPECT_FALSE(torch::allclose(run(*fresh, frames[4], {}).network.logits, streamed.network.logits));
}

TEST(SoloFusion, ANewSceneFusesCopiesOfItsFirstFrame) {
  torch::manual_seed(5);
  SoloFusionNetwork net(small_model(), small_grid());
  net->eval();
  torch::NoGradGuard no_grad;
  const auto a = drive(3, 6), b = drive(1, 7);
  SoloFusionHistory h;
  for (int k = 0; k < 3; ++k) {
    const auto out = run(*net, a[static_cast<size_t>(k)], h);
    h = net->advance(h, out, a[static_cast<size_t>(k)].ego2img, a[static_cast<size_t>(k)].ego2global, "A", k);
  }
  ASSERT_TRUE(h.continued_by("A", 3));
  EXPECT_FALSE(h.continued_by("B", 0));
  EXPECT_TRUE(h.continued_by("A", 7));   // a gap in the frame numbers continues (as at test time)
  EXPECT_FALSE(h.continued_by("A", 0));  // an epoch that starts over in the same scene starts afresh
  EXPECT_FALSE(h.continued_by("A", 2));
  // Frame 0 of scene B after scene A = frame 0 of B on its own, = B with a history of its own copies.
  const auto first = run(*net, b[0], {});
  const auto copies = net->advance(h, first, b[0].ego2img, b[0].ego2global, "B", 0);
  ASSERT_EQ(copies.bevs.size(), 6u);
  for (const auto& x : copies.bevs) EXPECT_TRUE(torch::equal(x, first.bev));
  EXPECT_EQ(copies.ages, std::vector<int64_t>(6, 0));  // a new scene's copies are young
  EXPECT_EQ(copies.scene, "B");
  // The copies share one storage: the state holds one BEV and one stereo map, with one pose (the BEVs' and the
  // stereo maps' are the same tensor) and one set of the 5 cameras' ego2img.
  const int64_t one = first.bev.numel() * 4 + first.stereo_features.numel() * 4 + 16 * 8 + 5 * 16 * 8;
  EXPECT_EQ(copies.bytes(), one);
  EXPECT_GT(h.bytes(), 2 * one);
}

// The time channel is each fused BEV's true age (the authors' sweep time): a scene's first frame fuses copies of
// itself at age 0, and at frame k the entry s (0 = the previous frame) is min(s + 1, k) frames old; the entries
// before the scene's start are copies of frame 0, whose age grows with k. Today's code used a fixed k × 0.5.
TEST(SoloFusion, TheTimeChannelIsEachFusedBevsTrueAge) {
  torch::manual_seed(9);
  SoloFusionNetwork net(small_model(), small_grid());  // 6 BEVs kept, entries 1 and 4 fused
  net->eval();
  torch::NoGradGuard no_grad;
  const auto frames = drive(8, 10);
  SoloFusionHistory h;
  for (int k = 0; k < 8; ++k) {
    const auto ages = net->fused_ages(h);
    EXPECT_EQ(ages, (std::vector<int64_t>{std::min(2, k), std::min(5, k)})) << "frame " << k;
    const auto out = run(*net, frames[static_cast<size_t>(k)], h);
    h = net->advance(h, out, frames[static_cast<size_t>(k)].ego2img,
                                 frames[static_cast<size_t>(k)].ego2global, "drive", k);
  }
  // The fusion sees them: changing only the stored ages changes the output.
  auto older = h;
  for (auto& a : older.ages) a += 3;
  EXPECT_FALSE(torch::equal(run(*net, frames[7], h).network.logits, run(*net, frames[7], older).network.logits));
  auto missing = h;
  missing.ages.pop_back();
  EXPECT_THROW(run(*net, frames[7], missing), c10::Error);
}

// The stereo's hypotheses sit at the bins' centres (the authors' `depth_bins + dbound[2] / 2`), the mono frustum
// at their starts.
TEST(SoloFusion, StereoHypothesesSitAtTheBinsCentres) {
  SoloFusionNetwork net(small_model(), small_grid());
  const auto& b = small_model().solofusion.view_transformer.depth_bins;  // [2, 58) in steps of 2
  const auto d = net->stereo_depths();
  ASSERT_EQ(d.size(0), 28);
  for (int64_t i : {0, 1, 27}) {
    EXPECT_DOUBLE_EQ(d[i].item<double>(), b[0] + (static_cast<double>(i) + 0.5) * b[2]) << i;
    EXPECT_DOUBLE_EQ(net->img_view_transformer->bin_depths()[i].item<double>(),
                     b[0] + static_cast<double>(i) * b[2]);
  }
}

// The stereo neck ends with the authors' final_conv after the concatenation: 3x3 to half the width, BN, ReLU,
// 1x1 to the stereo width; and the paper config's BEV neck takes the fused BEV itself beside the encoder's three
// stages (backbone_output_ids [-1, 0, 1, 2]: inputs 160, 160, 320, 640 at strides 1, 2, 4, 8, 64 channels each).
// The defaults keep the first build (no final_conv, the stages alone) so that older configs mean what they meant.
TEST(SoloFusion, StereoNeckFinalConvAndThePaperBevNeckInputs) {
  SoloFusionNetwork net(small_model(), small_grid());
  const auto p = net->named_parameters();
  ASSERT_TRUE(p.contains("stereo_neck.final_conv.0.weight"));
  EXPECT_EQ(p["stereo_neck.final_conv.0.weight"].sizes(), (std::vector<int64_t>{32, 64, 3, 3}));
  EXPECT_EQ(p["stereo_neck.final_conv.1.weight"].sizes(), (std::vector<int64_t>{32}));
  EXPECT_EQ(p["stereo_neck.final_conv.3.weight"].sizes(), (std::vector<int64_t>{16, 32, 1, 1}));
  EXPECT_FALSE(p.contains("stereo_neck.final_conv.0.bias"));
  EXPECT_EQ(p["stereo_neck.deblocks.3.0.weight"].sizes(), (std::vector<int64_t>{512, 16, 8, 8}));  // the tiny stage 3

  SoloFusionConfig paper;  // the defaults and configs/solofusion_waymo.yaml's three keys
  paper.stereo_neck_channels = {64, 64, 64, 64};
  paper.bev_encoder_output_ids = {-1, 0, 1, 2};
  paper.bev_neck_channels = {64, 64, 64, 64};
  BackboneConfig resnet50;  // the stage widths of ResNet-101 (256 ... 2048) at less cost to build
  resnet50.depth = 50;
  resnet50.out_indices = {0, 1, 2, 3};
  resnet50.dcn_stages = {0, 0, 0, 0};
  SoloFusionNetwork sf(solofusion_model(paper, resnet50), GridConfig{});  // 200 x 200 x 16
  const auto q = sf->named_parameters();
  const std::vector<std::vector<int64_t>> neck = {{160, 64, 1, 1}, {160, 64, 2, 2}, {320, 64, 4, 4}, {640, 64, 8, 8}};
  for (size_t i = 0; i < neck.size(); ++i) {
    EXPECT_EQ(q["img_bev_encoder_neck.deblocks." + std::to_string(i) + ".0.weight"].sizes(), neck[i]) << i;
  }
  EXPECT_EQ(q["stereo_neck.final_conv.0.weight"].sizes(), (std::vector<int64_t>{128, 256, 3, 3}));
  EXPECT_EQ(q["stereo_neck.final_conv.3.weight"].sizes(), (std::vector<int64_t>{64, 128, 1, 1}));
  EXPECT_EQ(sf->img_bev_encoder_neck->out_channels(), 256);
  SoloFusionNetwork first(solofusion_model(SoloFusionConfig{}, resnet50), GridConfig{});
  const auto f = first->named_parameters();
  EXPECT_FALSE(f.contains("stereo_neck.final_conv.0.weight"));
  EXPECT_EQ(f["stereo_neck.deblocks.0.0.weight"].sizes(), (std::vector<int64_t>{256, 16, 1, 1}));
  EXPECT_EQ(f["img_bev_encoder_neck.deblocks.0.0.weight"].sizes(), (std::vector<int64_t>{160, 128, 2, 2}));
}

TEST(SoloFusion, RejectsAHistoryOfTheWrongLengthAndAnImageOffTheStrides) {
  SoloFusionNetwork net(small_model(), small_grid());
  net->eval();
  torch::NoGradGuard no_grad;
  const auto f = drive(1, 8)[0];
  auto out = run(*net, f, {});
  auto h = net->advance({}, out, f.ego2img, f.ego2global, "s", 0);
  h.bevs.pop_back();
  EXPECT_THROW(run(*net, f, h), c10::Error);
  // An image size the necks' maps are not 1/16 and 1/4 of (the frustum would sit off the pixels).
  EXPECT_THROW(net->forward(f.images, f.ego2img, 60, 96, f.ego2global, {}), c10::Error);
}

TEST(SoloFusion, InferenceFastPathsMatchThePlainPaths) {
  // Float64, eval mode, no gradient: the backbone's folded BatchNorm and channels-last layout, the head's folded
  // ConvModules, against the plain paths.
  torch::manual_seed(9);
  SoloFusionNetwork net(small_model(), small_grid());
  net->to(torch::kFloat64);
  net->eval();
  torch::NoGradGuard no_grad;
  auto frames = drive(2, 10);
  for (auto& f : frames) f.images = f.images.to(torch::kFloat64);
  auto stream = [&](bool fast) {
    net->set_fast_paths(fast);
    SoloFusionHistory h;
    torch::Tensor last;
    for (int k = 0; k < 2; ++k) {
      const auto out = run(*net, frames[static_cast<size_t>(k)], h);
      h = net->advance(h, out, frames[static_cast<size_t>(k)].ego2img, frames[static_cast<size_t>(k)].ego2global, "s", k);
      last = out.network.logits;
    }
    return last;
  };
  const auto fast = stream(true), plain = stream(false);
  EXPECT_EQ(fast.scalar_type(), torch::kFloat64);
  EXPECT_LT((fast - plain).abs().max().item<double>(), 1e-9 * std::max(1.0, plain.abs().max().item<double>()));
}

}  // namespace
}  // namespace cvtocc
