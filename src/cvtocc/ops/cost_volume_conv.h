// The cost volume's sampling fused with the first 3-D convolution that reads it (TemporalNet's conv_head,
// spec §3.8): conv3d(cost_volume_sample(frames), weight), computed block by block so that the
// slots · S · C-channel cost volume (2.4 GiB at paper scale) never exists in memory.
//
// A convolution is linear in its input channels, so conv(V, w) = Σ_b conv(V_b, w_b) over any partition of the
// channels into blocks b, w_b being the matching input-channel slice of the weight. A block here is a run of
// (frame, scale) pairs of the volume's channel order (t · S + s) · C + c: several whole frames when a frame is
// small, a run of one frame's scales when it is large (at most `block_bytes` of samples each, one scale at
// the least). Each block is sampled (cost_volume_sample on those frames and scales, the same values as the
// whole volume's channels), convolved with its weight slice and added to the output, then freed. The
// zero-padded slots of missing history contribute nothing and are skipped.
//
// Gradients: to every frame that requires one and to the weight. Nothing of the cost volume is kept for the
// backward: it samples each block again (with the sampling op's own backward) and runs the convolution's
// backward on it with the incoming gradient, one block at a time (recomputation, as activation
// checkpointing). Differentiable once (no double backward).
//
// Equal to the unfused `cost_volume_conv_reference` (the one volume, then one convolution) up to float
// summation order: the sum over blocks reorders the convolution's sum over input channels.
#pragma once

#include <array>
#include <vector>

#include <torch/types.h>

#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/ops/cost_volume_sampling.h"

namespace cvtocc::ops {

struct CostVolumeConvOptions {
  /// Samples per block at most (one scale of one frame at least). 48 MiB is one scale of a paper-scale frame
  /// (41 MB): with the large-block allocator the smallest blocks are the fastest in inference and hold the fused
  /// head under 0.5 GB (`bench cost-volume --preset paper --parts fused-head --block-mib N`, docs/performance.md).
  int64_t block_bytes = kInferenceBlockBytes;
  static constexpr int64_t kInferenceBlockBytes = int64_t{48} << 20;
  /// What CostVolumeFusion uses where a gradient is recorded (paper-scale training; measured at this size).
  static constexpr int64_t kTrainingBlockBytes = int64_t{192} << 20;
  /// How each block is convolved: through conv3d_depth_slices (small volumes, where oneDNN's 3-D convolution is
  /// slow) or torch::conv3d; `fused_depth_sum` as in conv3d_depth_slices.
  bool depth_slices = false;
  bool fused_depth_sum = true;
  /// The depth slices' 2-D convolution channels-last (conv3d_depth_slices' `channels_last`).
  bool channels_last_slices = false;
};

/// frames: T ≤ slots tensors (C, Z, H, W), oldest first, current last (each may or may not require a gradient);
/// curr_to_frame (T, 4, 4) float64, scales, grid, slots, origins, mask: as cost_volume_sample;
/// weight (O, slots · S · C, k, k, k) with odd k (padding k / 2, stride 1), bias (O) or undefined.
/// Returns (1, O, Z, H, W) = conv3d(cost_volume_sample(stack(frames), ...).unsqueeze(0), weight, bias).
torch::Tensor cost_volume_conv(const std::vector<torch::Tensor>& frames, const torch::Tensor& curr_to_frame,
                               const std::vector<double>& scales, const VoxelGrid& grid, int64_t slots,
                               const torch::Tensor& origins, SampleMask mask, const torch::Tensor& weight,
                               const torch::Tensor& bias, const CostVolumeConvOptions& options = {});

/// The unfused composition it replaces: the whole cost volume through cost_volume_sample, then torch::conv3d.
torch::Tensor cost_volume_conv_reference(const std::vector<torch::Tensor>& frames, const torch::Tensor& curr_to_frame,
                                         const std::vector<double>& scales, const VoxelGrid& grid, int64_t slots,
                                         const torch::Tensor& origins, SampleMask mask, const torch::Tensor& weight,
                                         const torch::Tensor& bias);

/// The blocks cost_volume_conv would use: each a run of whole frames [frame_begin, frame_end) with all S scales,
/// or one frame with the scales [scale_begin, scale_end). Exposed for tests and benchmarks.
struct CostVolumeBlock {
  int64_t frame_begin, frame_end, scale_begin, scale_end;
};
std::vector<CostVolumeBlock> cost_volume_blocks(int64_t frames, int64_t scales, int64_t bytes_per_frame_scale,
                                                int64_t block_bytes);

}  // namespace cvtocc::ops
