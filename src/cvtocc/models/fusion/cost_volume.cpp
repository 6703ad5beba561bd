#include "cvtocc/models/fusion/cost_volume.h"

#include "cvtocc/geometry/line_of_sight.h"
#include "cvtocc/geometry/mat4.h"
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
  const auto cost = ops::cost_volume_sample(volumes, relative_transforms(ego2global), scales_, grid_, opts_.slots, origins);
  const auto logits = resnet->forward(cost.unsqueeze(0));  // (1, 2, Z, H, W)
  // Gate the current volume by sigmoid of logit 1 (channel 0 only enters the refine loss).
  const auto fused = volumes[T - 1] * torch::sigmoid(logits[0][1]).unsqueeze(0);
  out.bev = volume_to_bev(fused.unsqueeze(0))[0];
  out.refine_logits = logits[0].permute({3, 2, 1, 0});  // (2, Z, H, W) -> (W, H, Z, 2)
  return out;
}

}  // namespace cvtocc
