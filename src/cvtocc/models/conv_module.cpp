#include "cvtocc/models/conv_module.h"

#include <torch/nn/functional/activation.h>

#include "cvtocc/ops/conv3d_depth_slices.h"

namespace cvtocc {

ConvModule3dImpl::ConvModule3dImpl(const ConvModuleOptions& o) : opts_(o), relu_(o.relu) {
  TORCH_CHECK(o.in > 0 && o.out > 0, "ConvModule3d: expected positive channel counts, got ", o.in, " -> ", o.out);
  conv = register_module("conv", torch::nn::Conv3d(torch::nn::Conv3dOptions(o.in, o.out, o.kernel)
                                                       .stride(o.stride)
                                                       .padding(o.padding)
                                                       .dilation(o.dilation)
                                                       .bias(!o.norm)));
  if (o.norm) bn = register_module("bn", torch::nn::BatchNorm3d(torch::nn::BatchNormOptions(o.out).eps(1e-5).momentum(0.1)));
}

torch::Tensor ConvModule3dImpl::forward(const torch::Tensor& x) {
  // Stride-1, undilated kernels with depth > 1 go through the depth-slice form (same result, far faster on
  // the thin volumes of TemporalNet and WarpConcat); everything else is torch's conv3d.
  torch::Tensor y;
  if (opts_.kernel > 1 && opts_.stride == 1 && opts_.dilation == 1) {
    y = ops::conv3d_depth_slices(x, conv->weight, conv->bias, {opts_.padding, opts_.padding, opts_.padding});
  } else {
    y = conv(x);
  }
  if (bn) y = bn(y);
  return relu_ ? torch::relu(y) : y;
}

ConvModule2dImpl::ConvModule2dImpl(const ConvModuleOptions& o) : relu_(o.relu) {
  TORCH_CHECK(o.in > 0 && o.out > 0, "ConvModule2d: expected positive channel counts, got ", o.in, " -> ", o.out);
  conv = register_module("conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(o.in, o.out, o.kernel)
                                                       .stride(o.stride)
                                                       .padding(o.padding)
                                                       .dilation(o.dilation)
                                                       .bias(!o.norm)));
  if (o.norm) bn = register_module("bn", torch::nn::BatchNorm2d(torch::nn::BatchNormOptions(o.out).eps(1e-5).momentum(0.1)));
}

torch::Tensor ConvModule2dImpl::forward(const torch::Tensor& x) {
  auto y = conv(x);
  if (bn) y = bn(y);
  return relu_ ? torch::relu(y) : y;
}

}  // namespace cvtocc
