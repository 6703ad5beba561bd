#include "cvtocc/ops/cost_volume_sampling.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cost_volume_fixtures.h"

namespace cvtocc::ops {
namespace {

using testing::random_poses;
using testing::small_grid;

TEST(CostVolumeSampling, MatchesTheGridSampleReference) {
  const auto grid = small_grid();
  const std::vector<double> scales = {0.8, 1.0, 1.15};
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    torch::manual_seed(1);
    const auto vol = torch::randn({3, 4, 5, 7, 9}, torch::TensorOptions().dtype(dtype));
    const auto poses = random_poses(3, 2);
    const auto fast = cost_volume_sample(vol, poses, scales, grid, 5);
    const auto ref = cost_volume_sample_reference(vol, poses, scales, grid, 5);
    ASSERT_EQ(fast.sizes(), (std::vector<int64_t>{5 * 3 * 4, 5, 7, 9}));
    EXPECT_LT((fast - ref).abs().max().item<double>(), dtype == torch::kFloat64 ? 1e-9 : 1e-5) << dtype;
    // Front padding: the first two slots (2 · 3 scales · 4 channels) are zero.
    EXPECT_EQ(fast.narrow(0, 0, 24).abs().sum().item<double>(), 0.0);
  }
}

// The kernel sums channels in SIMD blocks (16 and 4 floats, 8 and 2 doubles) with a scalar tail: every split
// agrees with the reference, forward and backward.
TEST(CostVolumeSampling, EveryChannelBlockingMatchesTheReference) {
  const auto grid = small_grid();
  const std::vector<double> scales = {0.9, 1.0, 1.2};
  const auto poses = random_poses(2, 12);
  for (auto dtype : {torch::kFloat32, torch::kFloat64}) {
    for (const int64_t C : {1, 2, 3, 4, 5, 8, 11, 16, 21, 37}) {
      torch::manual_seed(C);
      const auto vol = torch::randn({2, C, 5, 7, 9}, torch::TensorOptions().dtype(dtype));
      const double tol = dtype == torch::kFloat64 ? 1e-9 : 1e-5;
      EXPECT_LT((cost_volume_sample(vol, poses, scales, grid, 3) -
                 cost_volume_sample_reference(vol, poses, scales, grid, 3)).abs().max().item<double>(), tol)
          << dtype << " C=" << C;
      const auto r = torch::randn({3 * 3 * C, 5, 7, 9}, vol.options());
      auto grad = [&](bool fast) {
        auto v = vol.clone().requires_grad_();
        const auto out = fast ? cost_volume_sample(v, poses, scales, grid, 3) : cost_volume_sample_reference(v, poses, scales, grid, 3);
        (out * r).sum().backward();
        return v.grad();
      };
      EXPECT_LT((grad(true) - grad(false)).abs().max().item<double>(), 10 * tol) << dtype << " C=" << C;
    }
  }
}

TEST(CostVolumeSampling, IdentityAtScaleOneReproducesTheCurrentVolume) {
  const auto grid = small_grid();
  torch::manual_seed(3);
  const auto vol = torch::randn({2, 4, 5, 7, 9});
  const auto out = cost_volume_sample(vol, random_poses(2, 4), {0.9, 1.0}, grid, 2);
  // Slot 1 (current), scale index 1 (1.0): channels (1·2 + 1)·4 + c. On this grid float rounding of the
  // normalisation leaves tiny neighbour weights.
  EXPECT_TRUE(torch::allclose(out.narrow(0, 12, 4), vol[1], 1e-5, 1e-6));
  // On the Occ3D grid (200 x 200 x 16 at 0.4 m) the op gives the grid_sample path's float32 bits exactly. The
  // official arithmetic itself does not land exactly on voxel centres in float32 (39.8f / 40 is not
  // -1 + 399/200): neighbours leak weights of ~1e-6, so "exact" holds to ~1e-4 here and to 1e-12 in double.
  const VoxelGrid occ3d;
  const auto big = torch::randn({1, 2, 16, 200, 200});
  const auto id = torch::eye(4, torch::kFloat64).unsqueeze(0);
  const auto same = cost_volume_sample(big, id, {1.0}, occ3d, 1);
  EXPECT_TRUE(torch::equal(same, cost_volume_sample_reference(big, id, {1.0}, occ3d, 1)));
  EXPECT_LT((same - big[0]).abs().max().item<float>(), 5e-4f);
  const auto big64 = big.to(torch::kFloat64);
  EXPECT_LT((cost_volume_sample(big64, id, {1.0}, occ3d, 1) - big64[0]).abs().max().item<double>(), 1e-12);
}

TEST(CostVolumeSampling, OneVoxelTranslationShiftsByOneVoxel) {
  const auto grid = small_grid();
  torch::manual_seed(5);
  const auto vol = torch::randn({1, 2, 5, 7, 9}, torch::kFloat64);
  // curr_to_frame moves points +1 m in x: the current voxel w samples the frame's voxel w + 1.
  const auto m = RigidTransform::translation({1.0, 0, 0}).to_tensor().unsqueeze(0);
  const auto out = cost_volume_sample(vol, m, {1.0}, grid, 1);
  EXPECT_LT((out.narrow(3, 0, 8) - vol[0].narrow(3, 1, 8)).abs().max().item<double>(), 1e-12);
  // The last column warps to x = 5 > 4.5: outside the range, masked to zero.
  EXPECT_EQ(out.narrow(3, 8, 1).abs().sum().item<double>(), 0.0);
}

TEST(CostVolumeSampling, StrictRangeMask) {
  const auto grid = small_grid();
  const auto vol = torch::ones({1, 1, 5, 7, 9}, torch::kFloat64);
  const auto id = torch::eye(4, torch::kFloat64).unsqueeze(0);
  // Scale 1.2 pushes the outermost x centres (±4) to ±4.8, outside [-4.5, 4.5]: zero although grid_sample
  // alone would still give a partial value there.
  const auto out = cost_volume_sample(vol, id, {1.2}, grid, 1);
  EXPECT_EQ(out[0].select(2, 0).abs().sum().item<double>(), 0.0);
  EXPECT_EQ(out[0].select(2, 8).abs().sum().item<double>(), 0.0);
  // The centre column (x = 0) at height level 2: the y centres ±3 go to ±3.6, outside [-3.5, 3.5]; the others
  // stay inside, where the ones volume interpolates to exactly one.
  const auto row = out[0].select(2, 4).select(0, 2);
  EXPECT_TRUE(torch::allclose(row, torch::tensor({0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0}, torch::kFloat64), 0, 1e-12)) << row;
  // Exactly on the boundary is out too: scale 1.125 maps x = 4 to 4.5.
  const auto edge = cost_volume_sample(vol, id, {1.125}, grid, 1);
  EXPECT_EQ(edge[0].select(2, 8).abs().sum().item<double>(), 0.0);
}

// WarpConcat's mask (PaddingOnly): points outside the range keep the taps of the border voxels they reach.
TEST(CostVolumeSampling, PaddingOnlyKeepsPartialSamplesBeyondTheRange) {
  const auto grid = small_grid();
  const auto vol = torch::ones({1, 1, 5, 7, 9}, torch::kFloat64);
  const auto id = torch::eye(4, torch::kFloat64).unsqueeze(0);
  const auto out = cost_volume_sample(vol, id, {1.2}, grid, 1, {}, SampleMask::PaddingOnly);
  // x = 4 goes to 4.8, 0.3 m beyond the range: grid_sample's pixel position ((4.8 / 4.5 + 1) · 9 − 1) / 2 = 8.8
  // (voxel centres at the integers): the tap at voxel 8 has weight 0.2, the one at 9 is outside. The same at
  // the other side.
  const auto centre_row = out[0].select(0, 2).select(0, 3);  // z level 2, y = 0: all 9 x
  EXPECT_NEAR(centre_row[8].item<double>(), 0.2, 1e-12);
  EXPECT_NEAR(centre_row[0].item<double>(), 0.2, 1e-12);
  EXPECT_NEAR(centre_row[4].item<double>(), 1.0, 1e-12);
  // Where the strict mask keeps a sample, the two masks agree.
  const auto strict = cost_volume_sample(vol, id, {1.2}, grid, 1);
  const auto kept = strict != 0;
  EXPECT_TRUE(torch::equal(out.masked_select(kept), strict.masked_select(kept)));
  EXPECT_GT((out - strict).abs().sum().item<double>(), 1.0);
}

TEST(CostVolumeSampling, PaddingOnlyMatchesTheReferenceAndFiniteDifferences) {
  const auto grid = small_grid();
  const std::vector<double> scales = {0.9, 1.0, 1.2};
  const auto poses = random_poses(3, 21);
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    torch::manual_seed(22);
    const auto base = torch::randn({3, 5, 5, 7, 9}, torch::TensorOptions().dtype(dtype));
    const double tol = dtype == torch::kFloat64 ? 1e-9 : 1e-5;
    const auto fast = cost_volume_sample(base, poses, scales, grid, 4, {}, SampleMask::PaddingOnly);
    const auto ref = cost_volume_sample_reference(base, poses, scales, grid, 4, {}, SampleMask::PaddingOnly);
    EXPECT_LT((fast - ref).abs().max().item<double>(), tol) << dtype;
    // The random poses move points out of the range: the masks differ somewhere.
    EXPECT_GT((fast - cost_volume_sample(base, poses, scales, grid, 4)).abs().max().item<double>(), 1e-3) << dtype;
    const auto r = torch::randn_like(fast);
    auto grad = [&](bool use_op) {
      auto v = base.clone().requires_grad_();
      const auto o = use_op ? cost_volume_sample(v, poses, scales, grid, 4, {}, SampleMask::PaddingOnly)
                            : cost_volume_sample_reference(v, poses, scales, grid, 4, {}, SampleMask::PaddingOnly);
      (o * r).sum().backward();
      return v.grad();
    };
    const auto g = grad(true);
    EXPECT_LT((g - grad(false)).abs().max().item<double>(), 10 * tol) << dtype;
    if (dtype != torch::kFloat64) continue;
    const double eps = 1e-6;
    for (int64_t k = 0; k < base.numel(); k += 29) {
      auto p = base.clone(), m = base.clone();
      p.view(-1)[k] += eps;
      m.view(-1)[k] -= eps;
      const double numeric =
          ((cost_volume_sample(p, poses, scales, grid, 4, {}, SampleMask::PaddingOnly) * r).sum().item<double>() -
           (cost_volume_sample(m, poses, scales, grid, 4, {}, SampleMask::PaddingOnly) * r).sum().item<double>()) /
          (2 * eps);
      EXPECT_NEAR(g.view(-1)[k].item<double>(), numeric, 1e-7 * std::max(1.0, std::abs(numeric))) << k;
    }
  }
}

