// mmdet's ResNet (spec §3.1): depths 18/34 (BasicBlock) and 50/101 (Bottleneck), caffe or pytorch stride
// placement, frozen stages, frozen and eval-mode BatchNorm, chosen output stages, and DCNv2 for conv2 of the
// blocks in the chosen stages. Parameter names equal mmdet's (conv1, bn1, layer{1..4}.{j}.conv{1,2,3},
// bn{1,2,3}, downsample.{0,1}; DCN adds conv2.conv_offset), so official checkpoints load under
// `img_backbone.`.
#pragma once

#include "cvtocc/models/layer_macs.h"

#include <string>
#include <utility>
#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>

#include "cvtocc/core/config.h"
#include "cvtocc/models/backbone/deform_conv.h"

namespace cvtocc {

/// Where a ResNet block's stride sits.
enum class ResNetStyle {
  Caffe,    ///< on the first 1x1 conv (the official ResNet-101-DCN)
  Pytorch,  ///< on the 3x3 conv
};

struct BackboneConfig {
  int64_t depth = 101;
  ResNetStyle style = ResNetStyle::Caffe;
  int64_t frozen_stages = 1;
  std::vector<int64_t> out_indices{1, 2, 3};
  std::vector<int64_t> dcn_stages{0, 0, 1, 1};
  bool norm_eval = true;
  bool norm_requires_grad = false;
  void visit(ConfigVisitor& v);
};

/// One residual block: BasicBlock (two 3x3 convs, expansion 1) or Bottleneck (1x1, 3x3, 1x1, expansion 4).
class ResNetBlockImpl : public torch::nn::Module {
 public:
  ResNetBlockImpl(bool bottleneck, int64_t in, int64_t planes, int64_t stride, bool caffe, bool dcn);
  torch::Tensor forward(const torch::Tensor& x) { return forward_folded(x, false); }
  /// fold_norm: every BatchNorm folded into the convolution before it (inference only: the caller checks that
  /// no gradient is recorded and the norms use their running statistics). Equal up to rounding.
  torch::Tensor forward_folded(const torch::Tensor& x, bool fold_norm);
  int64_t out_channels() const { return out_; }
  /// Multiply-accumulates for an H x W input; the output size goes to Ho, Wo.
  int64_t macs(int64_t H, int64_t W, int64_t* Ho, int64_t* Wo) const;

  torch::nn::Conv2d conv1{nullptr}, conv3{nullptr};
  torch::nn::Conv2d conv2{nullptr};           ///< plain 3x3 conv2, or
  ModulatedDeformConv2dPack conv2_dcn{nullptr};  ///< its DCN replacement (registered as `conv2`)
  torch::nn::BatchNorm2d bn1{nullptr}, bn2{nullptr}, bn3{nullptr};
  torch::nn::Sequential downsample{nullptr};  ///< 0: 1x1 conv, 1: BN (first block of a stage only)

 private:
  bool bottleneck_;
  int64_t out_ = 0, stride_ = 1;
  bool caffe_ = true;
};
TORCH_MODULE(ResNetBlock);

class ResNetImpl : public torch::nn::Module {
 public:
  explicit ResNetImpl(const BackboneConfig& cfg);
  /// (N, 3, H, W) -> the feature maps of the out_indices stages, shallowest first.
  std::vector<torch::Tensor> forward(const torch::Tensor& images);
  /// Keeps frozen stages and (with norm_eval) every BatchNorm in eval mode.
  void train(bool on = true) override;
  /// In inference (the backbone in eval mode, no gradient recorded) every BatchNorm folded into the convolution
  /// before it (default) or run apart. Training, and the no-grad history pass of a training step (the module
  /// in train mode), never fold: their bits stay those of conv then norm.
  void set_fold_norm(bool on) { fold_norm_ = on; }
  /// Channels of each returned map.
  std::vector<int64_t> out_channels() const;
  /// Multiply-accumulates of one image of H x W.
  int64_t macs(int64_t H, int64_t W) const;
  /// The size (h, w) of each returned map for an H x W image.
  std::vector<std::pair<int64_t, int64_t>> out_sizes(int64_t H, int64_t W) const;
  /// The profiler ranges of forward(): the stem (with the max-pool) and each stage it runs, with the
  /// multiply-accumulates of one H x W image.
  LayerMacsList layer_macs(int64_t H, int64_t W) const;
  static std::string stem_scope() { return layer_scope("img_backbone.stem"); }
  static std::string stage_scope(int64_t s) { return layer_scope("img_backbone.layer" + std::to_string(s + 1)); }

  torch::nn::Conv2d conv1{nullptr};
  torch::nn::BatchNorm2d bn1{nullptr};
  std::vector<torch::nn::Sequential> layers;  ///< layer1..layer4

 private:
  BackboneConfig cfg_;
  std::vector<int64_t> stage_channels_;
  bool fold_norm_ = true;
};
TORCH_MODULE(ResNet);

}  // namespace cvtocc
