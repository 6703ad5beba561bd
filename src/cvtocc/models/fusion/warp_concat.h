// The WarpConcat baseline (spec §3.9): history volumes warped into the current frame at the voxel centres,
// concatenated with the current volume (zero slots in front), and fused by a bottleneck residual block whose
// output replaces the current BEV.
#pragma once

#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/models/fusion/cost_volume.h"

namespace cvtocc {

struct WarpConcatOptions {
  GridConfig grid;
  int64_t channels = 16;  ///< feature channels per voxel
  int64_t slots = 7;      ///< zero-padded at the front up to this many frames
  /// The official range mask is built with OR and never masks (spec §3.9, §8.2): only grid_sample's zero
  /// padding acts. true applies the strict in-range mask the authors presumably meant.
  bool strict_range_mask = false;
};

class WarpConcatFusionImpl : public torch::nn::Module {
 public:
  explicit WarpConcatFusionImpl(const WarpConcatOptions& o);
  /// bev: (T, H·W, E) oldest -> current; ego2global: (T, 4, 4) float64. With T = 1 the current BEV passes through.
  FusionOutput forward(const torch::Tensor& bev, const torch::Tensor& ego2global);

  ConcatFusionBlock resnet{nullptr};  ///< official key: pts_bbox_head.transformer.concatconv.resnet.*

 private:
  WarpConcatOptions opts_;
  VoxelGrid grid_;
};
TORCH_MODULE(WarpConcatFusion);

}  // namespace cvtocc
