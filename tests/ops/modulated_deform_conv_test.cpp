#include "cvtocc/ops/modulated_deform_conv.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <array>
#include <vector>

namespace cvtocc::ops {
namespace {

struct Case {
  torch::Tensor x, offset, mask, weight, bias;
  DeformConvOptions opts;
};

Case random_case(torch::ScalarType dtype, uint64_t seed, DeformConvOptions opts) {
  torch::manual_seed(seed);
  const auto o = torch::TensorOptions().dtype(dtype);
  Case c;
  c.opts = opts;
  c.x = torch::randn({2, 3, 9, 11}, o);
  const int64_t ho = (9 + 2 * opts.padding - opts.dilation * 2 - 1) / opts.stride + 1;
  const int64_t wo = (11 + 2 * opts.padding - opts.dilation * 2 - 1) / opts.stride + 1;
  c.offset = torch::randn({2, 18, ho, wo}, o) * 2.0;  // reaches past the borders
  c.mask = torch::sigmoid(torch::randn({2, 9, ho, wo}, o));
  c.weight = torch::randn({5, 3, 3, 3}, o);
  c.bias = torch::randn({5}, o);
  return c;
}

TEST(ModulatedDeformConv, ZeroOffsetsAndUnitMaskAreAPlainConvolution) {
  auto c = random_case(torch::kFloat64, 1, {});
  c.offset.zero_();
  c.mask.fill_(1.0);
  const auto out = modulated_deform_conv2d(c.x, c.offset, c.mask, c.weight, c.bias, c.opts);
  const auto conv = torch::conv2d(c.x, c.weight, c.bias, 1, 1, 1);
  EXPECT_LT((out - conv).abs().max().item<double>(), 1e-12);
}

TEST(ModulatedDeformConv, MatchesTheGridSampleReference) {
  for (const DeformConvOptions opts : {DeformConvOptions{1, 1, 1}, DeformConvOptions{2, 1, 1}, DeformConvOptions{1, 2, 2}}) {
    for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
      const auto c = random_case(dtype, 2, opts);
      const auto fast = modulated_deform_conv2d(c.x, c.offset, c.mask, c.weight, c.bias, opts);
      const auto ref = modulated_deform_conv2d_reference(c.x, c.offset, c.mask, c.weight, c.bias, opts);
      ASSERT_EQ(fast.sizes(), ref.sizes());
      EXPECT_LT((fast - ref).abs().max().item<double>(), dtype == torch::kFloat64 ? 1e-11 : 1e-4)
          << "stride " << opts.stride << " dilation " << opts.dilation;
    }
  }
}

TEST(ModulatedDeformConv, GradientsMatchTheReference) {
  const auto c = random_case(torch::kFloat64, 3, {2, 1, 1});
  auto grads = [&](bool fast) {
    auto x = c.x.clone().requires_grad_(), o = c.offset.clone().requires_grad_(), m = c.mask.clone().requires_grad_();
    auto w = c.weight.clone().requires_grad_(), b = c.bias.clone().requires_grad_();
    const auto out = fast ? modulated_deform_conv2d(x, o, m, w, b, c.opts) : modulated_deform_conv2d_reference(x, o, m, w, b, c.opts);
    torch::manual_seed(7);
    (out * torch::randn(out.sizes(), out.options())).sum().backward();
    return std::vector<torch::Tensor>{x.grad(), o.grad(), m.grad(), w.grad(), b.grad()};
  };
  const auto a = grads(true), r = grads(false);
  for (int i = 0; i < 5; ++i) EXPECT_LT((a[i] - r[i]).abs().max().item<double>(), 1e-9) << i;
}

TEST(ModulatedDeformConv, BackwardAgreesWithFiniteDifferences) {
  const auto c = random_case(torch::kFloat64, 4, {});
  torch::manual_seed(5);
  const auto r = torch::randn({2, 3 * 9, 9 * 11}, torch::kFloat64);
  auto f = [&](const torch::Tensor& x, const torch::Tensor& o, const torch::Tensor& m) {
    return (modulated_deform_im2col(x, o, m, 3, 3, c.opts) * r).sum().item<double>();
  };
  auto x = c.x.clone().requires_grad_(), o = c.offset.clone().requires_grad_(), m = c.mask.clone().requires_grad_();
  (modulated_deform_im2col(x, o, m, 3, 3, c.opts) * r).sum().backward();
  const std::vector<torch::Tensor> inputs = {c.x, c.offset, c.mask}, analytic = {x.grad(), o.grad(), m.grad()};
  const double eps = 1e-6;
  for (int which = 0; which < 3; ++which) {
    const auto& base = inputs[static_cast<size_t>(which)];
    for (int64_t k = 0; k < base.numel(); k += base.numel() / 41 + 1) {
      auto plus = base.clone(), minus = base.clone();
      plus.view(-1)[k] += eps;
      minus.view(-1)[k] -= eps;
      auto eval = [&](const torch::Tensor& t) {
        return f(which == 0 ? t : c.x, which == 1 ? t : c.offset, which == 2 ? t : c.mask);
      };
      const double numeric = (eval(plus) - eval(minus)) / (2 * eps);
      const double exact = analytic[static_cast<size_t>(which)].reshape(-1)[k].item<double>();
      EXPECT_NEAR(exact, numeric, 1e-6 * std::max(1.0, std::abs(numeric))) << "input " << which << " element " << k;
    }
  }
}

// Inference on a channels-last input takes its own path (columns by position, output channels-last): the same
// values as the grid_sample reference and as the NCHW path, with and without bias, for every stride and dilation.
TEST(ModulatedDeformConv, ChannelsLastInferenceMatchesTheReference) {
  torch::NoGradGuard no_grad;
  for (const DeformConvOptions opts : {DeformConvOptions{1, 1, 1}, DeformConvOptions{2, 1, 1}, DeformConvOptions{1, 2, 2}}) {
    for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
      for (const bool with_bias : {true, false}) {
        auto c = random_case(dtype, 8, opts);
        torch::manual_seed(9);
        c.x = torch::randn({2, 19, 9, 11}, c.x.options());  // more channels than the vector width
        c.weight = torch::randn({7, 19, 3, 3}, c.x.options());
        const auto bias = with_bias ? torch::randn({7}, c.x.options()) : torch::Tensor();
        const auto x_cl = c.x.contiguous(at::MemoryFormat::ChannelsLast);
        const auto fast = modulated_deform_conv2d(x_cl, c.offset, c.mask, c.weight, bias, opts);
        const auto nchw = modulated_deform_conv2d(c.x, c.offset, c.mask, c.weight, bias, opts);
        const auto ref = modulated_deform_conv2d_reference(c.x, c.offset, c.mask, c.weight, bias, opts);
        ASSERT_EQ(fast.sizes(), ref.sizes());
        EXPECT_TRUE(fast.is_contiguous(at::MemoryFormat::ChannelsLast));
        EXPECT_TRUE(nchw.is_contiguous());
        const double scale = ref.abs().max().item<double>(), tol = dtype == torch::kFloat64 ? 1e-12 : 1e-6;
        EXPECT_LT((fast - ref).abs().max().item<double>(), tol * scale) << "stride " << opts.stride;
        EXPECT_LT((fast - nchw).abs().max().item<double>(), tol * scale) << "stride " << opts.stride;
      }
    }
  }
}

