#include "cvtocc/models/fusion/cost_volume.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/geometry/rigid_transform.h"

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
  EXPECT_TRUE(torch::equal(fusion->forward(other, far).bev, out.bev.detach()));
  const auto near = torch::stack({identity, identity, identity});
  const auto a = fusion->forward(other, near), b = fusion->forward(bev.detach(), near);
  EXPECT_FALSE(torch::equal(a.bev, b.bev));
  EXPECT_GT((a.refine_logits - b.refine_logits).abs().max().item<float>(), 1e-4f);
}

}  // namespace
}  // namespace cvtocc
