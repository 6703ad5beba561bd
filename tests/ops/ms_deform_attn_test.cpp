#include "cvtocc/ops/ms_deform_attn.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace cvtocc::ops {
namespace {

struct Inputs {
  torch::Tensor value, shapes, starts, loc, attn;
};

/// Odd sizes, three levels, locations reaching outside [0, 1] so that the zero padding is exercised.
Inputs random_inputs(torch::ScalarType dtype, uint64_t seed) {
  torch::manual_seed(seed);
  Inputs in;
  in.shapes = torch::tensor({7, 9, 4, 5, 2, 3}, torch::kInt64).view({3, 2});
  in.starts = torch::tensor({0, 63, 83}, torch::kInt64);
  const int64_t B = 2, S = 63 + 20 + 6, H = 3, D = 5, Q = 11, L = 3, P = 3;
  const auto opt = torch::TensorOptions().dtype(dtype);
  in.value = torch::randn({B, S, H, D}, opt);
  in.loc = torch::rand({B, Q, H, L, P, 2}, opt) * 1.3 - 0.15;
  in.attn = torch::softmax(torch::randn({B, Q, H, L * P}, opt), -1).view({B, Q, H, L, P});
  return in;
}

TEST(MsDeformAttn, MatchesTheGridSampleReference) {
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    const auto in = random_inputs(dtype, 1);
    const auto fast = ms_deform_attn(in.value, in.shapes, in.starts, in.loc, in.attn);
    const auto ref = ms_deform_attn_reference(in.value, in.shapes, in.starts, in.loc, in.attn);
    ASSERT_EQ(fast.sizes(), (std::vector<int64_t>{2, 11, 15}));
    const double tol = dtype == torch::kFloat64 ? 1e-12 : 1e-5;
    EXPECT_LT((fast - ref).abs().max().item<double>(), tol) << dtype;
  }
}

TEST(MsDeformAttn, GradientsMatchTheReference) {
  auto in = random_inputs(torch::kFloat64, 2);
  auto grads = [&](bool fast) {
    auto v = in.value.clone().requires_grad_(), l = in.loc.clone().requires_grad_(), w = in.attn.clone().requires_grad_();
    const auto out = fast ? ms_deform_attn(v, in.shapes, in.starts, l, w) : ms_deform_attn_reference(v, in.shapes, in.starts, l, w);
    torch::manual_seed(9);
    (out * torch::randn(out.sizes(), out.options())).sum().backward();
    return std::vector<torch::Tensor>{v.grad(), l.grad(), w.grad()};
  };
  const auto a = grads(true), b = grads(false);
  for (int i = 0; i < 3; ++i) EXPECT_LT((a[i] - b[i]).abs().max().item<double>(), 1e-10) << i;
}

TEST(MsDeformAttn, BackwardAgreesWithFiniteDifferences) {
  const auto in = random_inputs(torch::kFloat64, 3);
  torch::manual_seed(4);
  const auto r = torch::randn({2, 11, 15}, torch::kFloat64);
  auto objective = [&](const torch::Tensor& v, const torch::Tensor& l, const torch::Tensor& w) {
    return (ms_deform_attn(v, in.shapes, in.starts, l, w) * r).sum().item<double>();
  };
  auto v = in.value.clone().requires_grad_(), l = in.loc.clone().requires_grad_(), w = in.attn.clone().requires_grad_();
  (ms_deform_attn(v, in.shapes, in.starts, l, w) * r).sum().backward();
  const std::vector<torch::Tensor> inputs = {in.value, in.loc, in.attn}, analytic = {v.grad(), l.grad(), w.grad()};
  const double eps = 1e-6;
  for (int which = 0; which < 3; ++which) {
    const auto flat = inputs[static_cast<size_t>(which)].reshape(-1);
    for (int64_t k = 0; k < flat.numel(); k += flat.numel() / 37 + 1) {
      auto plus = inputs[static_cast<size_t>(which)].clone(), minus = plus.clone();
      plus.view(-1)[k] += eps;
      minus.view(-1)[k] -= eps;
      auto f = [&](const torch::Tensor& x) {
        return objective(which == 0 ? x : in.value, which == 1 ? x : in.loc, which == 2 ? x : in.attn);
      };
      const double numeric = (f(plus) - f(minus)) / (2 * eps);
      const double exact = analytic[static_cast<size_t>(which)].reshape(-1)[k].item<double>();
      EXPECT_NEAR(exact, numeric, 1e-6 * std::max(1.0, std::abs(numeric))) << "input " << which << " element " << k;
    }
  }
}

TEST(MsDeformAttn, CentreOfAOnePixelMapReturnsItsValue) {
  // A 1x1 level sampled at its centre (0.5, 0.5) returns the value exactly; outside it, zero.
  const auto value = torch::tensor({2.0, -3.0}, torch::kFloat64).view({1, 1, 1, 2});
  const auto shapes = torch::tensor({1, 1}, torch::kInt64).view({1, 2});
  const auto starts = torch::zeros({1}, torch::kInt64);
  const auto loc = torch::tensor({0.5, 0.5, 1.5, 0.5}, torch::kFloat64).view({1, 2, 1, 1, 1, 2});
  const auto w = torch::ones({1, 2, 1, 1, 1}, torch::kFloat64);
  const auto out = ms_deform_attn(value, shapes, starts, loc, w);
  EXPECT_DOUBLE_EQ(out[0][0][0].item<double>(), 2.0);
  EXPECT_DOUBLE_EQ(out[0][0][1].item<double>(), -3.0);
  EXPECT_DOUBLE_EQ(out[0][1].abs().sum().item<double>(), 0.0);
}

TEST(MsDeformAttn, RejectsMismatchedShapes) {
  const auto in = random_inputs(torch::kFloat32, 5);
  EXPECT_THROW(ms_deform_attn(in.value.narrow(1, 0, 50), in.shapes, in.starts, in.loc, in.attn), c10::Error);
  EXPECT_THROW(ms_deform_attn(in.value, in.shapes, in.starts, in.loc, in.attn.narrow(4, 0, 2)), c10::Error);
  EXPECT_THROW(ms_deform_attn(in.value.to(torch::kFloat64), in.shapes, in.starts, in.loc, in.attn), c10::Error);
}

}  // namespace
}  // namespace cvtocc::ops
