#include "cvtocc/ops/conv3d_depth_slices.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace cvtocc::ops {
namespace {

struct Shape {
  int64_t n, c, d, h, w, o, kd, kh, kw, pd, ph, pw;
  bool bias;
};

const Shape kShapes[] = {
    {1, 3, 5, 7, 6, 4, 3, 3, 3, 1, 1, 1, true},   // the TemporalNet case
    {2, 2, 4, 5, 9, 3, 3, 3, 3, 1, 1, 1, false},  // batch > 1: shifts never cross samples
    {1, 4, 3, 6, 5, 2, 3, 1, 3, 0, 0, 1, true},   // no depth padding: output depth shrinks
    {1, 2, 2, 4, 4, 3, 5, 3, 3, 2, 1, 1, false},  // kernel deeper than the volume
    {1, 3, 6, 5, 5, 2, 1, 1, 1, 0, 0, 0, true},   // 1 x 1 x 1
    {1, 2, 6, 5, 7, 2, 2, 2, 2, 1, 0, 1, true},   // even kernel, asymmetric output size
};

TEST(Conv3dDepthSlices, ForwardMatchesConv3dOnRandomInputs) {
  for (const auto& s : kShapes) {
    for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
      torch::manual_seed(s.c * 31 + s.d);
      const auto opt = torch::TensorOptions().dtype(dtype);
      auto x = torch::randn({s.n, s.c, s.d, s.h, s.w}, opt);
      auto w = torch::randn({s.o, s.c, s.kd, s.kh, s.kw}, opt);
      auto b = s.bias ? torch::randn({s.o}, opt) : torch::Tensor();
      const auto ref = conv3d_reference(x, w, b, {s.pd, s.ph, s.pw});
      for (bool channels_last : {false, true}) {
        const auto fast = conv3d_depth_slices(x, w, b, {s.pd, s.ph, s.pw}, true, channels_last);
        ASSERT_EQ(fast.sizes(), ref.sizes());
        const double tol = dtype == torch::kFloat64 ? 1e-12 : 1e-4;
        EXPECT_LT((fast - ref).abs().max().item<double>(), tol)
            << "shape c=" << s.c << " d=" << s.d << " channels_last " << channels_last;
      }
    }
  }
}

TEST(Conv3dDepthSlices, GradientsMatchConv3d) {
  for (const auto& s : kShapes) {
    torch::manual_seed(7 + s.o);
    const auto opt = torch::TensorOptions().dtype(torch::kFloat64);
    auto x = torch::randn({s.n, s.c, s.d, s.h, s.w}, opt).requires_grad_();
    auto w = torch::randn({s.o, s.c, s.kd, s.kh, s.kw}, opt).requires_grad_();
    auto b = torch::randn({s.o}, opt).requires_grad_();
    const auto probe = torch::randn_like(conv3d_reference(x, w, b, {s.pd, s.ph, s.pw}));
    auto grads = [&](bool fast, bool channels_last) {
      auto y = fast ? conv3d_depth_slices(x, w, b, {s.pd, s.ph, s.pw}, true, channels_last)
                    : conv3d_reference(x, w, b, {s.pd, s.ph, s.pw});
      return torch::autograd::grad({(y * probe).sum()}, {x, w, b});
    };
    const auto g_ref = grads(false, false);
    for (bool channels_last : {false, true}) {
      const auto g_fast = grads(true, channels_last);
      for (size_t i = 0; i < 3; ++i) {
        EXPECT_LT((g_fast[i] - g_ref[i]).abs().max().item<double>(), 1e-10) << i << " channels_last " << channels_last;
      }
    }
  }
}

