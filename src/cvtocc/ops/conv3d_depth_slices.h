// A 3-D convolution computed as one batched 2-D convolution over the depth slices plus a shifted sum.
//
// oneDNN's direct 3-D convolution is slow on the small, thin volumes of the tiny configs (16 -> 16 channels at
// 8 x 50 x 50 runs at ≈ 3 GFLOP/s on this machine) while its 2-D convolution is fast. For stride 1 and dilation 1:
//   y[:, :, z] = Σ_dz conv2d(x[:, :, z + dz − p], w[:, :, dz])
// so all k_d kernel slices are stacked along the output channels of one conv2d over the N·D depth slices, and
// the k_d partial outputs are added with their depth shifts (zeros outside, i.e. zero padding in depth).
// Autograd differentiates it through conv2d and the shifted sum's own backward (depth_shift_sum, one pass over
// the planes each way on CPU); `conv3d_reference` (torch::conv3d) and `depth_shift_sum_reference` (padded
// slices summed by ATen, differentiated by autograd) stay beside them.
#pragma once

#include <array>

#include <torch/types.h>

namespace cvtocc::ops {

/// x (N, C, D, H, W), weight (O, C, kd, kh, kw), bias (O) or undefined; stride 1, dilation 1, groups 1,
/// padding (pd, ph, pw). Same result as torch::conv3d up to float summation order.
/// `fused_sum`: the shifted sum through depth_shift_sum (CPU) rather than its ATen reference.
/// `channels_last`: the 2-D convolution on the slices in the channels-last layout (faster on oneDNN; the same
/// result up to float summation order) rather than NCHW.
torch::Tensor conv3d_depth_slices(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                  const std::array<int64_t, 3>& padding, bool fused_sum = true,
                                  bool channels_last = false);

/// The shifted sum: partial (N·D, kd·O, h, w), the conv2d of the depth slices with the kernel's depth slices
/// stacked along the output channels -> (N, O, Dout, h, w) contiguous, out[n, o, z] = Σ_dz partial[n·D + z + dz − pd,
/// dz·O + o] over the input depths that exist. CPU; for float32 and float64 the same bits as the reference in both
/// directions. A channels-last partial is read as it is (no copy) and gets its gradient channels-last. A bfloat16
/// partial (a convolution under autocast) is summed into a float32 output, its gradient bfloat16.
torch::Tensor depth_shift_sum(const torch::Tensor& partial, int64_t N, int64_t D, int64_t kd, int64_t O, int64_t pd,
                              int64_t Dout);
/// The reference: shifted, zero-padded slices summed with ATen ops (any device).
torch::Tensor depth_shift_sum_reference(const torch::Tensor& partial, int64_t N, int64_t D, int64_t kd, int64_t O,
                                        int64_t pd, int64_t Dout);

/// x (N, C, D, H, W) -> (N·D, C, H, W) channels-last, i.e. (N, D, H, W, C) in memory, in `type`: the 2-D batch
/// of the channels-last depth slices. One blocked transposition (CPU, float32 / float64 / bfloat16 either way),
/// differentiable once (the gradient comes back in x's type, contiguous NCDHW); ATen's permute + contiguous + to
/// elsewhere and for an input that is already channels-last 3-D.
torch::Tensor channels_last_slices(const torch::Tensor& x, c10::ScalarType type);
/// The reference: permute, contiguous and to with ATen (any device).
torch::Tensor channels_last_slices_reference(const torch::Tensor& x, c10::ScalarType type);

/// The reference: torch::conv3d with the same arguments.
torch::Tensor conv3d_reference(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                               const std::array<int64_t, 3>& padding);

}  // namespace cvtocc::ops
