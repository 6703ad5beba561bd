// CVT-Occ's Cost Volume Temporal module (spec §3.7): the line-of-sight samples of every voxel in the current and
// history volumes, TemporalNet on them, and the current volume gated by sigmoid(logit 1).
#pragma once

#include <vector>

#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/models/fusion/temporal_net.h"

namespace cvtocc {

/// BEV (N, H·W, C·Z) -> volume (N, C, Z, H, W) with e = c·Z + z and q = h·W + w (spec §3.6).
torch::Tensor bev_to_volume(const torch::Tensor& bev, int64_t channels, int64_t Z, int64_t H, int64_t W);
/// The inverse of bev_to_volume.
torch::Tensor volume_to_bev(const torch::Tensor& volume);

struct CostVolumeOptions {
  GridConfig grid;                      ///< the occupancy grid (W = X, H = Y, Z)
  int64_t channels = 16;                ///< feature channels per voxel (BEV width / Z)
  int64_t slots = 7;                    ///< sampled_queue_length: history zero-padded at the front up to it
  std::vector<double> scales;           ///< line-of-sight scales; empty = the official nine, through float32
  std::vector<int64_t> plan{16, 128, 64, 32};  ///< TemporalNet widths
};

/// How TemporalNet's conv_head reads the cost volume.
enum class CostVolumeHead {
  Auto,          ///< Fused in inference (no gradient recorded) and wherever the one volume would exceed
                 ///< CostVolumeFusionImpl::kFuseAboveBytes (paper scale); otherwise Materialised
  Fused,         ///< sampling fused with conv_head (ops::cost_volume_conv): the volume never exists in memory
  Materialised,  ///< the volume written out, then conv_head on it (in training split as forward(history, ...) says)
};

struct FusionOutput {
  torch::Tensor bev;            ///< (H·W, E) fused current BEV
  torch::Tensor refine_logits;  ///< (W, H, Z, 2) or undefined when no history was fused
};

class CostVolumeFusionImpl : public torch::nn::Module {
 public:
  explicit CostVolumeFusionImpl(const CostVolumeOptions& o);
  /// bev: (T, H·W, E) oldest -> current; ego2global: (T, 4, 4) float64. With T = 1 the current BEV passes through.
  /// origins: optional (Z, H, W, 3) float64 per-voxel line-of-sight origins (the paper's camera centres);
  /// undefined = the ego origin (official).
  FusionOutput forward(const torch::Tensor& bev, const torch::Tensor& ego2global, const torch::Tensor& origins = {});
  /// The same with the history (T − 1, H·W, E) and the current BEV (H·W, E) apart. When the current BEV needs a
  /// gradient and the history does not (training: the history comes from a no-grad pass), the history slots and
  /// the current slot are sampled apart and conv_head convolves them apart (summed), so that backward computes
  /// no gradient for the history's three quarters of the cost volume; otherwise, and with
  /// set_split_history(false), the one cost volume of forward(bev, ...). Both equal up to float summation order.
  FusionOutput forward(const torch::Tensor& history, const torch::Tensor& current, const torch::Tensor& ego2global,
                       const torch::Tensor& origins);
  /// Whether forward(history, current, ...) may split (default true; false: always the one cost volume).
  void set_split_history(bool on) { split_history_ = on; }
  /// Fused or materialised cost volume (default Auto). Both equal up to float summation order.
  void set_head_mode(CostVolumeHead mode) { head_mode_ = mode; }
  /// Auto fuses a recorded (training) pass when the one cost volume would be larger than this: 256 MiB, which
  /// the paper's 2.4 GiB volume is and the tiny configs' 0.7-23 MiB volumes are not.
  static constexpr int64_t kFuseAboveBytes = int64_t{256} << 20;
  const std::vector<double>& scales() const { return scales_; }

  TemporalNet resnet{nullptr};  ///< official key: pts_bbox_head.transformer.costvolume.resnet.*

 private:
  /// The current volume (C, Z, H, W) gated by sigmoid(logit 1) of TemporalNet's (1, 2, Z, H, W) logits.
  FusionOutput gate(const torch::Tensor& current_volume, const torch::Tensor& logits) const;
  /// Whether this pass fuses (head_mode_, and for Auto whether a gradient is recorded and the volume's size).
  bool fuse(const torch::Tensor& frame) const;
  /// The fused path: frames (C, Z, H, W) oldest -> current, rel their relative transforms.
  FusionOutput forward_fused(const std::vector<torch::Tensor>& frames, const torch::Tensor& rel,
                             const torch::Tensor& origins);
  CostVolumeOptions opts_;
  VoxelGrid grid_;
  std::vector<double> scales_;
  bool split_history_ = true;
  CostVolumeHead head_mode_ = CostVolumeHead::Auto;
};
TORCH_MODULE(CostVolumeFusion);

/// The composed relative transforms inv(P_k) · P_t (T, 4, 4) float64, identity for the last (current) frame.
torch::Tensor relative_transforms(const torch::Tensor& ego2global);

}  // namespace cvtocc
