#include "cvtocc/models/decoder/occupancy_decoder.h"

#include <ATen/record_function.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/linear.h>

#include "cvtocc/models/backbone/deform_conv.h"

namespace cvtocc {

void DecoderConfig::visit(ConfigVisitor& v) {
  enum_field(v, "kind", kind, {{"conv", DecoderKind::Conv}, {"mlp", DecoderKind::Mlp}},
             "conv: Waymo OccConvDecoder (convs, ASPP, per-voxel MLP); mlp: nuScenes per-cell MLP");
  field(v, "conv_num", conv_num, "conv: leading 3x3 ConvModules");
  field(v, "aspp_dilations", aspp_dilations, "conv: ASPP branch dilations (1 = a 1x1 kernel)");
  field(v, "pillar_h", pillar_h, "conv: the last conv widens E to E * pillar_h, split over Z voxels");
  field(v, "mlp_hidden", mlp_hidden, "mlp: hidden width of the per-cell MLP");
  field(v, "mlp_out", mlp_out, "mlp: output width of the per-cell MLP (Z x per-voxel width)");
  field(v, "predicter_hidden", predicter_hidden, "hidden width of the per-voxel predicter (0 = twice its input)");
  v.check(conv_num >= 0, "conv_num", "must be non-negative");
  v.check(!aspp_dilations.empty(), "aspp_dilations", "must not be empty");
  v.check(pillar_h >= 1, "pillar_h", "must be at least 1");
  v.check(predicter_hidden >= 0, "predicter_hidden", "must be non-negative");
}

namespace {
ConvModuleOptions conv2d(int64_t in, int64_t out, int64_t k, int64_t dilation = 1) {
  ConvModuleOptions o;
  o.in = in;
  o.out = out;
  o.kernel = k;
  o.padding = k == 1 ? 0 : dilation;
  o.dilation = dilation;
  return o;
}
}  // namespace

ASPPHeadImpl::ASPPHeadImpl(int64_t c, const std::vector<int64_t>& dilations) {
  aspp_modules = register_module("aspp_modules", torch::nn::ModuleList());
  for (int64_t d : dilations) aspp_modules->push_back(ConvModule2d(d == 1 ? conv2d(c, c, 1) : conv2d(c, c, 3, d)));
  bottleneck = register_module("bottleneck", ConvModule2d(conv2d(c * static_cast<int64_t>(dilations.size()), c, 3)));
}

torch::Tensor ASPPHeadImpl::forward(const torch::Tensor& x) {
  std::vector<torch::Tensor> branches;
  for (const auto& m : *aspp_modules) branches.push_back(m->as<ConvModule2dImpl>()->forward(x));
  return bottleneck(torch::cat(branches, 1));
}

OccConvDecoderImpl::OccConvDecoderImpl(int64_t E, const DecoderConfig& cfg) {
  conv_layers = register_module("conv_layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < cfg.conv_num; ++i) conv_layers->push_back(ConvModule2d(conv2d(E, E, 3)));
  aspp_head = register_module("aspp_head", ASPPHead(E, cfg.aspp_dilations));
  deconv = register_module("deconv", ConvModule2d(conv2d(E, E * cfg.pillar_h, 3)));
}

torch::Tensor OccConvDecoderImpl::forward(const torch::Tensor& x) {
  auto y = x;
  for (const auto& m : *conv_layers) y = m->as<ConvModule2dImpl>()->forward(y);
  return deconv(aspp_head(y));
}

int64_t OccConvDecoderImpl::macs(int64_t H, int64_t W) const {
  int64_t total = 0;
  for (const auto& m : modules(false)) {
    if (const auto* c = m->as<torch::nn::Conv2dImpl>()) total += conv2d_macs(*c, H, W);
  }
  return total;
}

OccupancyDecoderImpl::OccupancyDecoderImpl(int64_t E, int64_t Z, int64_t num_classes, const DecoderConfig& cfg)
    : cfg_(cfg), Z_(Z) {
  if (cfg.kind == DecoderKind::Conv) {
    TORCH_CHECK((E * cfg.pillar_h) % Z == 0, "OccupancyDecoder: E·pillar_h = ", E * cfg.pillar_h,
                " is not divisible by the ", Z, " height voxels");
    voxel_channels_ = E * cfg.pillar_h / Z;
    conv_decoder = register_module("decoder", OccConvDecoder(E, cfg));
  } else {
    TORCH_CHECK(cfg.mlp_out % Z == 0, "OccupancyDecoder: mlp_out ", cfg.mlp_out, " is not divisible by the ", Z,
                " height voxels");
    voxel_channels_ = cfg.mlp_out / Z;
    mlp_decoder = register_module("decoder", torch::nn::Sequential(torch::nn::Linear(E, cfg.mlp_hidden), torch::nn::Softplus(),
                                                                   torch::nn::Linear(cfg.mlp_hidden, cfg.mlp_out)));
  }
  const int64_t hidden = cfg.predicter_hidden > 0 ? cfg.predicter_hidden : 2 * voxel_channels_;
  predicter = register_module("predicter", torch::nn::Sequential(torch::nn::Linear(voxel_channels_, hidden),
                                                                 torch::nn::Softplus(),
                                                                 torch::nn::Linear(hidden, num_classes)));
}

torch::Tensor OccupancyDecoderImpl::forward(const torch::Tensor& bev, int64_t H, int64_t W) {
  const int64_t E = bev.size(1);
  torch::Tensor voxels;  // (W, H, Z, F)
  RECORD_USER_SCOPE(scope());  // a named range for the op profiler: the decoder and the predicter
  if (conv_decoder) {
    const auto x = bev.view({H, W, E}).permute({2, 0, 1}).unsqueeze(0);  // (1, E, H, W)
    const auto y = conv_decoder(x);                                      // (1, F·Z, H, W), k = c·Z + z
    voxels = y.view({voxel_channels_, Z_, H, W}).permute({3, 2, 1, 0});
  } else {
    const auto cells = bev.view({H, W, E}).transpose(0, 1);  // (W, H, E)
    voxels = mlp_decoder->forward(cells).view({W, H, Z_, voxel_channels_});  // z-major
  }
  return predicter->forward(voxels);
}

int64_t OccupancyDecoderImpl::macs(int64_t H, int64_t W) const {
  int64_t total = 0;
  if (conv_decoder) {
    total += conv_decoder->macs(H, W);
  } else {
    for (const auto& p : mlp_decoder->parameters()) {
      if (p.dim() == 2) total += H * W * p.numel();
    }
  }
  for (const auto& p : predicter->parameters()) {
    if (p.dim() == 2) total += H * W * Z_ * p.numel();
  }
  return total;
}

}  // namespace cvtocc