// The shifted sum's own forward and backward against the ATen reference (autograd through padded slices):
// the same bits, for every depth geometry of kShapes, float32 and float64.
TEST(DepthShiftSum, ForwardAndBackwardEqualTheReferenceBitForBit) {
  for (const auto& s : kShapes) {
    for (auto dtype : {torch::kFloat32, torch::kFloat64}) {
      torch::manual_seed(s.kd * 13 + s.d);
      const int64_t Dout = s.d + 2 * s.pd - s.kd + 1;
      const auto partial = torch::randn({s.n * s.d, s.kd * s.o, s.h, s.w}, torch::TensorOptions().dtype(dtype));
      const auto probe = torch::randn({s.n, s.o, Dout, s.h, s.w}, partial.options());
      auto run = [&](bool fast, bool channels_last) {
        auto p = (channels_last ? partial.contiguous(at::MemoryFormat::ChannelsLast) : partial.clone()).requires_grad_();
        auto y = fast ? depth_shift_sum(p, s.n, s.d, s.kd, s.o, s.pd, Dout)
                      : depth_shift_sum_reference(p, s.n, s.d, s.kd, s.o, s.pd, Dout);
        (y * probe).sum().backward();
        return std::make_pair(y.detach(), p.grad());
      };
      const auto [y_ref, g_ref] = run(false, false);
      for (bool channels_last : {false, true}) {
        const auto [y_fast, g_fast] = run(true, channels_last);
        EXPECT_TRUE(y_fast.is_contiguous());
        // A channels-last partial gets its gradient channels-last (nothing to copy for the conv's backward).
        if (channels_last && s.h * s.w > 1 && s.kd * s.o > 1) {
          EXPECT_TRUE(g_fast.is_contiguous(at::MemoryFormat::ChannelsLast));
        }
        EXPECT_TRUE(torch::equal(y_fast, y_ref)) << "kd " << s.kd << " d " << s.d << " channels_last " << channels_last;
        EXPECT_TRUE(torch::equal(g_fast, g_ref)) << "kd " << s.kd << " d " << s.d << " channels_last " << channels_last;
      }
    }
  }
}

// A bfloat16 partial (a convolution under autocast): summed into float32 as the float64 reference sums the same
// values, in either layout; its gradient is the float32 gradient rounded to bfloat16, in the partial's layout.
TEST(DepthShiftSum, BFloat16PartialsAreSummedInFloat32) {
  for (const auto& s : kShapes) {
    torch::manual_seed(s.kd * 17 + s.d);
    const int64_t Dout = s.d + 2 * s.pd - s.kd + 1;
    const auto values = torch::randn({s.n * s.d, s.kd * s.o, s.h, s.w}).to(torch::kBFloat16);
    const auto probe = torch::randn({s.n, s.o, Dout, s.h, s.w});
    auto ref_in = values.to(torch::kFloat64).requires_grad_();
    const auto ref = depth_shift_sum_reference(ref_in, s.n, s.d, s.kd, s.o, s.pd, Dout);
    (ref * probe.to(torch::kFloat64)).sum().backward();
    for (auto layout : {at::MemoryFormat::Contiguous, at::MemoryFormat::ChannelsLast}) {
      auto p = values.contiguous(layout).detach().requires_grad_();
      const auto y = depth_shift_sum(p, s.n, s.d, s.kd, s.o, s.pd, Dout);
      EXPECT_EQ(y.scalar_type(), torch::kFloat32);
      EXPECT_LT((y.to(torch::kFloat64) - ref).abs().max().item<double>(), 1e-5 * (1 + ref.abs().max().item<double>()));
      (y * probe).sum().backward();
      EXPECT_EQ(p.grad().scalar_type(), torch::kBFloat16);
      EXPECT_TRUE(torch::equal(p.grad().to(torch::kFloat64), ref_in.grad().to(torch::kBFloat16).to(torch::kFloat64)))
          << "kd " << s.kd << " d " << s.d;
    }
  }
}

