// BEVDet's ResNetForBEVDet (spec §3.12: SOLOFusion's BEV encoder backbone, its BEV pre-process net and the view
// transformer's extra depth net): stages of mmdet BasicBlocks whose first block carries a plain 3x3 conv (with
// bias, no norm) of the stage's stride as its downsample; every stage's output is returned.
// Parameter names: layers.{stage}.{block}.{conv1, bn1, conv2, bn2, downsample}.
#pragma once

#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>

namespace cvtocc {

/// mmdet's BasicBlock: conv3x3(stride) -> BN -> ReLU -> conv3x3 -> BN, plus the (downsampled) input, ReLU.
class BEVDetBasicBlockImpl : public torch::nn::Module {
 public:
  /// with_downsample: a 3x3 conv in -> out of the block's stride (with bias) on the shortcut.
  BEVDetBasicBlockImpl(int64_t in, int64_t out, int64_t stride, bool with_downsample);
  torch::Tensor forward(const torch::Tensor& x);
  int64_t macs(int64_t H, int64_t W) const;  ///< for an H x W input

  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr}, downsample{nullptr};
  torch::nn::BatchNorm2d bn1{nullptr}, bn2{nullptr};

 private:
  int64_t in_, out_, stride_;
};
TORCH_MODULE(BEVDetBasicBlock);

class BEVDetResNetImpl : public torch::nn::Module {
 public:
  /// num_layer[i] blocks of num_channels[i] at stride[i] per stage.
  BEVDetResNetImpl(int64_t in_channels, const std::vector<int64_t>& num_layer, const std::vector<int64_t>& num_channels,
                   const std::vector<int64_t>& stride);
  /// (N, in, H, W) -> each stage's output, shallowest first.
  std::vector<torch::Tensor> forward(const torch::Tensor& x);
  int64_t macs(int64_t H, int64_t W) const;
  const std::vector<int64_t>& out_channels() const { return channels_; }
  const std::vector<int64_t>& strides() const { return strides_; }

  torch::nn::ModuleList layers{nullptr};  ///< one Sequential of blocks per stage

 private:
  std::vector<int64_t> channels_, strides_;
};
TORCH_MODULE(BEVDetResNet);

}  // namespace cvtocc