TEST(CostVolumeSampling, GradientsMatchTheReferenceAndFiniteDifferences) {
  const auto grid = small_grid();
  const std::vector<double> scales = {0.85, 1.0, 1.1};
  const auto poses = random_poses(2, 6);
  torch::manual_seed(7);
  const auto base = torch::randn({2, 3, 5, 7, 9}, torch::kFloat64);
  const auto r = torch::randn({3 * 3 * 3, 5, 7, 9}, torch::kFloat64);
  auto grad = [&](bool fast) {
    auto v = base.clone().requires_grad_();
    const auto out = fast ? cost_volume_sample(v, poses, scales, grid, 3) : cost_volume_sample_reference(v, poses, scales, grid, 3);
    (out * r).sum().backward();
    return v.grad();
  };
  const auto g = grad(true);
  EXPECT_LT((g - grad(false)).abs().max().item<double>(), 1e-9);
  const double eps = 1e-6;
  for (int64_t k = 0; k < base.numel(); k += 23) {
    auto p = base.clone(), m = base.clone();
    p.view(-1)[k] += eps;
    m.view(-1)[k] -= eps;
    const double numeric = ((cost_volume_sample(p, poses, scales, grid, 3) * r).sum().item<double>() -
                            (cost_volume_sample(m, poses, scales, grid, 3) * r).sum().item<double>()) / (2 * eps);
    EXPECT_NEAR(g.view(-1)[k].item<double>(), numeric, 1e-7 * std::max(1.0, std::abs(numeric))) << k;
  }
}

