#include "cvtocc/models/fusion/cost_volume.h"

#include "cvtocc/geometry/line_of_sight.h"
#include "cvtocc/geometry/mat4.h"
#include "cvtocc/ops/cost_volume_conv.h"
#include "cvtocc/ops/cost_volume_sampling.h"

namespace cvtocc {

torch::Tensor bev_to_volume(const torch::Tensor& bev, int64_t channels, int64_t Z, int64_t H, int64_t W) {
  TORCH_CHECK(bev.dim() == 3 && bev.size(1) == H * W && bev.size(2) == channels * Z, "bev_to_volume: expected (N, ",
              H * W, ", ", channels * Z, "), got ", bev.sizes());
  // (N, H·W, C·Z) -> (N, H, W, C, Z) -> (N, C, Z, H, W)
  return bev.view({bev.size(0), H, W, channels, Z}).permute({0, 3, 4, 1, 2});
}

torch::Tensor volume_to_bev(const torch::Tensor& volume) {
  TORCH_CHECK(volume.dim() == 5, "volume_to_bev: expected (N, C, Z, H, W), got ", volume.sizes());
  const int64_t N = volume.size(0), C = volume.size(1), Z = volume.size(2), H = volume.size(3), W = volume.size(4);
  // (N, C, Z, H, W) -> (N, H, W, C, Z) -> (N, H·W, C·Z)
  return volume.permute({0, 3, 4, 1, 2}).reshape({N, H * W, C * Z});
}

torch::Tensor relative_transforms(const torch::Tensor& ego2global) {
  TORCH_CHECK(ego2global.dim() == 3 && ego2global.size(1) == 4 && ego2global.size(2) == 4,
              "relative_transforms: expected (T, 4, 4), got ", ego2global.sizes());
  const int64_t T = ego2global.size(0);
  const Mat4 current = Mat4::from_tensor(ego2global[T - 1]);
  std::vector<torch::Tensor> out;
  for (int64_t k = 0; k + 1 < T; ++k) out.push_back((Mat4::from_tensor(ego2global[k]).inverse() * current).to_tensor());
  out.push_back(torch::eye(4, torch::kFloat64));
  return torch::stack(out);
}

CostVolumeFusionImpl::CostVolumeFusionImpl(const CostVolumeOptions& o)
    : opts_(o), grid_(o.grid), scales_(o.scales.empty() ? round_scales_to_float32(default_line_of_sight_scales()) : o.scales) {
  const int64_t in = opts_.slots * static_cast<int64_t>(scales_.size()) * opts_.channels;
  resnet = register_module("resnet", TemporalNet(in, opts_.plan, 2));
}

FusionOutput CostVolumeFusionImpl::forward(const torch::Tensor& bev, const torch::Tensor& ego2global,
                                           const torch::Tensor& origins) {
  const int64_t T = bev.size(0), Z = grid_.size_z(), H = grid_.size_y(), W = grid_.size_x();
  TORCH_CHECK(bev.dim() == 3 && ego2global.size(0) == T, "CostVolumeFusion: expected bev (T, H·W, E) and ego2global (T, 4, 4), got ",
              bev.sizes(), " and ", ego2global.sizes());
  TORCH_CHECK(T <= opts_.slots, "CostVolumeFusion: ", T, " frames exceed the ", opts_.slots, " slots");
  FusionOutput out;
  if (T == 1) {  // no history: the current BEV passes through (spec §3.7)
    out.bev = bev[0];
    return out;
  }
  const auto volumes = bev_to_volume(bev, opts_.channels, Z, H, W);  // (T, C, Z, H, W)
  if (fuse(volumes[0])) return forward_fused(volumes.unbind(0), relative_transforms(ego2global), origins);
  const auto cost = ops::cost_volume_sample(volumes, relative_transforms(ego2global), scales_, grid_, opts_.slots, origins);
  return gate(volumes[T - 1], resnet->forward(cost.unsqueeze(0)));
}

FusionOutput CostVolumeFusionImpl::forward(const torch::Tensor& history, const torch::Tensor& current,
                                           const torch::Tensor& ego2global, const torch::Tensor& origins) {
  const int64_t Z = grid_.size_z(), H = grid_.size_y(), W = grid_.size_x();
  const auto now = bev_to_volume(current.unsqueeze(0), opts_.channels, Z, H, W);
  if (history.defined() && history.size(0) > 0 && fuse(now[0])) {
    TORCH_CHECK(history.dim() == 3 && ego2global.size(0) == history.size(0) + 1,
                "CostVolumeFusion: expected history (T - 1, H·W, E) and ego2global (T, 4, 4), got ", history.sizes(),
                " and ", ego2global.sizes());
    auto frames = bev_to_volume(history, opts_.channels, Z, H, W).unbind(0);
    frames.push_back(now[0]);
    return forward_fused(frames, relative_transforms(ego2global), origins);
  }
  const bool split = split_history_ && history.defined() && history.size(0) > 0 && torch::GradMode::is_enabled() &&
                     current.requires_grad() && !history.requires_grad();
  if (!split) {
    return forward(history.defined() && history.size(0) > 0 ? torch::cat({history, current.unsqueeze(0)})
                                                            : current.unsqueeze(0),
                   ego2global, origins);
  }
  const int64_t T = history.size(0) + 1;
  TORCH_CHECK(history.dim() == 3 && current.dim() == 2 && ego2global.size(0) == T,
              "CostVolumeFusion: expected history (T - 1, H·W, E), current (H·W, E) and ego2global (T, 4, 4), got ",
              history.sizes(), ", ", current.sizes(), " and ", ego2global.sizes());
  TORCH_CHECK(T <= opts_.slots, "CostVolumeFusion: ", T, " frames exceed the ", opts_.slots, " slots");
  // Every frame's samples depend on that frame alone, so the two calls give the channels of the one cost
  // volume: the history's (slots − 1) · S · C first (zero-padded at the front), then the current frame's S · C.
  const auto rel = relative_transforms(ego2global);
  const auto past = bev_to_volume(history, opts_.channels, Z, H, W);
  const auto past_cost = ops::cost_volume_sample(past, rel.slice(0, 0, T - 1), scales_, grid_, opts_.slots - 1, origins);
  const auto now_cost = ops::cost_volume_sample(now, rel.slice(0, T - 1, T), scales_, grid_, 1, origins);
  return gate(now[0], resnet->forward_parts({past_cost.unsqueeze(0), now_cost.unsqueeze(0)}));
}

bool CostVolumeFusionImpl::fuse(const torch::Tensor& frame) const {
  switch (head_mode_) {
    case CostVolumeHead::Fused: return true;
    case CostVolumeHead::Materialised: return false;
    case CostVolumeHead::Auto: break;
  }
  const int64_t volume_bytes = opts_.slots * static_cast<int64_t>(scales_.size()) * frame.numel() *
                               static_cast<int64_t>(frame.element_size());
  return !torch::GradMode::is_enabled() || volume_bytes > kFuseAboveBytes;
}

FusionOutput CostVolumeFusionImpl::forward_fused(const std::vector<torch::Tensor>& frames, const torch::Tensor& rel,
                                                 const torch::Tensor& origins) {
  TORCH_CHECK(static_cast<int64_t>(frames.size()) <= opts_.slots, "CostVolumeFusion: ", frames.size(),
              " frames exceed the ", opts_.slots, " slots");
  const auto& head = resnet->conv_head->conv->options;
  // The op convolves with stride 1, dilation 1 and padding k / 2: TemporalNet's conv_head (3x3x3, padding 1).
  TORCH_CHECK((*head.stride())[0] == 1 && (*head.dilation())[0] == 1 && resnet->conv_head->conv->weight.size(2) == 3,
              "CostVolumeFusion: the fused head needs conv_head with stride 1, dilation 1 and a 3x3x3 kernel");
  ops::CostVolumeConvOptions o;
  // Training recomputes every block in the backward: it keeps the block size its figures were measured with.
  if (torch::GradMode::is_enabled()) o.block_bytes = ops::CostVolumeConvOptions::kTrainingBlockBytes;
  o.depth_slices = resnet->conv_head->uses_depth_slices(frames[0].size(1) * frames[0].size(2) * frames[0].size(3));
  o.fused_depth_sum = resnet->conv_head->fused_depth_sum();
  o.channels_last_slices = resnet->conv_head->channels_last_slices();
  const auto logits = resnet->forward_with_head([&](const torch::Tensor& weight, const torch::Tensor& bias) {
    return ops::cost_volume_conv(frames, rel, scales_, grid_, opts_.slots, origins, ops::SampleMask::StrictRange, weight,
                                 bias, o);
  });
  return gate(frames.back(), logits);
}

FusionOutput CostVolumeFusionImpl::gate(const torch::Tensor& current_volume, const torch::Tensor& logits) const {
  FusionOutput out;
  // Gate the current volume by sigmoid of logit 1 (channel 0 only enters the refine loss).
  const auto fused = current_volume * torch::sigmoid(logits[0][1]).unsqueeze(0);
  out.bev = volume_to_bev(fused.unsqueeze(0))[0];
  out.refine_logits = logits[0].permute({3, 2, 1, 0});  // (2, Z, H, W) -> (W, H, Z, 2)
  return out;
}

}  // namespace cvtocc
