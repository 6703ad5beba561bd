#include "cvtocc/models/fusion/warp_concat.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/geometry/rigid_transform.h"

namespace cvtocc {
namespace {

WarpConcatOptions small_options() {
  WarpConcatOptions o;
  o.grid.point_cloud_range = {-4.5, -3.5, -1.0, 4.5, 3.5, 1.5};
  o.grid.voxel_size = {1.0, 1.0, 0.5};
  o.channels = 2;
  o.slots = 3;
  return o;
}

TEST(WarpConcat, ShapesNamesAndReplacement) {
  torch::manual_seed(2);
  WarpConcatFusion fusion(small_options());
  int64_t params = 0;
  for (const auto& p : fusion->parameters()) params += p.numel();
  // conv1 6->2 (12), conv2 2->2 3x3x3 (108), conv3 2->2 (4), downsample 6->2 (12), four BNs (16).
  EXPECT_EQ(params, 152);
  EXPECT_TRUE(fusion->named_parameters().contains("resnet.conv1.conv.weight"));
  const auto bev = torch::randn({2, 63, 10});
  const auto poses = torch::stack({RigidTransform::translation({1.0, 0, 0}).to_tensor(), torch::eye(4, torch::kFloat64)});
  const auto out = fusion->forward(bev, poses);
  EXPECT_EQ(out.bev.sizes(), (std::vector<int64_t>{63, 10}));
  EXPECT_FALSE(out.refine_logits.defined());
  EXPECT_TRUE(torch::equal(fusion->forward(bev.narrow(0, 1, 1), poses.narrow(0, 1, 1)).bev, bev[1]));
}

// The warp moves the history by the ego motion before the concatenation: with the history pose 1 m (one cell)
// ahead, fusing the history equals fusing, at identical poses, the history shifted by one x column by hand.
// History cells the warp never reaches do not matter; the ones it reaches do.
TEST(WarpConcat, FusesTheHistoryShiftedByTheEgoMotion) {
  torch::manual_seed(4);
  WarpConcatFusion fusion(small_options());
  fusion->eval();
  torch::NoGradGuard no_grad;
  const auto bev = torch::randn({2, 63, 10});  // 7 y rows x 9 x columns, 2 channels x 5 heights
  const auto identity = torch::eye(4, torch::kFloat64);
  const auto moved = torch::stack({RigidTransform::translation({1.0, 0, 0}).to_tensor(), identity});
  const auto fused = fusion->forward(bev, moved).bev;
  // Current column w sees history column w - 1 (x - 1 m in the history frame); column 0 sees nothing.
  auto shifted = torch::zeros({7, 9, 10});
  shifted.narrow(1, 1, 8).copy_(bev[0].view({7, 9, 10}).narrow(1, 0, 8));
  const auto by_hand = fusion->forward(torch::stack({shifted.view({63, 10}), bev[1]}), torch::stack({identity, identity})).bev;
  EXPECT_TRUE(torch::allclose(fused, by_hand, 1e-5, 1e-5)) << (fused - by_hand).abs().max();
  // History column 8 is never reached; column 0 is.
  auto last = bev.clone(), first = bev.clone();
  last[0].view({7, 9, 10}).select(1, 8).add_(5.0);
  first[0].view({7, 9, 10}).select(1, 0).add_(5.0);
  EXPECT_TRUE(torch::allclose(fusion->forward(last, moved).bev, fused, 1e-6, 1e-6));
  EXPECT_FALSE(torch::allclose(fusion->forward(first, moved).bev, fused, 1e-3, 1e-3));
}

// The warp's gradient (the cost-volume op's backward) reaches exactly the history cells the warp samples.
TEST(WarpConcat, GradientReachesTheSampledHistoryOnly) {
  torch::manual_seed(6);
  WarpConcatFusion fusion(small_options());
  fusion->eval();
  const auto bev = torch::randn({2, 63, 10}, torch::kFloat64).requires_grad_();
  fusion->to(torch::kFloat64);
  const auto moved = torch::stack({RigidTransform::translation({1.0, 0, 0}).to_tensor(), torch::eye(4, torch::kFloat64)});
  (fusion->forward(bev, moved).bev * torch::randn({63, 10}, torch::kFloat64)).sum().backward();
  const auto g = bev.grad()[0].view({7, 9, 10}).abs().sum(std::vector<int64_t>{0, 2});  // per history x column
  EXPECT_EQ(g[8].item<double>(), 0.0);
  for (int64_t x = 0; x < 8; ++x) EXPECT_GT(g[x].item<double>(), 1e-6) << x;
}

TEST(WarpConcat, OfficialOrMaskVersusStrictMask) {
  // History pose 0.75 m ahead: current points land at x − 0.75, so the first x column leaves the range. The official
  // (OR) mask keeps grid_sample's partial border value; the strict mask zeroes it. Identical elsewhere.
  auto o = small_options();
  torch::manual_seed(3);
  WarpConcatFusion official(o);
  o.strict_range_mask = true;
  WarpConcatFusion strict(o);
  {
    torch::NoGradGuard no_grad;
    const auto src = official->named_parameters();
    for (auto& p : strict->named_parameters()) p.value().copy_(src[p.key()]);
  }
  official->eval();
  strict->eval();
  const auto bev = torch::rand({2, 63, 10}) + 1.0;
  const auto poses = torch::stack({RigidTransform::translation({0.75, 0, 0}).to_tensor(), torch::eye(4, torch::kFloat64)});
  const auto a = official->forward(bev, poses).bev, b = strict->forward(bev, poses).bev;
  EXPECT_FALSE(torch::allclose(a, b));
  // Columns 2.. agree: the 3x3x3 conv mixes the first column only into its neighbour.
  const auto ai = a.view({7, 9, 10}).narrow(1, 2, 7), bi = b.view({7, 9, 10}).narrow(1, 2, 7);
  EXPECT_TRUE(torch::allclose(ai, bi, 1e-6, 1e-6));
}

}  // namespace
}  // namespace cvtocc