// The paper's line of sight: per-voxel origins (camera centres). Zero origins are exactly the official op;
// random origins agree with the reference, forward and backward.
TEST(CostVolumeSampling, PerVoxelOriginsMatchTheReference) {
  const auto grid = small_grid();
  const std::vector<double> scales = {0.8, 1.0, 1.2};
  const auto poses = random_poses(3, 9);
  torch::manual_seed(10);
  const auto vol = torch::randn({3, 2, 5, 7, 9}, torch::kFloat64);
  const auto zero = torch::zeros({5, 7, 9, 3}, torch::kFloat64);
  EXPECT_TRUE(torch::equal(cost_volume_sample(vol, poses, scales, grid, 4, zero),
                           cost_volume_sample(vol, poses, scales, grid, 4)));
  const auto origins = torch::randn({5, 7, 9, 3}, torch::kFloat64) * 2.0;
  const auto fast = cost_volume_sample(vol, poses, scales, grid, 4, origins);
  const auto ref = cost_volume_sample_reference(vol, poses, scales, grid, 4, origins);
  EXPECT_LT((fast - ref).abs().max().item<double>(), 1e-9);
  EXPECT_GT((fast - cost_volume_sample(vol, poses, scales, grid, 4)).abs().max().item<double>(), 1e-3);
  // At scale 1 the origin does not matter (the point is the voxel itself).
  const auto one = cost_volume_sample(vol, poses, {1.0}, grid, 3, origins);
  EXPECT_LT((one - cost_volume_sample(vol, poses, {1.0}, grid, 3)).abs().max().item<double>(), 1e-12);
  auto v1 = vol.clone().requires_grad_(), v2 = vol.clone().requires_grad_();
  const auto r = torch::randn_like(fast);
  (cost_volume_sample(v1, poses, scales, grid, 4, origins) * r).sum().backward();
  (cost_volume_sample_reference(v2, poses, scales, grid, 4, origins) * r).sum().backward();
  EXPECT_LT((v1.grad() - v2.grad()).abs().max().item<double>(), 1e-9);
  EXPECT_THROW(cost_volume_sample(vol, poses, scales, grid, 4, torch::zeros({5, 7, 3}, torch::kFloat64)), c10::Error);
}

TEST(CostVolumeSampling, RejectsBadShapes) {
  const auto grid = small_grid();
  const auto vol = torch::randn({2, 4, 5, 7, 9});
  EXPECT_THROW(cost_volume_sample(vol, torch::eye(4, torch::kFloat64).unsqueeze(0), {1.0}, grid, 2), c10::Error);
  EXPECT_THROW(cost_volume_sample(vol, random_poses(2, 1), {1.0}, grid, 1), c10::Error);
  EXPECT_THROW(cost_volume_sample(vol.narrow(4, 0, 8), random_poses(2, 1), {1.0}, grid, 2), c10::Error);
}

}  // namespace
}  // namespace cvtocc::ops
