// The cost volume's sampling step (spec §3.7 steps 3-12) as one op: for every voxel of the current grid,
// points along the line of sight (s · p about the ego origin, or about a per-voxel origin) are warped into each frame and sampled there
// trilinearly, written straight into TemporalNet's input layout. Neither per-scale feature copies nor per-point
// matrices are materialised (spec §8.3): the only memory beyond the inputs and the output is a channels-last copy
// of one frame and a few rows of scratch per thread. The output is a zeros_large_cpu tensor (pre-faulted huge
// pages: at paper scale the 2.4 GiB output's page faults would otherwise cost more than the sampling).
// Each output row (frame, scale, z, y) computes its samples in vectorised loops and sums each sample's channels
// in SIMD registers, in grid_sample's order, so that float32 results equal the reference's bit for bit.
//
//   volumes        (T, C, Z, H, W): the frames' feature volumes, oldest first, current last (H = Y, W = X)
//   curr_to_frame  (T, 4, 4) float64: inv(P_k) · P_t per frame (identity for the current frame)
//   scales         the S line-of-sight scales (pass them through float32 to reproduce the official bits)
//   slots          T_max ≥ T: missing history is zero at the front (the real frames fill the last T slots)
//   origins        optional (Z, H, W, 3) float64: each voxel's line-of-sight origin o, the points being
//                  o + s · (p − o) (the paper's camera centre); undefined = the ego origin, s · p (official)
//   returns        (slots · S · C, Z, H, W), channel (t · S + s) · C + c
//
//   mask           StrictRange (the cost volume, spec §3.7 step 9): a sample is zero when its warped point is not
//                  strictly inside the grid's range; PaddingOnly (WarpConcat's official OR-mask, which never
//                  masks, spec §3.9): only the zero padding acts, so a point just outside the range still takes
//                  the taps of the border voxels it reaches
//
// A sample is also zero when it falls outside the volume (grid_sample's zero padding, align_corners = false).
// Gradients flow to `volumes`.
#pragma once

#include <vector>

#include <torch/types.h>

#include "cvtocc/geometry/voxel_grid.h"

namespace cvtocc::ops {

/// Which warped samples count: those strictly inside the grid's range, or all that reach the volume.
enum class SampleMask { StrictRange, PaddingOnly };

torch::Tensor cost_volume_sample(const torch::Tensor& volumes, const torch::Tensor& curr_to_frame,
                                 const std::vector<double>& scales, const VoxelGrid& grid, int64_t slots,
                                 const torch::Tensor& origins = {}, SampleMask mask = SampleMask::StrictRange);

/// The plain formulation of the official code: warp all points, then grid_sample each frame's volume once per
/// scale, then mask and lay out. Memory-hungry by design; the reference for tests and benchmarks.
torch::Tensor cost_volume_sample_reference(const torch::Tensor& volumes, const torch::Tensor& curr_to_frame,
                                           const std::vector<double>& scales, const VoxelGrid& grid, int64_t slots,
                                           const torch::Tensor& origins = {},
                                           SampleMask mask = SampleMask::StrictRange);

}  // namespace cvtocc::ops
