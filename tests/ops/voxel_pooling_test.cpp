#include "cvtocc/ops/voxel_pooling.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace cvtocc::ops {
namespace {

struct Inputs {
  torch::Tensor depth, features, index;
  int64_t voxels = 0;
};

/// Odd sizes, more points than voxels (so voxels collect several points, across cameras and depth bins) and
/// about a third of the points outside the grid (index −1).
Inputs random_inputs(torch::ScalarType dtype, uint64_t seed, int64_t C = 21) {
  torch::manual_seed(static_cast<int64_t>(seed));
  const int64_t N = 3, D = 7, H = 5, W = 6;
  const auto opt = torch::TensorOptions().dtype(dtype);
  Inputs in;
  in.voxels = 37;
  in.depth = torch::softmax(torch::randn({N, D, H, W}, opt), 1);
  in.features = torch::randn({N, H, W, C}, opt);
  in.index = torch::randint(0, in.voxels, {N, D, H, W}, torch::kInt64);
  in.index.masked_fill_(torch::rand({N, D, H, W}) < 0.33, -1);
  return in;
}

TEST(VoxelPooling, MatchesTheOuterProductReference) {
  // 21 channels: one block of channels per thread but the last; 80: the paper's width.
  for (const int64_t C : {21, 80, 3}) {
    for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
      const auto in = random_inputs(dtype, 1, C);
      const auto fast = voxel_pooling(in.depth, in.features, in.index, in.voxels);
      const auto ref = voxel_pooling_reference(in.depth, in.features, in.index, in.voxels);
      ASSERT_EQ(fast.sizes(), (std::vector<int64_t>{37, C}));
      const double tol = dtype == torch::kFloat64 ? 1e-12 : 1e-5;
      EXPECT_LT((fast - ref).abs().max().item<double>(), tol) << dtype << " C " << C;
    }
  }
}

TEST(VoxelPooling, AHandWorkedCase) {
  // One camera, two depth bins, a 1x2 feature map, 3 voxels: pixel 0 (features [1, 2]) has its bins in voxels 2
  // and 0; pixel 1 (features [10, 20]) has bin 0 in voxel 2 and bin 1 outside.
  const auto depth = torch::tensor({0.25, 0.5, 0.75, 0.5}, torch::kFloat64).view({1, 2, 1, 2});
  const auto features = torch::tensor({1.0, 2.0, 10.0, 20.0}, torch::kFloat64).view({1, 1, 2, 2});
  const auto index = torch::tensor({2, 2, 0, -1}, torch::kInt64).view({1, 2, 1, 2});
  const auto out = voxel_pooling(depth, features, index, 3);
  // voxel 0: 0.75·[1, 2]; voxel 1: nothing; voxel 2: 0.25·[1, 2] + 0.5·[10, 20].
  const auto expected = torch::tensor({0.75, 1.5, 0.0, 0.0, 5.25, 10.5}, torch::kFloat64).view({3, 2});
  EXPECT_TRUE(torch::equal(out, expected)) << out;
}

TEST(VoxelPooling, GradientsMatchTheReference) {
  const auto in = random_inputs(torch::kFloat64, 2);
  auto grads = [&](bool fast) {
    auto d = in.depth.clone().requires_grad_(), f = in.features.clone().requires_grad_();
    const auto out = fast ? voxel_pooling(d, f, in.index, in.voxels) : voxel_pooling_reference(d, f, in.index, in.voxels);
    torch::manual_seed(9);
    (out * torch::randn(out.sizes(), out.options())).sum().backward();
    return std::vector<torch::Tensor>{d.grad(), f.grad()};
  };
  const auto a = grads(true), b = grads(false);
  for (int i = 0; i < 2; ++i) EXPECT_LT((a[i] - b[i]).abs().max().item<double>(), 1e-12) << i;
  // Points outside the grid get no gradient.
  EXPECT_EQ(a[0].masked_select(in.index < 0).abs().max().item<double>(), 0.0);
}

