// mmdet's FPN as the BEVFormer family configures it (spec §3.2): 1x1 lateral convs, a nearest-neighbour
// top-down path, 3x3 output convs, and extra levels by 3x3 stride-2 convs on ReLU of the last output
// (add_extra_convs='on_output', relu_before_extra_convs=True). No norm, no activation, convs with bias.
// Parameter names: lateral_convs.{i}.conv.*, fpn_convs.{i}.conv.* (the extra levels continue fpn_convs).
#pragma once

#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/conv.h>

#include "cvtocc/core/config.h"
#include "cvtocc/models/layer_macs.h"

namespace cvtocc {

struct NeckConfig {
  int64_t out_channels = 256;
  int64_t num_outs = 4;
  void visit(ConfigVisitor& v);
};

/// A bias-carrying Conv2d under the submodule name `conv` (mmcv ConvModule without norm and activation).
class PlainConvModuleImpl : public torch::nn::Module {
 public:
  PlainConvModuleImpl(int64_t in, int64_t out, int64_t kernel, int64_t stride);
  torch::Tensor forward(const torch::Tensor& x) { return conv(x); }
  torch::nn::Conv2d conv{nullptr};
};
TORCH_MODULE(PlainConvModule);

class FPNImpl : public torch::nn::Module {
 public:
  FPNImpl(const std::vector<int64_t>& in_channels, const NeckConfig& cfg);
  /// The backbone maps, shallowest first -> num_outs maps of out_channels, shallowest first.
  std::vector<torch::Tensor> forward(const std::vector<torch::Tensor>& inputs);
  /// Multiply-accumulates given the input maps' sizes (h, w), shallowest first.
  int64_t macs(const std::vector<std::pair<int64_t, int64_t>>& sizes) const;
  /// The profiler range of forward() (layer_macs.h).
  static std::string scope() { return layer_scope("img_neck"); }

  torch::nn::ModuleList lateral_convs{nullptr}, fpn_convs{nullptr};

 private:
  int64_t num_ins_ = 0, num_outs_ = 0;
};
TORCH_MODULE(FPN);

}  // namespace cvtocc
