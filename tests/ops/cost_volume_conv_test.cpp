// The cost volume fused with its first convolution (ops::cost_volume_conv) against the unfused composition
// (the whole volume, then conv3d): forward and gradients on random inputs for every blocking, both convolution
// paths, padded slots, per-voxel origins and bias, and finite differences in double.
#include "cvtocc/ops/cost_volume_conv.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cost_volume_fixtures.h"

namespace cvtocc::ops {
namespace {

using testing::random_poses;
using testing::small_grid;

double relative_error(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<double>() / std::max(1e-30, b.abs().max().item<double>());
}

constexpr int64_t kC = 4, kT = 3, kSlots = 5;
const std::vector<double> kScales = {0.8, 1.0, 1.15};

/// One frame-scale of the small grid's samples, in bytes of `dtype`.
int64_t frame_scale_bytes(torch::ScalarType dtype) { return kC * 5 * 7 * 9 * static_cast<int64_t>(c10::elementSize(dtype)); }

/// Budgets giving every kind of blocking: one scale per block, two (a split that does not divide 3), one frame,
/// two frames, everything at once.
std::vector<int64_t> budgets(torch::ScalarType dtype) {
  const int64_t b = frame_scale_bytes(dtype);
  return {1, 2 * b, 3 * b, 6 * b, int64_t{1} << 40};
}

TEST(CostVolumeConv, BlocksCoverEveryFrameAndScaleOnce) {
  for (const int64_t T : {1, 3, 7})
    for (const int64_t S : {1, 3, 9})
      for (const int64_t budget : {1, 10, 25, 30, 90, 200, 1000}) {
        const auto blocks = cost_volume_blocks(T, S, 10, budget);
        std::vector<int> seen(static_cast<size_t>(T * S), 0);
        for (const auto& b : blocks) {
          ASSERT_LT(b.frame_begin, b.frame_end);
          ASSERT_LT(b.scale_begin, b.scale_end);
          // a block is whole frames or part of one frame
          EXPECT_TRUE(b.frame_end - b.frame_begin == 1 || (b.scale_begin == 0 && b.scale_end == S));
          const int64_t bytes = (b.frame_end - b.frame_begin) * (b.scale_end - b.scale_begin) * 10;
          EXPECT_TRUE(bytes <= budget || (b.scale_end - b.scale_begin == 1 && b.frame_end - b.frame_begin == 1))
              << T << " " << S << " " << budget;
          for (int64_t t = b.frame_begin; t < b.frame_end; ++t)
            for (int64_t s = b.scale_begin; s < b.scale_end; ++s) ++seen[static_cast<size_t>(t * S + s)];
        }
        for (int v : seen) EXPECT_EQ(v, 1) << T << " " << S << " " << budget;
      }
}

TEST(CostVolumeConv, ForwardMatchesTheUnfusedVolumeForEveryBlocking) {
  const auto grid = small_grid();
  const auto poses = random_poses(kT, 3);
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    torch::manual_seed(4);
    const auto opt = torch::TensorOptions().dtype(dtype);
    const auto frames = torch::randn({kT, kC, 5, 7, 9}, opt).unbind(0);
    const auto weight = torch::randn({6, kSlots * 3 * kC, 3, 3, 3}, opt) * 0.1;
    const auto bias = torch::randn({6}, opt);
    const auto origins = torch::randn({5, 7, 9, 3}, torch::kFloat64);
    const double tol = dtype == torch::kFloat64 ? 1e-12 : 1e-6;
    for (const bool with_bias : {false, true})
      for (const bool with_origins : {false, true}) {
        const auto b = with_bias ? bias : torch::Tensor();
        const auto o = with_origins ? origins : torch::Tensor();
        const auto ref = cost_volume_conv_reference(frames, poses, kScales, grid, kSlots, o, SampleMask::StrictRange,
                                                    weight, b);
        ASSERT_EQ(ref.sizes(), (std::vector<int64_t>{1, 6, 5, 7, 9}));
        for (const int64_t budget : budgets(dtype))
          for (const int layout : {0, 1, 2}) {  // conv3d; depth slices NCHW; depth slices channels-last
            CostVolumeConvOptions co;
            co.block_bytes = budget;
            co.depth_slices = layout > 0;
            co.channels_last_slices = layout == 2;
            const auto fused = cost_volume_conv(frames, poses, kScales, grid, kSlots, o, SampleMask::StrictRange,
                                                weight, b, co);
            EXPECT_LT(relative_error(fused, ref), tol)
                << dtype << " budget " << budget << " layout " << layout << " bias " << with_bias;
          }
      }
    // The mask is passed through: the official OR-mask gives other values, equally fused.
    const auto ref = cost_volume_conv_reference(frames, poses, kScales, grid, kSlots, {}, SampleMask::PaddingOnly,
                                                weight, {});
    CostVolumeConvOptions co;
    co.block_bytes = 1;
    EXPECT_LT(relative_error(cost_volume_conv(frames, poses, kScales, grid, kSlots, {}, SampleMask::PaddingOnly, weight,
                                              {}, co),
                             ref),
              tol);
  }
}

// The training case: the history needs no gradient, the current frame and the weight do; and every frame.
TEST(CostVolumeConv, GradientsMatchTheUnfusedVolume) {
  const auto grid = small_grid();
  const auto poses = random_poses(kT, 5);
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    torch::manual_seed(6);
    const auto opt = torch::TensorOptions().dtype(dtype);
    const auto base = torch::randn({kT, kC, 5, 7, 9}, opt);
    const auto base_w = torch::randn({6, kSlots * 3 * kC, 3, 3, 3}, opt) * 0.1;
    const auto base_b = torch::randn({6}, opt);
    const auto r = torch::randn({1, 6, 5, 7, 9}, opt);
    const double tol = dtype == torch::kFloat64 ? 1e-9 : 1e-5;
    for (const bool only_current : {true, false}) {
      struct Grads {
        std::vector<torch::Tensor> frames;
        torch::Tensor weight, bias;
      };
      auto run = [&](const std::function<torch::Tensor(const std::vector<torch::Tensor>&, const torch::Tensor&,
                                                        const torch::Tensor&)>& f) {
        std::vector<torch::Tensor> fr;
        for (int64_t t = 0; t < kT; ++t) {
          auto v = base[t].clone();
          if (!only_current || t == kT - 1) v.requires_grad_();
          fr.push_back(v);
        }
        auto w = base_w.clone().requires_grad_(), b = base_b.clone().requires_grad_();
        (f(fr, w, b) * r).sum().backward();
        Grads g;
        for (const auto& v : fr) g.frames.push_back(v.grad());
        g.weight = w.grad();
        g.bias = b.grad();
        return g;
      };
      const auto ref = run([&](const auto& fr, const auto& w, const auto& b) {
        return cost_volume_conv_reference(fr, poses, kScales, grid, kSlots, {}, SampleMask::StrictRange, w, b);
      });
      for (const int64_t budget : budgets(dtype))
        for (const int layout : {0, 1, 2}) {  // conv3d; depth slices NCHW; depth slices channels-last
          const bool slices = layout > 0;
          CostVolumeConvOptions co;
          co.block_bytes = budget;
          co.depth_slices = slices;
          co.channels_last_slices = layout == 2;
          const auto got = run([&](const auto& fr, const auto& w, const auto& b) {
            return cost_volume_conv(fr, poses, kScales, grid, kSlots, {}, SampleMask::StrictRange, w, b, co);
          });
          for (int64_t t = 0; t < kT; ++t) {
            ASSERT_EQ(got.frames[static_cast<size_t>(t)].defined(), ref.frames[static_cast<size_t>(t)].defined()) << t;
            if (ref.frames[static_cast<size_t>(t)].defined()) {
              EXPECT_LT(relative_error(got.frames[static_cast<size_t>(t)], ref.frames[static_cast<size_t>(t)]), tol)
                  << dtype << " frame " << t << " budget " << budget << " slices " << slices;
            }
          }
          EXPECT_LT(relative_error(got.weight, ref.weight), tol) << dtype << " budget " << budget << " slices " << slices;
          EXPECT_LT(relative_error(got.bias, ref.bias), tol) << dtype;
          // The zero-padded slots' weights get exactly zero.
          EXPECT_EQ(got.weight.narrow(1, 0, (kSlots - kT) * 3 * kC).abs().max().item<double>(), 0.0);
        }
    }
  }
}

