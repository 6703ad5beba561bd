#include "cvtocc/models/fusion/warp_concat.h"

#include "cvtocc/ops/cost_volume_sampling.h"

namespace cvtocc {

WarpConcatFusionImpl::WarpConcatFusionImpl(const WarpConcatOptions& o) : opts_(o), grid_(o.grid) {
  resnet = register_module("resnet", ConcatFusionBlock(opts_.slots * opts_.channels, opts_.channels));
}

FusionOutput WarpConcatFusionImpl::forward(const torch::Tensor& bev, const torch::Tensor& ego2global) {
  const int64_t T = bev.size(0), C = opts_.channels, Z = grid_.size_z(), H = grid_.size_y(), W = grid_.size_x();
  TORCH_CHECK(bev.dim() == 3 && ego2global.size(0) == T, "WarpConcatFusion: expected bev (T, H·W, E) and ego2global (T, 4, 4), got ",
              bev.sizes(), " and ", ego2global.sizes());
  TORCH_CHECK(T <= opts_.slots, "WarpConcatFusion: ", T, " frames exceed the ", opts_.slots, " slots");
  FusionOutput out;
  if (T == 1) {
    out.bev = bev[0];
    return out;
  }
  const auto volumes = bev_to_volume(bev, C, Z, H, W);  // (T, C, Z, H, W)
  // The history warped into the current frame at the voxel centres: the cost volume's sampling at the one
  // line-of-sight scale 1 (exactly the centres), zero slots in front, channel t·C + c; the current volume
  // joins unwarped as the last slot.
  const auto rel = relative_transforms(ego2global).to(bev.device());
  const auto mask = opts_.strict_range_mask ? ops::SampleMask::StrictRange : ops::SampleMask::PaddingOnly;
  const auto warped = ops::cost_volume_sample(volumes.slice(0, 0, T - 1), rel.slice(0, 0, T - 1), {1.0}, grid_,
                                              opts_.slots - 1, {}, mask);
  const auto fused = resnet->forward(torch::cat({warped, volumes[T - 1]}, 0).unsqueeze(0));  // (1, C, Z, H, W), channel t·C + c in
  out.bev = volume_to_bev(fused)[0];  // replaces the current BEV; no refine logits
  return out;
}

}  // namespace cvtocc
