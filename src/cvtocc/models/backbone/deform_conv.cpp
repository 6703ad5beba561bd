#include "cvtocc/models/backbone/deform_conv.h"

#include <cmath>

#include <torch/nn/init.h>

namespace cvtocc {

ModulatedDeformConv2dPackImpl::ModulatedDeformConv2dPackImpl(int64_t in, int64_t out, int64_t stride,
                                                             int64_t padding, int64_t dilation)
    : opts_{stride, padding, dilation} {
  weight = register_parameter("weight", torch::empty({out, in, 3, 3}));
  // mmcv's ModulatedDeformConv2d.init_weights: U(-1/sqrt(in·9), 1/sqrt(in·9)).
  const double bound = 1.0 / std::sqrt(static_cast<double>(in * 9));
  torch::NoGradGuard no_grad;
  weight.uniform_(-bound, bound);
  conv_offset = register_module(
      "conv_offset",
      torch::nn::Conv2d(torch::nn::Conv2dOptions(in, 27, 3).stride(stride).padding(padding).dilation(dilation)));
  zero_offsets();
}

void ModulatedDeformConv2dPackImpl::zero_offsets() {
  torch::NoGradGuard no_grad;
  conv_offset->weight.zero_();
  conv_offset->bias.zero_();
}

torch::Tensor ModulatedDeformConv2dPackImpl::forward(const torch::Tensor& x) { return forward_with_weight(x, weight, {}); }

torch::Tensor ModulatedDeformConv2dPackImpl::forward_with_weight(const torch::Tensor& x, const torch::Tensor& w,
                                                                 const torch::Tensor& bias) {
  auto out = conv_offset(x);
  auto offset = out.narrow(1, 0, 18);
  auto mask = torch::sigmoid(out.narrow(1, 18, 9));
  return ops::modulated_deform_conv2d(x, offset, mask, w, bias, opts_);
}

int64_t ModulatedDeformConv2dPackImpl::macs(int64_t H, int64_t W) const {
  const int64_t Ho = conv_output_size(H, 3, opts_.stride, opts_.padding, opts_.dilation);
  const int64_t Wo = conv_output_size(W, 3, opts_.stride, opts_.padding, opts_.dilation);
  // The deformable GEMM, the offset conv, and 4 bilinear taps per sampled column entry.
  const int64_t in = weight.size(1);
  return (weight.numel() + conv_offset->weight.numel() + 4 * in * 9) * Ho * Wo;
}

int64_t conv2d_macs(const torch::nn::Conv2dImpl& conv, int64_t H, int64_t W, int64_t* Ho, int64_t* Wo) {
  const auto& o = conv.options;
  const auto k = o.kernel_size();
  const auto s = o.stride();
  const auto d = o.dilation();
  // Every conv of the network pads by dilation·(kernel − 1)/2 ("same" for stride 1).
  const int64_t h = conv_output_size(H, k->at(0), s->at(0), d->at(0) * (k->at(0) - 1) / 2, d->at(0));
  const int64_t w = conv_output_size(W, k->at(1), s->at(1), d->at(1) * (k->at(1) - 1) / 2, d->at(1));
  if (Ho) *Ho = h;
  if (Wo) *Wo = w;
  return conv.weight.numel() * h * w;
}

}  // namespace cvtocc
