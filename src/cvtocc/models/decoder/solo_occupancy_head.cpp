#include "cvtocc/models/decoder/solo_occupancy_head.h"

#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/linear.h>

namespace cvtocc {

namespace {
ConvModuleOptions conv3x3(int64_t in, int64_t out) {
  ConvModuleOptions o;
  o.in = in;
  o.out = out;
  return o;
}
}  // namespace

SoloOccupancyHeadImpl::SoloOccupancyHeadImpl(int64_t in, int64_t Z, int64_t num_classes, const DecoderConfig& cfg)
    : in_(in), Z_(Z) {
  const int64_t widened = in * cfg.pillar_h;
  TORCH_CHECK(widened % Z == 0, "SoloOccupancyHead: E · pillar_h = ", widened, " does not split over Z = ", Z,
              " voxels");
  F_ = widened / Z;
  conv_layers = register_module("conv_layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < cfg.conv_num; ++i) conv_layers->push_back(ConvModule2d(conv3x3(in, in)));
  aspp_head = register_module("aspp_head", ASPPHead(in, cfg.aspp_dilations));
  deconv = register_module("deconv", ConvModule2d(conv3x3(in, widened)));
  const int64_t hidden = cfg.predicter_hidden > 0 ? cfg.predicter_hidden : std::max<int64_t>(F_ / 2, 1);
  predicter = register_module("predicter", torch::nn::Sequential(torch::nn::Linear(F_, hidden), torch::nn::Softplus(),
                                                                 torch::nn::Linear(hidden, num_classes)));
}

torch::Tensor SoloOccupancyHeadImpl::decode(const torch::Tensor& bev) {
  auto y = bev;
  for (const auto& m : *conv_layers) y = m->as<ConvModule2dImpl>()->forward(y);
  return deconv(aspp_head(y));
}

torch::Tensor SoloOccupancyHeadImpl::voxel_features(const torch::Tensor& decoded) const {
  TORCH_CHECK(decoded.dim() == 4 && decoded.size(0) == 1 && decoded.size(1) == Z_ * F_,
              "SoloOccupancyHead: expected (1, ", Z_ * F_, ", H, W), got ", decoded.sizes());
  const int64_t H = decoded.size(2), W = decoded.size(3);
  return decoded.view({Z_, F_, H, W}).permute({3, 2, 0, 1});  // (W, H, Z, F)
}

torch::Tensor SoloOccupancyHeadImpl::forward(const torch::Tensor& bev) {
  return predicter->forward(voxel_features(decode(bev)));
}

int64_t SoloOccupancyHeadImpl::macs(int64_t H, int64_t W) const {
  int64_t total = 0;
  for (const auto& p : conv_layers->parameters()) if (p.dim() == 4) total += H * W * p.numel();
  for (const auto& p : aspp_head->parameters()) if (p.dim() == 4) total += H * W * p.numel();
  for (const auto& p : deconv->parameters()) if (p.dim() == 4) total += H * W * p.numel();
  for (const auto& p : predicter->parameters()) if (p.dim() == 2) total += H * W * Z_ * p.numel();
  return total;
}

}  // namespace cvtocc
