// Occupancy decoders (spec §3.10, §3.13): BEV features -> per-voxel class logits.
//   conv (Waymo OccConvDecoder): 3 ConvModules, ASPP (dilation 1 as a 1x1 kernel, then 3x3 with dilations
//     3, 6, 9; no pooling branch) with a 3x3 bottleneck, a 3x3 "deconv" to E·pillar_h channels, split per
//     voxel as channel k -> (c = k div Z, z = k mod Z); then the predicter MLP (Linear, Softplus, Linear).
//   mlp (nuScenes): a per-cell MLP E -> hidden -> Z·F split z-major (channel = z·F + c), then the predicter.
// Output logits are (X, Y, Z, classes) = (w, h, z, class).
#pragma once

#include <string>
#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/container/sequential.h>

#include "cvtocc/core/config.h"
#include "cvtocc/models/conv_module.h"
#include "cvtocc/models/layer_macs.h"

namespace cvtocc {

/// The occupancy decoder of each dataset's network.
enum class DecoderKind {
  Conv,  ///< Waymo: OccConvDecoder (convs, ASPP, per-voxel MLP)
  Mlp,   ///< nuScenes: per-cell MLP
};

struct DecoderConfig {
  DecoderKind kind = DecoderKind::Conv;
  int64_t conv_num = 3;
  std::vector<int64_t> aspp_dilations{1, 3, 6, 9};
  int64_t pillar_h = 4;
  int64_t mlp_hidden = 512;
  int64_t mlp_out = 512;
  int64_t predicter_hidden = 0;
  void visit(ConfigVisitor& v);
};

/// mmseg ASPP without the pooling branch, under the names aspp_modules.{i} and bottleneck.
class ASPPHeadImpl : public torch::nn::Module {
 public:
  ASPPHeadImpl(int64_t channels, const std::vector<int64_t>& dilations);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::ModuleList aspp_modules{nullptr};
  ConvModule2d bottleneck{nullptr};
};
TORCH_MODULE(ASPPHead);

/// The Waymo conv decoder (official key prefix transformer.decoder.).
class OccConvDecoderImpl : public torch::nn::Module {
 public:
  OccConvDecoderImpl(int64_t embed_dims, const DecoderConfig& cfg);
  /// (N, E, H, W) -> (N, E·pillar_h, H, W)
  torch::Tensor forward(const torch::Tensor& x);
  int64_t macs(int64_t H, int64_t W) const;
  torch::nn::ModuleList conv_layers{nullptr};
  ASPPHead aspp_head{nullptr};
  ConvModule2d deconv{nullptr};
};
TORCH_MODULE(OccConvDecoder);

/// The whole decoding path: decoder + predicter.
class OccupancyDecoderImpl : public torch::nn::Module {
 public:
  /// Registers `decoder` and `predicter` (the official names after `transformer.`).
  OccupancyDecoderImpl(int64_t embed_dims, int64_t Z, int64_t num_classes, const DecoderConfig& cfg);
  /// bev (H·W, E) with q = h·W + w -> logits (W, H, Z, classes)
  torch::Tensor forward(const torch::Tensor& bev, int64_t H, int64_t W);
  int64_t macs(int64_t H, int64_t W) const;
  /// The profiler range of forward(): the decoder and the predicter (layer_macs.h).
  static std::string scope() { return layer_scope("decoder"); }
  /// Per-voxel feature width entering the predicter.
  int64_t voxel_channels() const { return voxel_channels_; }

  OccConvDecoder conv_decoder{nullptr};  ///< kind conv: registered as `decoder`
  torch::nn::Sequential mlp_decoder{nullptr};  ///< kind mlp: registered as `decoder` (0 Linear, 1 Softplus, 2 Linear)
  torch::nn::Sequential predicter{nullptr};   ///< 0 Linear, 1 Softplus, 2 Linear

 private:
  DecoderConfig cfg_;
  int64_t Z_, voxel_channels_;
};
TORCH_MODULE(OccupancyDecoder);

}  // namespace cvtocc