TEST(CostVolumeConv, GradientsMatchFiniteDifferences) {
  const auto grid = small_grid();
  const auto poses = random_poses(2, 7);
  torch::manual_seed(8);
  const auto base = torch::randn({2, 2, 5, 7, 9}, torch::kFloat64);
  const auto base_w = torch::randn({3, 3 * 3 * 2, 3, 3, 3}, torch::kFloat64) * 0.2;
  const auto origins = torch::randn({5, 7, 9, 3}, torch::kFloat64);
  const auto r = torch::randn({1, 3, 5, 7, 9}, torch::kFloat64);
  CostVolumeConvOptions co;
  co.block_bytes = 2 * 2 * 5 * 7 * 9 * 8;  // blocks of two scales of one frame
  auto loss = [&](const torch::Tensor& v, const torch::Tensor& w) {
    return (cost_volume_conv(v.unbind(0), poses, kScales, grid, 3, origins, SampleMask::StrictRange, w, {}, co) * r).sum();
  };
  auto v = base.clone().requires_grad_(), w = base_w.clone().requires_grad_();
  loss(v, w).backward();
  torch::NoGradGuard no_grad;
  const double eps = 1e-6;
  for (int64_t k = 0; k < base.numel(); k += 37) {
    auto p = base.clone(), m = base.clone();
    p.view(-1)[k] += eps;
    m.view(-1)[k] -= eps;
    const double numeric = (loss(p, base_w).item<double>() - loss(m, base_w).item<double>()) / (2 * eps);
    EXPECT_NEAR(v.grad().view(-1)[k].item<double>(), numeric, 1e-7 * std::max(1.0, std::abs(numeric))) << k;
  }
  for (int64_t k = 0; k < base_w.numel(); k += 41) {
    auto p = base_w.clone(), m = base_w.clone();
    p.view(-1)[k] += eps;
    m.view(-1)[k] -= eps;
    const double numeric = (loss(base, p).item<double>() - loss(base, m).item<double>()) / (2 * eps);
    EXPECT_NEAR(w.grad().view(-1)[k].item<double>(), numeric, 1e-7 * std::max(1.0, std::abs(numeric))) << k;
  }
}

