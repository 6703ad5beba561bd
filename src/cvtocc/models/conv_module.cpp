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

torch::Tensor ConvModule3dImpl::convolve(const torch::Tensor& x, const torch::Tensor& weight,
                                         const torch::Tensor& bias) const {
  // Stride-1, undilated kernels with depth > 1 on small volumes go through the depth-slice form: the same
  // result, and on this machine 10-40x faster on the tiny configs' 8 x 50 x 50 volumes, where oneDNN's direct 3-D
  // convolution is slow. On large volumes (paper scale, 16 x 200 x 200) oneDNN's conv3d is the faster one
  // (`cvtocc bench cost-volume --preset paper`: module 63 s with it, 126 s with slices), so it keeps them.
  constexpr int64_t kDepthSliceMaxVoxels = 1 << 17;
  const int64_t voxels = x.dim() == 5 ? x.size(2) * x.size(3) * x.size(4) : 0;
  if (opts_.kernel > 1 && opts_.stride == 1 && opts_.dilation == 1 && voxels <= kDepthSliceMaxVoxels) {
    return ops::conv3d_depth_slices(x, weight, bias, {opts_.padding, opts_.padding, opts_.padding}, fused_depth_sum_);
  }
  return torch::conv3d(x, weight, bias, opts_.stride, opts_.padding, opts_.dilation);
}

torch::Tensor ConvModule3dImpl::norm_and_activate(torch::Tensor y) {
  if (bn) y = bn(y);
  return relu_ ? torch::relu(y) : y;
}

torch::Tensor ConvModule3dImpl::forward(const torch::Tensor& x) {
  return norm_and_activate(convolve(x, conv->weight, conv->bias));
}

torch::Tensor ConvModule3dImpl::forward_parts(const std::vector<torch::Tensor>& parts) {
  TORCH_CHECK(!parts.empty(), "ConvModule3d: forward_parts needs at least one part");
  if (parts.size() == 1) return forward(parts[0]);
  torch::Tensor y;
  int64_t first = 0;
  for (const auto& part : parts) {
    TORCH_CHECK(part.dim() == 5 && first + part.size(1) <= opts_.in, "ConvModule3d: parts of ", part.sizes(),
                " exceed the ", opts_.in, " input channels");
    const auto w = conv->weight.narrow(1, first, part.size(1));
    const auto yk = convolve(part, w, first == 0 ? conv->bias : torch::Tensor());
    y = y.defined() ? y + yk : yk;
    first += part.size(1);
  }
  TORCH_CHECK(first == opts_.in, "ConvModule3d: parts have ", first, " channels, the convolution ", opts_.in);
  return norm_and_activate(y);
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
