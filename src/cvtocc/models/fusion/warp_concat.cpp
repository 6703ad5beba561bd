#include "cvtocc/models/fusion/warp_concat.h"

#include <torch/nn/functional/vision.h>

namespace cvtocc {

WarpConcatFusionImpl::WarpConcatFusionImpl(const WarpConcatOptions& o) : opts_(o), grid_(o.grid) {
  resnet = register_module("resnet", ConcatFusionBlock(opts_.slots * opts_.channels, opts_.channels));
}

FusionOutput WarpConcatFusionImpl::forward(const torch::Tensor& bev, const torch::Tensor& ego2global) {
  namespace F = torch::nn::functional;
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
  const auto rel = relative_transforms(ego2global).to(bev.device());
  // Voxel centres (W, H, Z, 3) in float64, homogeneous.
  const auto centres = grid_.centres().to(bev.device());
  const auto homo = torch::cat({centres, torch::ones_like(centres.narrow(-1, 0, 1))}, -1);
  const Vec3 c = grid_.range_centre(), h = grid_.half_extent();
  const auto fopt = bev.options();
  const auto bias = torch::tensor({c.x, c.y, c.z}, fopt), half = torch::tensor({h.x, h.y, h.z}, fopt);
  std::vector<torch::Tensor> slots;
  for (int64_t k = 0; k < opts_.slots - T; ++k) slots.push_back(torch::zeros({C, Z, H, W}, fopt));
  for (int64_t k = 0; k + 1 < T; ++k) {
    const auto q = torch::matmul(homo, rel[k].t()).narrow(-1, 0, 3);  // (W, H, Z, 3) float64
    const auto g = ((q.to(bev.scalar_type()) - bias) / half).permute({2, 1, 0, 3}).unsqueeze(0);  // (1, Z, H, W, 3)
    auto warped = F::grid_sample(volumes[k].unsqueeze(0), g,
                                 F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(false))[0];
    if (opts_.strict_range_mask) {
      const auto lo = torch::tensor({grid_.range()[0], grid_.range()[1], grid_.range()[2]}, q.options());
      const auto hi = torch::tensor({grid_.range()[3], grid_.range()[4], grid_.range()[5]}, q.options());
      const auto inside = ((q > lo) & (q < hi)).all(-1).permute({2, 1, 0});  // (Z, H, W)
      warped = warped * inside.unsqueeze(0).to(warped.scalar_type());
    }
    slots.push_back(warped);
  }
  slots.push_back(volumes[T - 1]);
  const auto fused = resnet->forward(torch::cat(slots, 0).unsqueeze(0));  // (1, C, Z, H, W), channel t·C + c in
  out.bev = volume_to_bev(fused)[0];  // replaces the current BEV; no refine logits
  return out;
}

}  // namespace cvtocc
