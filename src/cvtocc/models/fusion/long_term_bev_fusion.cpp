#include "cvtocc/models/fusion/long_term_bev_fusion.h"

#include <torch/nn/functional/vision.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/conv.h>

namespace cvtocc {

torch::Tensor bev_warp_grid(const torch::Tensor& history_ego2global, const torch::Tensor& ego2global,
                            const VoxelGrid& grid) {
  TORCH_CHECK(history_ego2global.dim() == 3 && history_ego2global.size(1) == 4 && history_ego2global.size(2) == 4 &&
                  ego2global.sizes() == torch::IntArrayRef({4, 4}),
              "bev_warp_grid: expected history poses (K, 4, 4) and a pose (4, 4), got ", history_ego2global.sizes(),
              " and ", ego2global.sizes());
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  const int64_t X = grid.size_x(), Y = grid.size_y();
  const auto& r = grid.range();
  const auto& v = grid.voxel_size();
  const auto xs = (torch::arange(X, f64) + 0.5) * v[0] + r[0], ys = (torch::arange(Y, f64) + 0.5) * v[1] + r[1];
  const auto yy = ys.view({Y, 1}).expand({Y, X}), xx = xs.view({1, X}).expand({Y, X});
  const auto p = torch::stack({xx, yy, torch::zeros_like(xx), torch::ones_like(xx)}, -1);  // (Y, X, 4)
  const auto hist = history_ego2global.to(torch::kCPU, torch::kFloat64);
  const auto cur = ego2global.to(torch::kCPU, torch::kFloat64);
  const auto m = torch::matmul(torch::inverse(hist), cur);  // (K, 4, 4): current ego -> history ego
  const auto q = torch::einsum("kij,yxj->kyxi", {m, p});
  const auto ik = (q.select(-1, 0) - r[0]) / v[0] - 0.5, jk = (q.select(-1, 1) - r[1]) / v[1] - 0.5;
  const auto gx = ik * (2.0 / static_cast<double>(X - 1)) - 1.0, gy = jk * (2.0 / static_cast<double>(Y - 1)) - 1.0;
  return torch::stack({gx, gy}, -1).to(torch::kFloat32);
}

torch::Tensor warp_bev_history(const torch::Tensor& history, const torch::Tensor& history_ego2global,
                               const torch::Tensor& ego2global, const VoxelGrid& grid) {
  TORCH_CHECK(history.dim() == 4 && history.size(0) == history_ego2global.size(0) &&
                  history.size(2) == grid.size_y() && history.size(3) == grid.size_x(),
              "warp_bev_history: expected history (", history_ego2global.size(0), ", C, ", grid.size_y(), ", ",
              grid.size_x(), "), got ", history.sizes());
  namespace F = torch::nn::functional;
  const auto g = bev_warp_grid(history_ego2global, ego2global, grid).to(history.device(), history.scalar_type());
  return F::grid_sample(history, g,
                        F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(true));
}

namespace {
torch::nn::Sequential conv_bn_relu(int64_t in, int64_t out) {
  return torch::nn::Sequential(torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 1)),
                               torch::nn::BatchNorm2d(torch::nn::BatchNormOptions(out)), torch::nn::ReLU());
}
}  // namespace

LongTermBevFusionImpl::LongTermBevFusionImpl(int64_t channels, int64_t frames, int64_t out, double time_step)
    : channels_(channels), frames_(frames), out_(out), time_step_(time_step) {
  TORCH_CHECK(frames >= 1, "LongTermBevFusion: expected at least the current frame, got ", frames);
  history_keyframe_time_conv = register_module("history_keyframe_time_conv", conv_bn_relu(channels + 1, channels));
  history_keyframe_cat_conv = register_module("history_keyframe_cat_conv", conv_bn_relu(channels * frames, out));
}

torch::Tensor LongTermBevFusionImpl::forward(const torch::Tensor& current, const torch::Tensor& warped_history,
                                             const std::vector<int64_t>& history_ages) {
  TORCH_CHECK(current.dim() == 4 && current.size(0) == 1 && current.size(1) == channels_,
              "LongTermBevFusion: expected the current BEV (1, ", channels_, ", Y, X), got ", current.sizes());
  TORCH_CHECK(warped_history.dim() == 4 && warped_history.size(0) == frames_ - 1 &&
                  warped_history.sizes().slice(1) == current.sizes().slice(1),
              "LongTermBevFusion: expected the history (", frames_ - 1, ", ", channels_, ", ", current.size(2), ", ",
              current.size(3), "), got ", warped_history.sizes());
  TORCH_CHECK(static_cast<int64_t>(history_ages.size()) == frames_ - 1, "LongTermBevFusion: expected ", frames_ - 1,
              " history ages, got ", history_ages.size());
  const auto maps = torch::cat({current, warped_history}, 0);  // (frames, C, Y, X)
  std::vector<double> times{0.0};  // the current map's
  for (int64_t a : history_ages) times.push_back(static_cast<double>(a) * time_step_);
  const auto t = torch::tensor(times, torch::kFloat64).to(maps.options()).view({frames_, 1, 1, 1});
  const auto timed = torch::cat({maps, t.expand({frames_, 1, maps.size(2), maps.size(3)})}, 1);
  const auto reduced = history_keyframe_time_conv->forward(timed);  // (frames, C, Y, X)
  return history_keyframe_cat_conv->forward(reduced.reshape({1, frames_ * channels_, maps.size(2), maps.size(3)}));
}

int64_t LongTermBevFusionImpl::macs(int64_t H, int64_t W) const {
  return H * W * (frames_ * (channels_ + 1) * channels_ + frames_ * channels_ * out_);
}

}  // namespace cvtocc
