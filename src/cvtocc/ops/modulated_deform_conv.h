// Modulated deformable convolution v2 (DCNv2; mmcv's ModulatedDeformConv2d), used in ResNet stages 3 and 4
// (spec §3.1). One deformable group, one convolution group.
//
//   input   (N, C, H, W)
//   offset  (N, 2·kh·kw, Ho, Wo): for kernel tap k = i·kw + j, channel 2k is Δy and 2k + 1 is Δx (mmcv's order)
//   mask    (N, kh·kw, Ho, Wo): modulation, already through the sigmoid
//   weight  (C_out, C, kh, kw), bias (C_out) or undefined
//   returns (N, C_out, Ho, Wo)
//
// Tap k of output (y, x) samples the input bilinearly at (y·s − p + i·d + Δy, x·s − p + j·d + Δx) in pixel
// coordinates (pixel centres on integers), zero outside the image, and multiplies it by the mask.
// modulated_deform_conv2d is im2col by a direct kernel (custom backward) followed by a GEMM;
// modulated_deform_conv2d_reference builds the same columns with grid_sample, as the reference.
// Without a gradient and on a channels-last CPU input (the backbone's layout in inference) it builds its columns
// by output position instead, each bilinear corner a contiguous run of channels, and returns a channels-last
// output straight from the GEMM (the same values up to the GEMM's summation order).
#pragma once

#include <torch/types.h>

namespace cvtocc::ops {

struct DeformConvOptions {
  int64_t stride = 1;
  int64_t padding = 1;
  int64_t dilation = 1;
};

torch::Tensor modulated_deform_conv2d(const torch::Tensor& input, const torch::Tensor& offset,
                                      const torch::Tensor& mask, const torch::Tensor& weight,
                                      const torch::Tensor& bias, const DeformConvOptions& opts = {});

torch::Tensor modulated_deform_conv2d_reference(const torch::Tensor& input, const torch::Tensor& offset,
                                                const torch::Tensor& mask, const torch::Tensor& weight,
                                                const torch::Tensor& bias, const DeformConvOptions& opts = {});

/// The sampled, modulated columns (N, C·kh·kw, Ho·Wo), row c·K + k: the differentiable core of the op.
torch::Tensor modulated_deform_im2col(const torch::Tensor& input, const torch::Tensor& offset,
                                      const torch::Tensor& mask, int64_t kernel_h, int64_t kernel_w,
                                      const DeformConvOptions& opts = {});

}  // namespace cvtocc::ops
