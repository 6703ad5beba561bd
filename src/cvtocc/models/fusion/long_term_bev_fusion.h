// SOLOFusion's long-term BEV fusion (spec §3.12): the BEVs of earlier frames, warped into the current frame,
// each with a time channel, reduced and concatenated with the current BEV.
//
//   warp:    the current BEV's cell (i, j) at the metric centre p_t = (x_min + (i + ½)dx, y_min + (j + ½)dy, 0)
//            reads history BEV k at P_k⁻¹ P_t p_t (P = ego2global), converted back to a cell index and sampled
//            bilinearly with align_corners = true (index 0 and X − 1 at −1 and +1; zeros outside).
//   fusion:  every map (current first, then the history in the order given) gets a time channel of
//            age · time_step, the age in frames (0 for the current map; a history map's true age: the authors'
//            sweep time, so a new scene's copies of its first frame are young) and goes through history_keyframe_time_conv
//            (1x1 C + 1 -> C, BN, ReLU; one module shared by the maps); the maps are concatenated and
//            history_keyframe_cat_conv (1x1 frames·C -> out, BN, ReLU) reduces them.
#pragma once

#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>

#include "cvtocc/geometry/voxel_grid.h"

namespace cvtocc {

/// The sampling grid (K, Y, X, 2) in grid_sample's normalised (x, y) with align_corners = true that brings the
/// history BEVs with poses history_ego2global (K, 4, 4) into the frame of pose ego2global (4, 4), float32.
torch::Tensor bev_warp_grid(const torch::Tensor& history_ego2global, const torch::Tensor& ego2global,
                            const VoxelGrid& grid);
/// history (K, C, Y, X) warped into the current frame (see the file comment).
torch::Tensor warp_bev_history(const torch::Tensor& history, const torch::Tensor& history_ego2global,
                               const torch::Tensor& ego2global, const VoxelGrid& grid);

class LongTermBevFusionImpl : public torch::nn::Module {
 public:
  /// frames: the current BEV and frames − 1 history BEVs, each of `channels`; out: the fused width.
  LongTermBevFusionImpl(int64_t channels, int64_t frames, int64_t out, double time_step);
  /// current (1, C, Y, X), the warped history (frames − 1, C, Y, X) and each history map's age in frames
  /// (frames − 1 of them) -> (1, out, Y, X).
  torch::Tensor forward(const torch::Tensor& current, const torch::Tensor& warped_history,
                        const std::vector<int64_t>& history_ages);
  int64_t macs(int64_t H, int64_t W) const;
  int64_t frames() const { return frames_; }

  torch::nn::Sequential history_keyframe_time_conv{nullptr};  ///< 0 Conv2d, 1 BN, 2 ReLU
  torch::nn::Sequential history_keyframe_cat_conv{nullptr};   ///< 0 Conv2d, 1 BN, 2 ReLU

 private:
  int64_t channels_, frames_, out_;
  double time_step_;
};
TORCH_MODULE(LongTermBevFusion);

}  // namespace cvtocc