// More output positions than one block of columns (16 MiB: 7,281 rows of 64 channels x 9 taps in float32), so
// the blocks, the reused column buffer and a partial last block all run; and a non-square kernel (3 x 2).
TEST(ModulatedDeformConv, ChannelsLastInferenceOverSeveralBlocksAndNonSquareKernels) {
  torch::NoGradGuard no_grad;
  for (const auto& [kh, kw, c, h, w] : std::vector<std::array<int64_t, 5>>{{3, 3, 64, 64, 64}, {3, 2, 5, 9, 11}}) {
    torch::manual_seed(12);
    const DeformConvOptions opts{1, 1, 1};
    const int64_t ho = h + 2 - (kh - 1), wo = w + 2 - (kw - 1), K = kh * kw;
    const auto x = torch::randn({2, c, h, w});
    const auto offset = torch::randn({2, 2 * K, ho, wo}) * 1.5, mask = torch::sigmoid(torch::randn({2, K, ho, wo}));
    const auto weight = torch::randn({6, c, kh, kw}) * 0.1, bias = torch::randn({6});
    const auto fast = modulated_deform_conv2d(x.contiguous(at::MemoryFormat::ChannelsLast), offset, mask, weight, bias, opts);
    const auto ref = modulated_deform_conv2d_reference(x, offset, mask, weight, bias, opts);
    ASSERT_EQ(fast.sizes(), ref.sizes());
    EXPECT_TRUE(fast.is_contiguous(at::MemoryFormat::ChannelsLast));
    EXPECT_LT((fast - ref).abs().max().item<double>(), 1e-5 * ref.abs().max().item<double>()) << kh << "x" << kw;
  }
}

// With a gradient recorded a channels-last input goes through the differentiable NCHW path.
TEST(ModulatedDeformConv, ChannelsLastWithGradientKeepsTheBackward) {
  const auto c = random_case(torch::kFloat64, 10, {});
  auto x = c.x.contiguous(at::MemoryFormat::ChannelsLast).requires_grad_();
  auto y = c.x.clone().requires_grad_();
  modulated_deform_conv2d(x, c.offset, c.mask, c.weight, c.bias).pow(2).sum().backward();
  modulated_deform_conv2d_reference(y, c.offset, c.mask, c.weight, c.bias).pow(2).sum().backward();
  EXPECT_LT((x.grad() - y.grad()).abs().max().item<double>(), 1e-9);
}

TEST(ModulatedDeformConv, RejectsMismatchedShapes) {
  const auto c = random_case(torch::kFloat32, 6, {});
  EXPECT_THROW(modulated_deform_conv2d(c.x, c.offset.narrow(1, 0, 16), c.mask, c.weight, c.bias), c10::Error);
  EXPECT_THROW(modulated_deform_conv2d(c.x, c.offset, c.mask.narrow(2, 0, 3), c.weight, c.bias), c10::Error);
  EXPECT_THROW(modulated_deform_conv2d(c.x, c.offset, c.mask, c.weight.narrow(1, 0, 2), c.bias), c10::Error);
}

}  // namespace
}  // namespace cvtocc::ops
