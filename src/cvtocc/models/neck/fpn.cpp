#include "cvtocc/models/neck/fpn.h"

#include <ATen/record_function.h>
#include <torch/nn/functional/upsampling.h>
#include <torch/nn/init.h>

#include "cvtocc/models/backbone/deform_conv.h"

namespace cvtocc {

void NeckConfig::visit(ConfigVisitor& v) {
  field(v, "out_channels", out_channels, "channels of every FPN output (the encoder's embed_dims)");
  field(v, "num_outs", num_outs, "output levels: one per backbone stage, then extra stride-2 levels");
  v.check(out_channels > 0, "out_channels", "must be positive");
  v.check(num_outs > 0, "num_outs", "must be positive");
}

PlainConvModuleImpl::PlainConvModuleImpl(int64_t in, int64_t out, int64_t kernel, int64_t stride) {
  conv = register_module("conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, kernel)
                                                       .stride(stride)
                                                       .padding(kernel / 2)
                                                       .bias(true)));
  // mmdet FPN init: Xavier uniform weights, zero bias.
  torch::NoGradGuard no_grad;
  torch::nn::init::xavier_uniform_(conv->weight);
  conv->bias.zero_();
}

FPNImpl::FPNImpl(const std::vector<int64_t>& in_channels, const NeckConfig& cfg)
    : num_ins_(static_cast<int64_t>(in_channels.size())), num_outs_(cfg.num_outs) {
  TORCH_CHECK(num_outs_ >= num_ins_, "FPN: num_outs (", num_outs_, ") below the number of inputs (", num_ins_, ")");
  lateral_convs = register_module("lateral_convs", torch::nn::ModuleList());
  fpn_convs = register_module("fpn_convs", torch::nn::ModuleList());
  for (int64_t c : in_channels) {
    lateral_convs->push_back(PlainConvModule(c, cfg.out_channels, 1, 1));
    fpn_convs->push_back(PlainConvModule(cfg.out_channels, cfg.out_channels, 3, 1));
  }
  for (int64_t i = num_ins_; i < num_outs_; ++i) {
    fpn_convs->push_back(PlainConvModule(cfg.out_channels, cfg.out_channels, 3, 2));
  }
}

std::vector<torch::Tensor> FPNImpl::forward(const std::vector<torch::Tensor>& inputs) {
  TORCH_CHECK(static_cast<int64_t>(inputs.size()) == num_ins_, "FPN: expected ", num_ins_, " inputs, got ",
              inputs.size());
  RECORD_USER_SCOPE(scope());  // a named range for the op profiler
  std::vector<torch::Tensor> laterals;
  for (int64_t i = 0; i < num_ins_; ++i) laterals.push_back(lateral_convs[i]->as<PlainConvModuleImpl>()->forward(inputs[i]));
  namespace F = torch::nn::functional;
  for (int64_t i = num_ins_ - 1; i > 0; --i) {
    const std::vector<int64_t> size{laterals[i - 1].size(2), laterals[i - 1].size(3)};
    laterals[i - 1] = laterals[i - 1] + F::interpolate(laterals[i], F::InterpolateFuncOptions().size(size).mode(torch::kNearest));
  }
  std::vector<torch::Tensor> outs;
  for (int64_t i = 0; i < num_ins_; ++i) outs.push_back(fpn_convs[i]->as<PlainConvModuleImpl>()->forward(laterals[i]));
  for (int64_t i = num_ins_; i < num_outs_; ++i) {
    outs.push_back(fpn_convs[i]->as<PlainConvModuleImpl>()->forward(torch::relu(outs.back())));
  }
  return outs;
}

int64_t FPNImpl::macs(const std::vector<std::pair<int64_t, int64_t>>& sizes) const {
  int64_t total = 0, h = 0, w = 0;
  for (int64_t i = 0; i < num_ins_; ++i) {
    total += conv2d_macs(*lateral_convs->ptr(i)->as<PlainConvModuleImpl>()->conv, sizes[i].first, sizes[i].second);
    total += conv2d_macs(*fpn_convs->ptr(i)->as<PlainConvModuleImpl>()->conv, sizes[i].first, sizes[i].second, &h, &w);
  }
  for (int64_t i = num_ins_; i < num_outs_; ++i) {
    total += conv2d_macs(*fpn_convs->ptr(i)->as<PlainConvModuleImpl>()->conv, h, w, &h, &w);
  }
  return total;
}

}  // namespace cvtocc
