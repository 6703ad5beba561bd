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

bool ConvModule3dImpl::uses_depth_slices(int64_t voxels) const {
  // Stride-1, undilated kernels with depth > 1 on small volumes go through the depth-slice form: the same
  // result, and on this machine 10-40x faster on the tiny configs' 8 x 50 x 50 volumes, where oneDNN's direct 3-D
  // convolution is slow. On large volumes (paper scale, 16 x 200 x 200) oneDNN's conv3d is the faster one
  // (`cvtocc bench cost-volume --preset paper`: module 63 s with it, 126 s with slices), so it keeps them.
  constexpr int64_t kDepthSliceMaxVoxels = 1 << 17;
  return opts_.kernel > 1 && opts_.stride == 1 && opts_.dilation == 1 && voxels <= kDepthSliceMaxVoxels;
}

torch::Tensor ConvModule3dImpl::convolve(const torch::Tensor& x, const torch::Tensor& weight,
                                         const torch::Tensor& bias) const {
  const int64_t voxels = x.dim() == 5 ? x.size(2) * x.size(3) * x.size(4) : 0;
  if (x.dim() == 5 && opts_.kernel == 1 && opts_.stride == 1 && opts_.padding == 0 && !is_training() &&
      !torch::GradMode::is_enabled()) {
    // Inference: a 1x1x1 convolution is the matrix product W (O, C) · x (C, D·H·W) per batch entry, which the
    // BLAS runs at GEMM speed where oneDNN's conv3d takes ~10 GFLOP/s (TemporalNet's downsamples, conv_back).
    // Equal to conv3d up to summation order; training (train mode or a recorded gradient) keeps conv3d and its bits.
    // One mm per batch entry: matmul's batched form of (O, C) · (N, C, V) is several times slower here.
    const int64_t N = x.size(0), O = weight.size(0);
    const auto w = weight.view({O, -1});
    auto y = torch::empty({N, O, x.size(2), x.size(3), x.size(4)}, x.options());
    for (int64_t n = 0; n < N; ++n) {
      auto out = y[n].view({O, voxels});
      torch::mm_out(out, w, x[n].reshape({x.size(1), voxels}));
    }
    if (bias.defined()) y.add_(bias.view({1, O, 1, 1, 1}));
    return y;
  }
  if (x.dim() == 5 && uses_depth_slices(voxels)) {
    return ops::conv3d_depth_slices(x, weight, bias, {opts_.padding, opts_.padding, opts_.padding}, fused_depth_sum_,
                                     channels_last_slices_);
  }
  return torch::conv3d(x, weight, bias, opts_.stride, opts_.padding, opts_.dilation);
}

torch::Tensor relu_for_inference(torch::Tensor y) {
  return torch::GradMode::is_enabled() ? torch::relu(y) : y.relu_();
}

FoldedNorm fold_batch_norm(const torch::Tensor& conv_weight, const torch::Tensor& conv_bias, const torch::Tensor& gamma,
                           const torch::Tensor& beta, const torch::Tensor& mean, const torch::Tensor& var, double eps) {
  // BN(conv(x)) = (conv(x) − μ) · γ / √(σ² + ε) + β = conv(x; w · s) + (b − μ) · s + β with s = γ / √(σ² + ε).
  const auto s = (gamma.defined() ? gamma : torch::ones_like(var)) * torch::rsqrt(var + eps);
  std::vector<int64_t> shape(static_cast<size_t>(conv_weight.dim()), 1);
  shape[0] = -1;
  FoldedNorm f;
  f.weight = conv_weight * s.view(shape);
  f.bias = ((conv_bias.defined() ? conv_bias : torch::zeros_like(mean)) - mean) * s +
           (beta.defined() ? beta : torch::zeros_like(mean));
  return f;
}

torch::Tensor ConvModule3dImpl::forward(const torch::Tensor& x) { return forward_parts({x}); }

torch::Tensor ConvModule3dImpl::forward_parts(const std::vector<torch::Tensor>& parts) {
  TORCH_CHECK(!parts.empty(), "ConvModule3d: forward_parts needs at least one part");
  return forward_with([&](const torch::Tensor& weight, const torch::Tensor& bias) {
    torch::Tensor y;
    int64_t first = 0;
    for (const auto& part : parts) {
      TORCH_CHECK(part.dim() == 5 && first + part.size(1) <= opts_.in, "ConvModule3d: parts of ", part.sizes(),
                  " exceed the ", opts_.in, " input channels");
      const auto w = parts.size() == 1 ? weight : weight.narrow(1, first, part.size(1));
      const auto yk = convolve(part, w, first == 0 ? bias : torch::Tensor());
      y = y.defined() ? y + yk : yk;
      first += part.size(1);
    }
    TORCH_CHECK(first == opts_.in, "ConvModule3d: parts have ", first, " channels, the convolution ", opts_.in);
    return y;
  });
}

torch::Tensor ConvModule3dImpl::forward_with(const Convolution& convolution) {
  // Inference (eval mode, no gradient): the BatchNorm folded into the convolution's weight and bias, so the
  // normalised tensor is never written apart from the convolution's output (equal up to rounding).
  const bool fold = bn && fold_norm_ && !bn->is_training() && !torch::GradMode::is_enabled();
  torch::Tensor weight = conv->weight, bias = conv->bias;
  if (fold) {
    const auto f = fold_batch_norm(weight, bias, bn->weight, bn->bias, bn->running_mean,
                                   bn->running_var, bn->options.eps());
    weight = f.weight;
    bias = f.bias;
  }
  auto y = convolution(weight, bias);
  if (bn && !fold) y = bn(y);
  return relu_ ? relu_for_inference(y) : y;
}

ConvModule2dImpl::ConvModule2dImpl(const ConvModuleOptions& o) : opts_(o), relu_(o.relu) {
  TORCH_CHECK(o.in > 0 && o.out > 0, "ConvModule2d: expected positive channel counts, got ", o.in, " -> ", o.out);
  conv = register_module("conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(o.in, o.out, o.kernel)
                                                       .stride(o.stride)
                                                       .padding(o.padding)
                                                       .dilation(o.dilation)
                                                       .bias(!o.norm)));
  if (o.norm) bn = register_module("bn", torch::nn::BatchNorm2d(torch::nn::BatchNormOptions(o.out).eps(1e-5).momentum(0.1)));
}

torch::Tensor ConvModule2dImpl::forward(const torch::Tensor& x) {
  const bool fold = bn && fold_norm_ && !bn->is_training() && !torch::GradMode::is_enabled();
  torch::Tensor y;
  if (fold) {
    const auto f = fold_batch_norm(conv->weight, conv->bias, bn->weight, bn->bias, bn->running_mean,
                                   bn->running_var, bn->options.eps());
    y = torch::conv2d(x, f.weight, f.bias, opts_.stride, opts_.padding, opts_.dilation);
  } else {
    y = conv(x);
    if (bn) y = bn(y);
  }
  return relu_ ? relu_for_inference(y) : y;
}

}  // namespace cvtocc