TEST(VoxelPooling, EitherGradientAlone) {
  const auto in = random_inputs(torch::kFloat64, 3);
  auto f = in.features.clone().requires_grad_();
  voxel_pooling(in.depth, f, in.index, in.voxels).sum().backward();
  auto f_ref = in.features.clone().requires_grad_();
  voxel_pooling_reference(in.depth, f_ref, in.index, in.voxels).sum().backward();
  EXPECT_LT((f.grad() - f_ref.grad()).abs().max().item<double>(), 1e-12);
  auto d = in.depth.clone().requires_grad_();
  voxel_pooling(d, in.features, in.index, in.voxels).sum().backward();
  auto d_ref = in.depth.clone().requires_grad_();
  voxel_pooling_reference(d_ref, in.features, in.index, in.voxels).sum().backward();
  EXPECT_LT((d.grad() - d_ref.grad()).abs().max().item<double>(), 1e-12);
}

TEST(VoxelPooling, BackwardAgreesWithFiniteDifferences) {
  const auto in = random_inputs(torch::kFloat64, 4, 5);
  torch::manual_seed(5);
  const auto r = torch::randn({in.voxels, 5}, torch::kFloat64);
  auto objective = [&](const torch::Tensor& d, const torch::Tensor& f) {
    return (voxel_pooling(d, f, in.index, in.voxels) * r).sum().item<double>();
  };
  auto d = in.depth.clone().requires_grad_(), f = in.features.clone().requires_grad_();
  (voxel_pooling(d, f, in.index, in.voxels) * r).sum().backward();
  const std::vector<torch::Tensor> inputs = {in.depth, in.features}, analytic = {d.grad(), f.grad()};
  const double eps = 1e-6;
  for (int which = 0; which < 2; ++which) {
    const auto& x0 = inputs[static_cast<size_t>(which)];
    for (int64_t k = 0; k < x0.numel(); k += x0.numel() / 41 + 1) {
      auto plus = x0.clone(), minus = x0.clone();
      plus.view(-1)[k] += eps;
      minus.view(-1)[k] -= eps;
      auto at = [&](const torch::Tensor& x) { return which == 0 ? objective(x, in.features) : objective(in.depth, x); };
      const double numeric = (at(plus) - at(minus)) / (2 * eps);
      const double exact = analytic[static_cast<size_t>(which)].reshape(-1)[k].item<double>();
      EXPECT_NEAR(exact, numeric, 1e-7 * std::max(1.0, std::abs(numeric))) << "input " << which << " element " << k;
    }
  }
}

TEST(VoxelPooling, NoGraphWithoutGradientsAndNoDoubleBackward) {
  const auto in = random_inputs(torch::kFloat64, 6);
  EXPECT_FALSE(voxel_pooling(in.depth, in.features, in.index, in.voxels).requires_grad());
  auto f = in.features.clone().requires_grad_();
  const auto out = voxel_pooling(in.depth, f, in.index, in.voxels).pow(2).sum();
  EXPECT_THROW(torch::autograd::grad({out}, {f}, {}, /*retain_graph=*/true, /*create_graph=*/true), c10::Error);
}

TEST(VoxelPooling, RejectsBadInputs) {
  const auto in = random_inputs(torch::kFloat32, 7);
  EXPECT_THROW(voxel_pooling(in.depth, in.features.narrow(2, 0, 4), in.index, in.voxels), c10::Error);
  EXPECT_THROW(voxel_pooling(in.depth, in.features, in.index.to(torch::kInt32), in.voxels), c10::Error);
  EXPECT_THROW(voxel_pooling(in.depth, in.features.to(torch::kFloat64), in.index, in.voxels), c10::Error);
  EXPECT_THROW(voxel_pooling(in.depth, in.features, in.index, 20), c10::Error);  // an index of 36 is out of range
  EXPECT_THROW(voxel_pooling(in.depth, in.features, in.index - 1, in.voxels), c10::Error);  // −2
  EXPECT_THROW(voxel_pooling(in.depth.unsqueeze(0), in.features, in.index, in.voxels), c10::Error);
}

}  // namespace
}  // namespace cvtocc::ops
