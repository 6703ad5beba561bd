// mmcv's ModulatedDeformConv2dPack: a 3x3 modulated deformable convolution (DCNv2) whose offsets and masks
// come from its own `conv_offset` (27 = 3·9 outputs: 18 offsets in mmcv's (Δy, Δx) tap order, then 9
// modulation logits through a sigmoid). Used for conv2 of the ResNet blocks in the DCN stages (spec §3.1).
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>

#include "cvtocc/ops/modulated_deform_conv.h"

namespace cvtocc {

class ModulatedDeformConv2dPackImpl : public torch::nn::Module {
 public:
  /// A bias-free deformable conv in -> out with a 3x3 kernel (as ResNet builds it); conv_offset has the same
  /// stride, padding and dilation and is zero-initialised, so the layer starts as a plain convolution.
  ModulatedDeformConv2dPackImpl(int64_t in, int64_t out, int64_t stride = 1, int64_t padding = 1,
                                int64_t dilation = 1);
  /// (N, in, H, W) -> (N, out, Ho, Wo)
  torch::Tensor forward(const torch::Tensor& x);
  /// The same with another weight (out, in, 3, 3) and a bias (out) or none: a BatchNorm folded in.
  torch::Tensor forward_with_weight(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias);
  /// Zero offsets and modulation logits: the layer acts as a plain convolution with masks 1/2.
  void zero_offsets();
  /// Multiply-accumulates of the offset conv and the deformable conv for an input of H x W.
  int64_t macs(int64_t H, int64_t W) const;

  torch::Tensor weight;                    ///< (out, in, 3, 3): official key `conv2.weight`
  torch::nn::Conv2d conv_offset{nullptr};  ///< official key `conv2.conv_offset.*`

 private:
  ops::DeformConvOptions opts_;
};
TORCH_MODULE(ModulatedDeformConv2dPack);

/// Output size of a convolution along one axis.
inline int64_t conv_output_size(int64_t in, int64_t kernel, int64_t stride, int64_t padding, int64_t dilation) {
  return (in + 2 * padding - dilation * (kernel - 1) - 1) / stride + 1;
}

/// Multiply-accumulates of a Conv2d on an H x W input (bias not counted), for convs padded by
/// dilation·(kernel − 1)/2 as all of the network's are; the output size goes to Ho, Wo when given.
int64_t conv2d_macs(const torch::nn::Conv2dImpl& conv, int64_t H, int64_t W, int64_t* Ho = nullptr,
                    int64_t* Wo = nullptr);

}  // namespace cvtocc