// Differentiable once: a backward asked to build a graph (double backward) is refused, not answered with zeros.
TEST(CostVolumeConv, RefusesDoubleBackward) {
  const auto grid = small_grid();
  const auto frames = torch::randn({kT, kC, 5, 7, 9}).unbind(0);
  const auto weight = torch::randn({2, kSlots * 3 * kC, 3, 3, 3}).requires_grad_();
  const auto y = cost_volume_conv(frames, random_poses(kT, 1), kScales, grid, kSlots, {}, SampleMask::StrictRange,
                                  weight, {});
  EXPECT_THROW(torch::autograd::grad({y.sum()}, {weight}, {}, /*retain_graph=*/true, /*create_graph=*/true),
               c10::Error);
  EXPECT_TRUE(torch::autograd::grad({y.sum()}, {weight})[0].defined());
}

TEST(CostVolumeConv, NoGraphWithoutGradients) {
  const auto grid = small_grid();
  const auto frames = torch::randn({kT, kC, 5, 7, 9}).unbind(0);
  const auto weight = torch::randn({2, kSlots * 3 * kC, 3, 3, 3}).requires_grad_();
  torch::NoGradGuard no_grad;
  const auto y = cost_volume_conv(frames, random_poses(kT, 1), kScales, grid, kSlots, {}, SampleMask::StrictRange,
                                  weight, {});
  EXPECT_FALSE(y.requires_grad());
}

TEST(CostVolumeConv, RejectsBadShapes) {
  const auto grid = small_grid();
  const auto frames = torch::randn({kT, kC, 5, 7, 9}).unbind(0);
  const auto poses = random_poses(kT, 1);
  const auto weight = torch::randn({2, kSlots * 3 * kC, 3, 3, 3});
  const auto call = [&](const std::vector<torch::Tensor>& f, const torch::Tensor& m, int64_t slots,
                        const torch::Tensor& w, const torch::Tensor& b) {
    return cost_volume_conv(f, m, kScales, grid, slots, {}, SampleMask::StrictRange, w, b);
  };
  EXPECT_THROW(call({}, poses, kSlots, weight, {}), c10::Error);
  EXPECT_THROW(call(frames, poses.slice(0, 0, 2), kSlots, weight, {}), c10::Error);
  EXPECT_THROW(call(frames, poses, 2, weight, {}), c10::Error);
  EXPECT_THROW(call(frames, poses, kSlots, torch::randn({2, 7, 3, 3, 3}), {}), c10::Error);
  EXPECT_THROW(call(frames, poses, kSlots, torch::randn({2, kSlots * 3 * kC, 2, 2, 2}), {}), c10::Error);
  EXPECT_THROW(call(frames, poses, kSlots, weight, torch::randn({3})), c10::Error);
  EXPECT_THROW(call({frames[0], frames[1].narrow(1, 0, 4)}, poses.slice(0, 0, 2), kSlots, weight, {}), c10::Error);
}

}  // namespace
}  // namespace cvtocc::ops
