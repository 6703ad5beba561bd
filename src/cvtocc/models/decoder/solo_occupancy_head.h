// SOLOFusion's occupancy head (SOLOOccHeadWaymo, spec §3.12): the conv decoder's layout (3x3 ConvModules, ASPP,
// a 3x3 conv widening E to Z·F) on the BEV encoder's map, the channels split per voxel **z-major** (channel
// z·F + c, where the BEVFormer family's OccConvDecoder is c-major, c·Z + z), then the predicter MLP (Linear F ->
// hidden, Softplus, Linear hidden -> classes). Paper scale: E = 256, Z·F = 16 · 64 = 1024, hidden 32.
// Parameter names: conv_layers.{i}.{conv,bn}.*, aspp_head.{aspp_modules.{i},bottleneck}.*, deconv.*,
// predicter.{0,2}.* (the last as the spec gives it, pts_bbox_head.predicter.*).
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/container/sequential.h>

#include "cvtocc/models/decoder/occupancy_decoder.h"

namespace cvtocc {

class SoloOccupancyHeadImpl : public torch::nn::Module {
 public:
  /// in: the BEV map's width; Z voxels per cell; cfg: conv_num, aspp_dilations, pillar_h (E·pillar_h = Z·F) and
  /// predicter_hidden (0: F / 2, the official 32 for F = 64).
  SoloOccupancyHeadImpl(int64_t in, int64_t Z, int64_t num_classes, const DecoderConfig& cfg);
  /// The convolutions: (1, E, H, W) -> (1, Z·F, H, W).
  torch::Tensor decode(const torch::Tensor& bev);
  /// The z-major split: (1, Z·F, H, W) -> (W, H, Z, F), channel z·F + c.
  torch::Tensor voxel_features(const torch::Tensor& decoded) const;
  /// bev (1, E, H, W) -> logits (W, H, Z, classes) = (X, Y, Z, classes).
  torch::Tensor forward(const torch::Tensor& bev);
  int64_t macs(int64_t H, int64_t W) const;
  int64_t voxel_channels() const { return F_; }

  torch::nn::ModuleList conv_layers{nullptr};
  ASPPHead aspp_head{nullptr};
  ConvModule2d deconv{nullptr};
  torch::nn::Sequential predicter{nullptr};

 private:
  int64_t in_, Z_, F_;
};
TORCH_MODULE(SoloOccupancyHead);

}  // namespace cvtocc
