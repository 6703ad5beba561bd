// The 3-D networks of the temporal-fusion modules (spec §3.8, §3.9), under the official attribute names.
#pragma once

#include "cvtocc/models/layer_macs.h"

#include <vector>

#include <torch/nn/modules/container/sequential.h>

#include "cvtocc/models/conv_module.h"

namespace cvtocc {

/// out = ReLU(conv2(conv1(x)) + downsample(x)); the 1x1x1 downsample is always present, also when in == out.
class ResidualBlock3dImpl : public torch::nn::Module {
 public:
  ResidualBlock3dImpl(int64_t in, int64_t out);
  /// (N, in, Z, H, W) -> (N, out, Z, H, W)
  torch::Tensor forward(const torch::Tensor& x);
  ConvModule3d conv1{nullptr}, conv2{nullptr}, downsample{nullptr};
};
TORCH_MODULE(ResidualBlock3d);

/// CVT-Occ's TemporalNet on the cost volume: conv_head (3x3x3, BN, ReLU), layer1..3 (two residual blocks each,
/// the first changing the width), conv_back (1x1x1, BN, no activation) to 2 logits. Default plan [16, 128, 64, 32]
/// on 1008 = 7 x 9 x 16 input channels: 2,545,636 parameters.
class TemporalNetImpl : public torch::nn::Module {
 public:
  TemporalNetImpl(int64_t in_channels, const std::vector<int64_t>& plan = {16, 128, 64, 32}, int64_t out_channels = 2);
  /// (N, in, Z, H, W) -> (N, out, Z, H, W) raw (batch-normalised) logits
  torch::Tensor forward(const torch::Tensor& x);
  /// The same on the channel concatenation of `parts` (see ConvModule3d::forward_parts).
  torch::Tensor forward_parts(const std::vector<torch::Tensor>& parts);
  /// The same with conv_head's convolution computed by the caller (see ConvModule3d::forward_with): the fused
  /// cost volume, whose input never exists as a tensor.
  torch::Tensor forward_with_head(const ConvModule3dImpl::Convolution& head_convolution);
  /// The profiler ranges of forward (conv_head, layer1..3, conv_back) with their multiply-accumulates on a grid
  /// of `voxels` voxels.
  LayerMacsList layer_macs(int64_t voxels) const;
  static std::string scope(const std::string& part) { return layer_scope("temporal_net." + part); }
  ConvModule3d conv_head{nullptr}, conv_back{nullptr};
  torch::nn::Sequential layer1{nullptr}, layer2{nullptr}, layer3{nullptr};
};
TORCH_MODULE(TemporalNet);

/// WarpConcat's fusion block (PanoOcc's bottleneck residual): ReLU(conv3(conv2(conv1(x))) + downsample(x)),
/// 1x1x1 / 3x3x3 / 1x1x1 with BN; 10,880 parameters for 112 -> 16.
class ConcatFusionBlockImpl : public torch::nn::Module {
 public:
  ConcatFusionBlockImpl(int64_t in_channels = 112, int64_t channels = 16);
  /// (N, in, Z, H, W) -> (N, channels, Z, H, W), non-negative
  torch::Tensor forward(const torch::Tensor& x);
  ConvModule3d conv1{nullptr}, conv2{nullptr}, conv3{nullptr}, downsample{nullptr};
};
TORCH_MODULE(ConcatFusionBlock);

}  // namespace cvtocc