TEST(DepthShiftSum, BackwardAgreesWithFiniteDifferences) {
  const int64_t N = 2, D = 4, kd = 3, O = 2, pd = 1, Dout = 4, h = 3, w = 2;
  torch::manual_seed(9);
  const auto probe = torch::randn({N, O, Dout, h, w}, torch::kFloat64);
  const auto f = [&](const torch::Tensor& p) { return (depth_shift_sum(p, N, D, kd, O, pd, Dout) * probe).sum().item<double>(); };
  const double eps = 1e-6;
  for (auto layout : {at::MemoryFormat::Contiguous, at::MemoryFormat::ChannelsLast}) {
    const auto partial = torch::randn({N * D, kd * O, h, w}, torch::kFloat64).contiguous(layout);
    auto p = partial.clone().requires_grad_();
    (depth_shift_sum(p, N, D, kd, O, pd, Dout) * probe).sum().backward();
    for (int64_t k = 0; k < partial.numel(); ++k) {
      // The k-th element in NCHW order, perturbed in the tensor's own layout.
      auto step = torch::zeros({N * D, kd * O, h, w}, torch::kFloat64);
      step.view(-1)[k] = eps;
      step = step.contiguous(layout);
      const double numeric = (f(partial + step) - f(partial - step)) / (2 * eps);
      EXPECT_NEAR(p.grad().reshape(-1)[k].item<double>(), numeric, 1e-8 * std::max(1.0, std::abs(numeric))) << k;
    }
  }
  const auto partial = torch::randn({N * D, kd * O, h, w}, torch::kFloat64);
  EXPECT_THROW(depth_shift_sum(partial, N, D + 1, kd, O, pd, Dout), c10::Error);
}

// The channels-last slices take an input in either memory layout (a channels-last 3-D one needs no copy) and
// give the NCDHW result of the reference.
TEST(Conv3dDepthSlices, ChannelsLastAcceptsEitherInputLayout) {
  torch::manual_seed(21);
  const auto x = torch::randn({2, 5, 4, 6, 7}, torch::kFloat64);
  const auto w = torch::randn({3, 5, 3, 3, 3}, torch::kFloat64), b = torch::randn({3}, torch::kFloat64);
  const auto ref = conv3d_reference(x, w, b, {1, 1, 1});
  for (const auto& input : {x, x.contiguous(at::MemoryFormat::ChannelsLast3d)}) {
    const auto y = conv3d_depth_slices(input, w, b, {1, 1, 1}, true, true);
    EXPECT_TRUE(y.is_contiguous());
    EXPECT_LT((y - ref).abs().max().item<double>(), 1e-12);
  }
}

// The blocked transposition equals ATen's permute + contiguous + to exactly, forward and backward, for sizes
// that do and do not fill its tiles, and converts float32 <-> bfloat16 as ATen does.
TEST(ChannelsLastSlices, EqualsTheReferenceExactly) {
  struct Case {
    int64_t n, c, d, h, w;
  };
  for (const auto& k : {Case{1, 16, 8, 10, 10}, Case{2, 5, 3, 7, 9}, Case{1, 72, 2, 33, 31}, Case{1, 2, 1, 1, 3}}) {
    for (auto [from, to] : {std::pair{torch::kFloat32, torch::kFloat32}, std::pair{torch::kFloat64, torch::kFloat64},
                            std::pair{torch::kFloat32, torch::kBFloat16}, std::pair{torch::kBFloat16, torch::kFloat32}}) {
      torch::manual_seed(k.c + k.h);
      const auto base = torch::randn({k.n, k.c, k.d, k.h, k.w}).to(from);
      const auto probe = torch::randn({k.n * k.d, k.c, k.h, k.w}).to(to);
      auto run = [&](bool fast) {
        auto x = base.clone().requires_grad_();
        auto y = fast ? channels_last_slices(x, to) : channels_last_slices_reference(x, to);
        (y.to(torch::kFloat64) * probe.to(torch::kFloat64)).sum().backward();
        return std::make_pair(y.detach(), x.grad());
      };
      const auto [y_fast, g_fast] = run(true);
      const auto [y_ref, g_ref] = run(false);
      EXPECT_EQ(y_fast.scalar_type(), to);
      EXPECT_TRUE(y_fast.is_contiguous(at::MemoryFormat::ChannelsLast) || k.c == 1);
      EXPECT_TRUE(torch::equal(y_fast, y_ref)) << k.c << " " << from << " -> " << to;
      EXPECT_EQ(g_fast.scalar_type(), from);
      EXPECT_TRUE(torch::equal(g_fast, g_ref)) << k.c << " " << from << " -> " << to;
    }
  }
}

TEST(Conv3dDepthSlices, RejectsMismatchedChannels) {
  EXPECT_THROW(conv3d_depth_slices(torch::zeros({1, 3, 4, 4, 4}), torch::zeros({2, 4, 3, 3, 3}), {}, {1, 1, 1}),
               c10::Error);
}

}  // namespace
}  // namespace cvtocc::ops
