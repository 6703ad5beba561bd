#include "cvtocc/ops/stereo_correlation.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace cvtocc::ops {
namespace {

struct Inputs {
  torch::Tensor cur, prev, grid, valid;
  int64_t groups = 3;
};

/// Odd sizes; the grid reaching past the maps' borders (zeros there) and a third of the points invalid, some
/// (n, k, h, w) invalid in every camera (their count is 0).
Inputs random_inputs(torch::ScalarType dtype, uint64_t seed) {
  torch::manual_seed(static_cast<int64_t>(seed));
  const auto opt = torch::TensorOptions().dtype(dtype);
  Inputs in;
  const int64_t N = 2, C = 6, H = 3, W = 5, M = 3, Hp = 4, Wp = 7, K = 4;
  in.cur = torch::randn({N, C, H, W}, opt);
  in.prev = torch::randn({M, C, Hp, Wp}, opt);
  in.grid = torch::rand({M, N, K, H, W, 2}, opt) * 2.4 - 1.2;
  in.valid = torch::rand({M, N, K, H, W}) > 0.33;
  in.valid.select(2, 1).select(2, 0).fill_(false);  // hypothesis 1 of row 0 seen by no camera
  return in;
}

TEST(StereoCorrelation, MatchesTheGridSampleReference) {
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    const auto in = random_inputs(dtype, 1);
    const auto fast = stereo_correlation(in.cur, in.prev, in.grid, in.valid, in.groups);
    const auto ref = stereo_correlation_reference(in.cur, in.prev, in.grid, in.valid, in.groups);
    ASSERT_EQ(fast.sizes(), (std::vector<int64_t>{2, 3, 4, 3, 5}));
    const double tol = dtype == torch::kFloat64 ? 1e-12 : 1e-5;
    EXPECT_LT((fast - ref).abs().max().item<double>(), tol) << dtype;
    EXPECT_EQ(fast.select(2, 1).select(2, 0).abs().max().item<double>(), 0.0);  // no camera: 0
  }
}

TEST(StereoCorrelation, AHandWorkedPoint) {
  // One current pixel with features [1, 2 | 3, 4] (2 groups), two earlier cameras of 1 x 2 pixels. Camera 0 is
  // sampled halfway between its pixels ((x, y) = (0, 0) normalised: pixel x 0.5), camera 1 at its pixel 1
  // (x = 0.5 normalised: pixel x 1.5 - 0.5 = 1); both valid: the mean of the two correlations.
  const auto cur = torch::tensor({1.0, 2.0, 3.0, 4.0}, torch::kFloat64).view({1, 4, 1, 1});
  auto prev = torch::zeros({2, 4, 1, 2}, torch::kFloat64);
  prev[0].select(2, 0).copy_(torch::tensor({1.0, 1.0, 1.0, 1.0}, torch::kFloat64).view({4, 1}));
  prev[0].select(2, 1).copy_(torch::tensor({3.0, 3.0, 3.0, 3.0}, torch::kFloat64).view({4, 1}));  // camera 0 mean: 2
  prev[1].select(2, 1).copy_(torch::tensor({1.0, 0.0, 0.0, 1.0}, torch::kFloat64).view({4, 1}));
  const auto grid = torch::tensor({0.0, 0.0, 0.5, 0.0}, torch::kFloat64).view({2, 1, 1, 1, 1, 2});
  const auto valid = torch::ones({2, 1, 1, 1, 1}, torch::kBool);
  const auto out = stereo_correlation(cur, prev, grid, valid, 2).view(-1);
  // Camera 0: group 0 = 2·1 + 2·2 = 6, group 1 = 2·3 + 2·4 = 14; camera 1: 1·1 = 1, 4·1 = 4. Means: 3.5, 9.
  EXPECT_DOUBLE_EQ(out[0].item<double>(), 3.5);
  EXPECT_DOUBLE_EQ(out[1].item<double>(), 9.0);
}

TEST(StereoCorrelation, GradientMatchesTheReferenceAndFiniteDifferences) {
  const auto in = random_inputs(torch::kFloat64, 2);
  torch::manual_seed(9);
  const auto r = torch::randn({2, 3, 4, 3, 5}, torch::kFloat64);
  auto a = in.cur.clone().requires_grad_(), b = in.cur.clone().requires_grad_();
  (stereo_correlation(a, in.prev, in.grid, in.valid, in.groups) * r).sum().backward();
  (stereo_correlation_reference(b, in.prev, in.grid, in.valid, in.groups) * r).sum().backward();
  EXPECT_LT((a.grad() - b.grad()).abs().max().item<double>(), 1e-12);
  const double eps = 1e-6;
  for (int64_t k = 0; k < in.cur.numel(); k += 3) {
    auto plus = in.cur.clone(), minus = in.cur.clone();
    plus.view(-1)[k] += eps;
    minus.view(-1)[k] -= eps;
    const double f1 = (stereo_correlation(plus, in.prev, in.grid, in.valid, in.groups) * r).sum().item<double>();
    const double f0 = (stereo_correlation(minus, in.prev, in.grid, in.valid, in.groups) * r).sum().item<double>();
    EXPECT_NEAR(a.grad().view(-1)[k].item<double>(), (f1 - f0) / (2 * eps), 1e-7) << k;
  }
}

TEST(StereoCorrelation, RefusesGradientsItDoesNotGiveAndBadShapes) {
  const auto in = random_inputs(torch::kFloat32, 3);
  EXPECT_FALSE(stereo_correlation(in.cur, in.prev, in.grid, in.valid, in.groups).requires_grad());
  EXPECT_THROW(stereo_correlation(in.cur, in.prev.clone().requires_grad_(), in.grid, in.valid, in.groups), c10::Error);
  auto c = in.cur.clone().requires_grad_();
  const auto out = stereo_correlation(c, in.prev, in.grid, in.valid, in.groups).pow(2).sum();
  EXPECT_THROW(torch::autograd::grad({out}, {c}, {}, true, true), c10::Error);  // double backward
  EXPECT_THROW(stereo_correlation(in.cur, in.prev, in.grid, in.valid, 4), c10::Error);  // 6 channels, 4 groups
  EXPECT_THROW(stereo_correlation(in.cur, in.prev.narrow(0, 0, 2), in.grid, in.valid, in.groups), c10::Error);
  EXPECT_THROW(stereo_correlation(in.cur, in.prev, in.grid, in.valid.to(torch::kFloat32), in.groups), c10::Error);
  EXPECT_THROW(stereo_correlation(in.cur, in.prev.to(torch::kFloat64), in.grid, in.valid, in.groups), c10::Error);
}

}  // namespace
}  // namespace cvtocc::ops
