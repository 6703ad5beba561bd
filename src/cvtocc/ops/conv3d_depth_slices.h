// A 3-D convolution computed as one batched 2-D convolution over the depth slices plus a shifted sum.
//
// oneDNN's direct 3-D convolution is slow on the small, thin volumes of the tiny configs (16 -> 16 channels at
// 8 x 50 x 50 runs at ≈ 3 GFLOP/s on this machine) while its 2-D convolution is fast. For stride 1 and dilation 1:
//   y[:, :, z] = Σ_dz conv2d(x[:, :, z + dz − p], w[:, :, dz])
// so all k_d kernel slices are stacked along the output channels of one conv2d over the N·D depth slices, and
// the k_d partial outputs are added with their depth shifts (zeros outside, i.e. zero padding in depth).
// Autograd differentiates it through conv2d; `conv3d_reference` (torch::conv3d) stays beside it.
#pragma once

#include <array>

#include <torch/types.h>

namespace cvtocc::ops {

/// x (N, C, D, H, W), weight (O, C, kd, kh, kw), bias (O) or undefined; stride 1, dilation 1, groups 1,
/// padding (pd, ph, pw). Same result as torch::conv3d up to float summation order.
torch::Tensor conv3d_depth_slices(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                  const std::array<int64_t, 3>& padding);

/// The reference: torch::conv3d with the same arguments.
torch::Tensor conv3d_reference(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                               const std::array<int64_t, 3>& padding);

}  // namespace cvtocc::ops
