// The custom ops on a device other than the CPU (issue 16): each op's output and gradients there equal the CPU
// kernel's on the same inputs (float64). The device comes from CVTOCC_TEST_DEVICE: `cuda` on a GPU machine
// (scripts/gpu-check.sh), `lazy` here, LibTorch's lazy-tensor device with its TorchScript backend, which runs
// on the CPU but is a device of its own: a tensor left on the host inside an op's path stops the test there
// (the lazy backend refuses a CPU operand). Unset: the tests are skipped.
#include <cstdlib>
#include <functional>
#include <optional>

#include <gtest/gtest.h>
#include <torch/csrc/lazy/ts_backend/ts_backend_impl.h>
#include <torch/torch.h>

#include "cvtocc/geometry/rigid_transform.h"
#include "cvtocc/ops/cost_volume_sampling.h"
#include "cvtocc/ops/modulated_deform_conv.h"
#include "cvtocc/ops/ms_deform_attn.h"
#include "cvtocc/ops/stereo_correlation.h"
#include "cvtocc/ops/voxel_pooling.h"

namespace cvtocc::ops {
namespace {

std::optional<torch::Device> test_device() {
  const char* spec = std::getenv("CVTOCC_TEST_DEVICE");
  if (!spec || !*spec) return std::nullopt;
  const std::string s = spec;
  if (s == "lazy") {
    static const bool started = [] {
      torch::lazy::InitTorchScriptBackend();
      return true;
    }();
    (void)started;
    return torch::Device(torch::kLazy);
  }
  return torch::Device(s);
}

#define CVTOCC_DEVICE_OR_SKIP(dev)                                                  \
  const auto dev##_opt = test_device();                                             \
  if (!dev##_opt) GTEST_SKIP() << "CVTOCC_TEST_DEVICE is not set (cuda, lazy, ...)"; \
  const torch::Device dev = *dev##_opt

/// Runs `f` on CPU inputs and on copies of them on `dev`; the outputs and the gradients of Σ out · r w.r.t.
/// every floating input agree to `tol` (the comparison on the host).
void expect_same_on_device(const torch::Device& dev, const std::vector<torch::Tensor>& inputs,
                           const std::function<torch::Tensor(const std::vector<torch::Tensor>&)>& f, double tol) {
  std::vector<torch::Tensor> host, there;
  for (const auto& t : inputs) {
    host.push_back(t.is_floating_point() ? t.detach().clone().requires_grad_() : t);
    there.push_back(t.is_floating_point() ? t.detach().to(dev).requires_grad_() : t.to(dev));
  }
  const auto out_host = f(host);
  const auto out_there = f(there);
  ASSERT_EQ(out_there.device().type(), dev.type()) << "the output left the device";
  const auto r = torch::randn(out_host.sizes(), out_host.options().requires_grad(false));
  (out_host * r).sum().backward();
  (out_there * r.to(dev)).sum().backward();
  EXPECT_LT((out_there.cpu() - out_host).abs().max().item<double>(), tol);
  for (size_t i = 0; i < inputs.size(); ++i) {
    if (!inputs[i].is_floating_point()) continue;
    ASSERT_TRUE(there[i].grad().defined()) << "input " << i;
    EXPECT_EQ(there[i].grad().device().type(), dev.type()) << "input " << i;
    EXPECT_LT((there[i].grad().cpu() - host[i].grad()).abs().max().item<double>(), tol) << "input " << i;
  }
}

TEST(OpOnDevice, MsDeformAttnEqualsTheCpuKernel) {
  CVTOCC_DEVICE_OR_SKIP(dev);
  torch::manual_seed(3);
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  const auto shapes = torch::tensor({7, 9, 4, 5}, torch::kInt64).view({2, 2});
  const auto starts = torch::tensor({0, 63}, torch::kInt64);
  const int64_t B = 2, S = 83, H = 2, D = 4, Q = 6, L = 2, P = 3;
  const auto value = torch::randn({B, S, H, D}, f64);
  const auto loc = torch::rand({B, Q, H, L, P, 2}, f64) * 1.3 - 0.15;
  const auto attn = torch::softmax(torch::randn({B, Q, H, L * P}, f64), -1).view({B, Q, H, L, P});
  expect_same_on_device(dev, {value, shapes, starts, loc, attn}, [](const std::vector<torch::Tensor>& x) {
    return ms_deform_attn(x[0], x[1], x[2], x[3], x[4]);
  }, 1e-9);
}

TEST(OpOnDevice, ModulatedDeformConvEqualsTheCpuKernel) {
  CVTOCC_DEVICE_OR_SKIP(dev);
  torch::manual_seed(4);
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  const auto x = torch::randn({2, 3, 7, 8}, f64);
  const auto offset = torch::randn({2, 18, 7, 8}, f64) * 2.0;
  const auto mask = torch::sigmoid(torch::randn({2, 9, 7, 8}, f64));
  const auto weight = torch::randn({4, 3, 3, 3}, f64);
  const auto bias = torch::randn({4}, f64);
  expect_same_on_device(dev, {x, offset, mask, weight, bias}, [](const std::vector<torch::Tensor>& t) {
    return modulated_deform_conv2d(t[0], t[1], t[2], t[3], t[4]);
  }, 1e-9);
}

TEST(OpOnDevice, VoxelPoolingEqualsTheCpuKernel) {
  CVTOCC_DEVICE_OR_SKIP(dev);
  torch::manual_seed(5);
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  const auto depth = torch::softmax(torch::randn({2, 5, 3, 4}, f64), 1);
  const auto features = torch::randn({2, 3, 4, 6}, f64);
  auto index = torch::randint(0, 11, {2, 5, 3, 4}, torch::kInt64);
  index.masked_fill_(torch::rand({2, 5, 3, 4}) < 0.3, -1);
  expect_same_on_device(dev, {depth, features, index}, [](const std::vector<torch::Tensor>& t) {
    return voxel_pooling(t[0], t[1], t[2], 11);
  }, 1e-9);
}

TEST(OpOnDevice, StereoCorrelationEqualsTheCpuKernel) {
  CVTOCC_DEVICE_OR_SKIP(dev);
  torch::manual_seed(6);
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  const auto cur = torch::randn({2, 4, 3, 5}, f64), prev = torch::randn({2, 4, 4, 6}, f64);
  const auto grid = torch::rand({2, 2, 3, 3, 5, 2}, f64) * 2.2 - 1.1;
  const auto valid = torch::rand({2, 2, 3, 3, 5}) > 0.3;
  // Gradients to cur only: the earlier features and the grid go in as they are (integer-like: not tracked).
  std::vector<torch::Tensor> host{cur.clone().requires_grad_()}, there{cur.to(dev).requires_grad_()};
  const auto a = stereo_correlation(host[0], prev, grid, valid, 2);
  const auto b = stereo_correlation(there[0], prev.to(dev), grid.to(dev), valid.to(dev), 2);
  ASSERT_EQ(b.device().type(), dev.type());
  const auto r = torch::randn(a.sizes(), f64);
  (a * r).sum().backward();
  (b * r.to(dev)).sum().backward();
  EXPECT_LT((b.cpu() - a).abs().max().item<double>(), 1e-9);
  EXPECT_LT((there[0].grad().cpu() - host[0].grad()).abs().max().item<double>(), 1e-9);
}

TEST(OpOnDevice, CostVolumeSampleEqualsTheCpuKernel) {
  CVTOCC_DEVICE_OR_SKIP(dev);
  torch::manual_seed(5);
  GridConfig g;
  g.point_cloud_range = {-4.5, -3.5, -1.0, 4.5, 3.5, 1.5};
  g.voxel_size = {1.0, 1.0, 0.5};
  const VoxelGrid grid(g);
  const auto poses = torch::stack({RigidTransform::from_yaw(0.1, {0.7, -0.4, 0.05}).to_tensor(),
                                   RigidTransform::from_yaw(-0.05, {0.3, 0.2, 0.0}).to_tensor(),
                                   torch::eye(4, torch::kFloat64)});
  const auto vol = torch::randn({3, 2, 5, 7, 9}, torch::kFloat64);
  const std::vector<double> scales = {0.8, 1.0, 1.15};
  // The relative poses stay on the host (core/device.h), as the network passes them.
  for (const bool with_origins : {false, true}) {
    const auto origins = with_origins ? torch::randn({5, 7, 9, 3}, torch::kFloat64) * 0.5 : torch::Tensor();
    expect_same_on_device(dev, {vol}, [&](const std::vector<torch::Tensor>& t) {
      return cost_volume_sample(t[0], poses, scales, grid, 4, origins);
    }, 1e-9);
  }
}

}  // namespace
}  // namespace cvtocc::ops
