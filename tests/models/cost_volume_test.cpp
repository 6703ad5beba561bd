#include "cvtocc/models/fusion/cost_volume.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/geometry/rigid_transform.h"
#include "cvtocc/ops/cost_volume_sampling.h"
#include "cvtocc/synth/occupancy_labels.h"
#include "cvtocc/synth/scene_generator.h"

namespace cvtocc {
namespace {

CostVolumeOptions small_options() {
  CostVolumeOptions o;
  o.grid.point_cloud_range = {-4.5, -3.5, -1.0, 4.5, 3.5, 1.5};
  o.grid.voxel_size = {1.0, 1.0, 0.5};
  o.channels = 2;
  o.slots = 3;
  o.scales = {0.9, 1.0, 1.1};
  o.plan = {4, 8, 6, 5};
  return o;
}

TEST(CostVolume, BevVolumeChannelOrder) {
  // Volume(x = w, y = h, z, c) = BEV[q = h·W + w, e = c·Z + z].
  const auto bev = torch::arange(2 * 7 * 9 * 10, torch::kFloat64).view({2, 63, 10});
  const auto vol = bev_to_volume(bev, 2, 5, 7, 9);
  EXPECT_EQ(vol.sizes(), (std::vector<int64_t>{2, 2, 5, 7, 9}));
  EXPECT_EQ(vol[1][1][3][4][6].item<double>(), bev[1][4 * 9 + 6][1 * 5 + 3].item<double>());
  EXPECT_TRUE(torch::equal(volume_to_bev(vol), bev));
}

TEST(CostVolume, RelativeTransformsWarpCurrentPointsIntoEachFrame) {
  const auto p0 = RigidTransform::from_yaw(0.2, {10, 3, 0}), p1 = RigidTransform::from_yaw(0.3, {12, 4, 0});
  const auto m = relative_transforms(torch::stack({p0.to_tensor(), p1.to_tensor()}));
  EXPECT_TRUE(torch::allclose(m[1], torch::eye(4, torch::kFloat64)));
  // inv(P_0) · P_1 maps a current-ego point into frame 0's ego frame.
  const Vec3 q = (p0.inverse() * p1).apply({1, 2, 0.5});
  const auto h = torch::matmul(m[0], torch::tensor({1.0, 2.0, 0.5, 1.0}, torch::kFloat64));
  EXPECT_NEAR(h[0].item<double>(), q.x, 1e-12);
  EXPECT_NEAR(h[1].item<double>(), q.y, 1e-12);
}

TEST(CostVolume, GatesTheCurrentVolumeAndReturnsRefineLogits) {
  torch::manual_seed(1);
  CostVolumeFusion fusion(small_options());
  const auto bev = torch::randn({2, 63, 10});
  const auto poses = torch::stack({RigidTransform::from_yaw(0.1, {0.5, 0.2, 0}).to_tensor(), torch::eye(4, torch::kFloat64)});
  fusion->eval();
  const auto out = fusion->forward(bev, poses);
  ASSERT_EQ(out.bev.sizes(), (std::vector<int64_t>{63, 10}));
  ASSERT_EQ(out.refine_logits.sizes(), (std::vector<int64_t>{9, 7, 5, 2}));
  // bev_fused[q, c·Z + z] = bev_t[q, c·Z + z] · sigmoid(refine[w, h, z, 1]).
  const int64_t w = 6, h = 4, z = 3, c = 1;
  const double gate = torch::sigmoid(out.refine_logits[w][h][z][1]).item<double>();
  EXPECT_NEAR(out.bev[h * 9 + w][c * 5 + z].item<double>(), bev[1][h * 9 + w][c * 5 + z].item<double>() * gate, 1e-6);
  // One frame: passes through, no refine logits.
  const auto single = fusion->forward(bev.narrow(0, 1, 1), poses.narrow(0, 1, 1));
  EXPECT_TRUE(torch::equal(single.bev, bev[1]));
  EXPECT_FALSE(single.refine_logits.defined());
  // TemporalNet input: 3 slots · 3 scales · 2 channels.
  EXPECT_EQ(fusion->resnet->conv_head->conv->weight.size(1), 18);
}

TEST(CostVolume, OfficialDefaultsAndGradientToTheCurrentBev) {
  const CostVolumeFusion paper{CostVolumeOptions{}};
  EXPECT_EQ(paper->scales().size(), 9u);
  EXPECT_EQ(paper->scales()[0], static_cast<double>(0.8f));
  EXPECT_EQ(paper->resnet->conv_head->conv->weight.size(1), 1008);
  CostVolumeFusion fusion(small_options());
  auto bev = torch::randn({3, 63, 10}).requires_grad_();
  const auto poses = torch::stack({torch::eye(4, torch::kFloat64), torch::eye(4, torch::kFloat64), torch::eye(4, torch::kFloat64)});
  const auto out = fusion->forward(bev, poses);
  (out.bev.sum() + out.refine_logits.sum()).backward();
  EXPECT_GT(bev.grad()[2].abs().sum().item<float>(), 0.0f);  // the current BEV carries gradient
}

// The fusion uses its history where the history sees the voxel and only there: a history frame 1 km away
// (every sample outside its grid) gets exactly zero gradient and can be replaced without changing the output;
// the same frame at the current pose gets gradient and changes the output.
TEST(CostVolume, UsesTheHistoryWhereItSeesTheVoxelAndNowhereElse) {
  torch::manual_seed(6);
  CostVolumeFusion fusion(small_options());
  fusion->eval();
  const auto identity = torch::eye(4, torch::kFloat64);
  const auto far = torch::stack({RigidTransform::translation({1000.0, 0, 0}).to_tensor(), identity, identity});
  auto bev = torch::randn({3, 63, 10}).requires_grad_();
  const auto out = fusion->forward(bev, far);
  (out.bev.sum() + out.refine_logits.sum()).backward();
  EXPECT_EQ(bev.grad()[0].abs().sum().item<float>(), 0.0f);
  EXPECT_GT(bev.grad()[1].abs().sum().item<float>(), 0.0f);
  torch::NoGradGuard no_grad;
  auto other = bev.detach().clone();
  other[0].normal_();
  // Without a gradient the same pass (the fused head in inference) on either history: the same bits.
  EXPECT_TRUE(torch::equal(fusion->forward(other, far).bev, fusion->forward(bev.detach(), far).bev));
  const auto near = torch::stack({identity, identity, identity});
  const auto a = fusion->forward(other, near), b = fusion->forward(bev.detach(), near);
  EXPECT_FALSE(torch::equal(a.bev, b.bev));
  EXPECT_GT((a.refine_logits - b.refine_logits).abs().max().item<float>(), 1e-4f);
}

// The convention the whole temporal path rests on, end to end on a generated street: the labels of a frame one
// second back, as a one-hot volume in the cost volume's layout ((C, Z, Y, X), as bev_to_volume lays a BEV out),
// sampled by the op at the current frame's voxels (scale 1, inv(P_k) · P_t from the two ego2global poses), agree
// with the current frame's labels on the static classes; the same volume without the warp agrees far less. A
// transposed axis, an inverted pose or a flipped grid would fail it (the learnt models could not).
TEST(CostVolume, WarpsAGeneratedStreetsPastLabelsOntoTheCurrentFrame) {
  GridConfig g;
  g.voxel_size = {1.6, 1.6, 0.8};  // the tiny and experiment grid: 50 x 50 x 8 over ±40 m
  const VoxelGrid grid(g);
  const std::vector<uint8_t> statics = {synth::kBuilding, synth::kVegetation, synth::kTreeTrunk, synth::kRoad,
                                        synth::kWalkable};
  for (auto profile : {synth::SpeedProfile::Urban, synth::SpeedProfile::Fast}) {
    synth::SceneSpec spec;
    spec.seed = 11;
    spec.frames = 11;
    spec.profile = profile;
    const auto scene = synth::generate_scene(spec);
    const auto one_hot = [&](int k) {  // (C, Z, Y, X) float32 of the static classes
      const auto sem = synth::voxelize(scene.world.primitives_at(k / 10.0), scene.world.ground,
                                       scene.ego2world[static_cast<size_t>(k)], grid);  // [X, Y, Z]
      std::vector<torch::Tensor> channels;
      for (uint8_t c : statics) channels.push_back((sem == c).to(torch::kFloat32).permute({2, 1, 0}));
      return torch::stack(channels);
    };
    const auto past = one_hot(0), now = one_hot(10);
    const auto rel = relative_transforms(
        torch::stack({scene.ego2world[0].to_tensor(), scene.ego2world[10].to_tensor()}));
    const auto sampled = ops::cost_volume_sample(torch::stack({past, now}), rel, {1.0}, grid, 2);
    const int64_t C = static_cast<int64_t>(statics.size());
    const auto warped = sampled.slice(0, 0, C);
    // Scale 1 in the current frame: the voxels themselves (to float32 rounding of the normalised coordinates).
    EXPECT_LT((sampled.slice(0, C, 2 * C) - now).abs().max().item<float>(), 1e-5f);
    // Where the current voxel holds a static class and the warped past is decided (some class at >= 0.5).
    const auto current = now.argmax(0);
    const auto mask = (now.sum(0) > 0.5) & (std::get<0>(warped.max(0)) >= 0.5);
    const auto agree = [&](const torch::Tensor& v) {
      return (v.argmax(0) == current).masked_select(mask).to(torch::kFloat64).mean().item<double>();
    };
    // The pose the wrong way round (inv(P_t) · P_k): what a swapped convention would sample.
    const auto inverted = torch::stack({torch::inverse(rel[0]), rel[1]});
    const auto wrong = ops::cost_volume_sample(torch::stack({past, now}), inverted, {1.0}, grid, 2).slice(0, 0, C);
    const double with_warp = agree(warped), without = agree(past), swapped = agree(wrong);
    ASSERT_GT(mask.sum().item<int64_t>(), 2000);
    const double travelled = (scene.ego2world[10].translation() - scene.ego2world[0].translation()).norm();
    std::printf("warp check (%s, %.1f m in 1 s): agreement %.4f with the warp, %.4f without, %.4f inverted\n",
                profile == synth::SpeedProfile::Fast ? "fast" : "urban", travelled, with_warp, without, swapped);
    EXPECT_GT(with_warp, 0.95) << "travelled " << travelled << " m";
    EXPECT_LT(without, with_warp - 0.05) << "travelled " << travelled << " m";
    EXPECT_LT(swapped, with_warp - 0.05) << "travelled " << travelled << " m";
  }
}

// Training's split (history sampled and convolved apart from the current frame) against the one cost volume:
// the fused BEV, the refine logits and every gradient (current BEV, all parameters) agree, in float64 tightly and
// in float32 to rounding; with zero-padded slots (T < slots) and with per-voxel line-of-sight origins.
void expect_split_matches_one_volume(torch::ScalarType dtype, double tol, int64_t T, bool with_origins) {
  torch::manual_seed(7 + T);
  CostVolumeFusion fusion(small_options());
  fusion->to(dtype);
  fusion->train();
  const int64_t Q = 63, E = 10;
  const auto history = torch::randn({T - 1, Q, E}, dtype);
  const auto current = torch::randn({Q, E}, dtype).requires_grad_();
  std::vector<torch::Tensor> poses;
  for (int64_t k = 0; k < T; ++k) {
    poses.push_back(RigidTransform::from_yaw(0.05 * static_cast<double>(T - 1 - k), {-0.7 * static_cast<double>(T - 1 - k), 0.1, 0}).to_tensor());
  }
  const auto ego2global = torch::stack(poses);
  torch::Tensor origins;
  if (with_origins) origins = torch::rand({5, 7, 9, 3}, torch::kFloat64) * 2 - 1;
  const auto bev_weight = torch::randn({Q, E}, dtype), refine_weight = torch::randn({9, 7, 5, 2}, dtype);
  struct Result {
    FusionOutput out;
    torch::Tensor grad_current;
    std::vector<torch::Tensor> grad_params;
  };
  const auto run = [&](bool split, CostVolumeHead head = CostVolumeHead::Materialised) {
    fusion->set_split_history(split);
    fusion->set_head_mode(head);
    for (auto& p : fusion->parameters()) p.mutable_grad() = torch::Tensor();
    if (current.grad().defined()) current.mutable_grad() = torch::Tensor();
    Result r;
    r.out = fusion->forward(history, current, ego2global, origins);
    ((r.out.bev * bev_weight).sum() + (r.out.refine_logits * refine_weight).sum()).backward();
    r.grad_current = current.grad().clone();
    for (const auto& p : fusion->parameters()) r.grad_params.push_back(p.grad().clone());
    return r;
  };
  const Result split = run(true), whole = run(false), fused = run(true, CostVolumeHead::Fused);
  const auto close = [&](const torch::Tensor& a, const torch::Tensor& b) {
    return (a - b).abs().max().item<double>() <= tol * std::max(1.0, b.abs().max().item<double>());
  };
  EXPECT_TRUE(close(split.out.bev, whole.out.bev));
  EXPECT_TRUE(close(split.out.refine_logits, whole.out.refine_logits));
  EXPECT_TRUE(close(split.grad_current, whole.grad_current));
  ASSERT_EQ(split.grad_params.size(), whole.grad_params.size());
  for (size_t i = 0; i < split.grad_params.size(); ++i) EXPECT_TRUE(close(split.grad_params[i], whole.grad_params[i])) << i;
  // The volume fused with conv_head (recomputed per block in the backward) against the one volume.
  EXPECT_TRUE(close(fused.out.bev, whole.out.bev));
  EXPECT_TRUE(close(fused.out.refine_logits, whole.out.refine_logits));
  EXPECT_TRUE(close(fused.grad_current, whole.grad_current));
  for (size_t i = 0; i < fused.grad_params.size(); ++i) EXPECT_TRUE(close(fused.grad_params[i], whole.grad_params[i])) << i;
  // The one cost volume is what forward(bev, ...) computes, bit for bit.
  fusion->set_split_history(false);
  fusion->set_head_mode(CostVolumeHead::Materialised);
  const auto direct = fusion->forward(torch::cat({history, current.detach().unsqueeze(0)}), ego2global, origins);
  EXPECT_TRUE(torch::equal(direct.bev, whole.out.bev.detach()));
}

TEST(CostVolume, TrainingSplitMatchesTheOneCostVolumeFloat64) {
  for (int64_t T : {2, 3}) {
    for (bool origins : {false, true}) expect_split_matches_one_volume(torch::kFloat64, 1e-9, T, origins);
  }
}

TEST(CostVolume, TrainingSplitMatchesTheOneCostVolumeFloat32) {
  for (int64_t T : {2, 3}) expect_split_matches_one_volume(torch::kFloat32, 1e-5, T, false);
}

TEST(CostVolume, SplitOnlyWhereTheHistoryNeedsNoGradient) {
  // Without gradients (inference) or with a history that needs one, the one cost volume runs: same bits.
  torch::manual_seed(3);
  CostVolumeFusion fusion(small_options());
  fusion->eval();
  fusion->set_head_mode(CostVolumeHead::Materialised);  // the split's gating, not the fused head (tested below)
  const auto history = torch::randn({2, 63, 10}), current = torch::randn({63, 10});
  const auto poses = torch::stack({RigidTransform::from_yaw(0.1, {-1, 0, 0}).to_tensor(),
                                   RigidTransform::from_yaw(0.05, {-0.5, 0, 0}).to_tensor(), torch::eye(4, torch::kFloat64)});
  torch::NoGradGuard no_grad;
  const auto a = fusion->forward(history, current, poses, {});
  const auto b = fusion->forward(torch::cat({history, current.unsqueeze(0)}), poses);
  EXPECT_TRUE(torch::equal(a.bev, b.bev));
  EXPECT_TRUE(torch::equal(a.refine_logits, b.refine_logits));
}

// Inference fuses the cost volume with conv_head by default (Auto): equal to the written-out volume to rounding,
// with the BatchNorm folded or not, with zero-padded slots and with origins.
TEST(CostVolume, InferenceFusesTheHeadAndMatchesTheWrittenOutVolume) {
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    torch::manual_seed(11);
    CostVolumeFusion fusion(small_options());
    fusion->to(dtype);
    // Running statistics other than (0, 1), so that folding the norm matters.
    fusion->train();
    for (int i = 0; i < 3; ++i) fusion->forward(torch::randn({3, 63, 10}, dtype), torch::eye(4, torch::kFloat64).repeat({3, 1, 1}));
    fusion->eval();
    const auto origins = torch::rand({5, 7, 9, 3}, torch::kFloat64) * 2 - 1;
    const double tol = dtype == torch::kFloat64 ? 1e-9 : 1e-5;
    torch::NoGradGuard no_grad;
    for (int64_t T : {2, 3}) {
      const auto bev = torch::randn({T, 63, 10}, dtype);
      std::vector<torch::Tensor> poses;
      for (int64_t k = 0; k < T; ++k)
        poses.push_back(RigidTransform::from_yaw(0.07 * static_cast<double>(T - 1 - k), {-0.6 * static_cast<double>(T - 1 - k), 0.2, 0}).to_tensor());
      const auto ego2global = torch::stack(poses);
      for (bool with_origins : {false, true}) {
        const auto o = with_origins ? origins : torch::Tensor();
        fusion->set_head_mode(CostVolumeHead::Auto);
        const auto fused = fusion->forward(bev, ego2global, o);
        const auto fused_split = fusion->forward(bev.narrow(0, 0, T - 1), bev[T - 1], ego2global, o);
        fusion->set_head_mode(CostVolumeHead::Materialised);
        const auto whole = fusion->forward(bev, ego2global, o);
        const double scale = std::max(1.0, whole.refine_logits.abs().max().item<double>());
        EXPECT_LT((fused.refine_logits - whole.refine_logits).abs().max().item<double>(), tol * scale) << dtype << " " << T;
        EXPECT_LT((fused.bev - whole.bev).abs().max().item<double>(), tol * scale) << dtype << " " << T;
        EXPECT_TRUE(torch::equal(fused.bev, fused_split.bev));
      }
    }
  }
}

}  // namespace
}  // namespace cvtocc
