// mmcv's ConvModule: conv -> norm -> activation, with the submodule names `conv`, `bn` (and `activate`) so that
// parameter names equal the official state-dict keys. The conv has no bias when a norm follows (bias='auto').
#pragma once

#include <functional>
#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/pimpl.h>

namespace cvtocc {

struct ConvModuleOptions {
  int64_t in = 0, out = 0, kernel = 3, stride = 1, padding = 1, dilation = 1;
  bool norm = true;  ///< BatchNorm (eps 1e-5, momentum 0.1) after the conv
  bool relu = true;  ///< ReLU after the norm
};

/// ReLU, in place when no gradient is recorded (inference: the input is a temporary), else torch::relu.
torch::Tensor relu_for_inference(torch::Tensor y);

/// A BatchNorm in eval mode folded into the convolution before it: weight · s and (bias − μ) · s + β, with
/// s = γ / √(σ² + ε) (γ, β undefined: 1, 0; bias undefined: 0).
struct FoldedNorm {
  torch::Tensor weight, bias;
};
FoldedNorm fold_batch_norm(const torch::Tensor& conv_weight, const torch::Tensor& conv_bias, const torch::Tensor& gamma,
                           const torch::Tensor& beta, const torch::Tensor& mean, const torch::Tensor& var, double eps);

/// 3-D ConvModule (the cost volume's TemporalNet, WarpConcat). forward: (N, in, D, H, W) -> (N, out, D', H', W').
class ConvModule3dImpl : public torch::nn::Module {
 public:
  explicit ConvModule3dImpl(const ConvModuleOptions& o);
  torch::Tensor forward(const torch::Tensor& x);
  /// The same on the channel concatenation of `parts`, computed as the sum of each part's convolution with its
  /// slice of the weight (equal up to float summation order), so that backward computes input gradients only
  /// for the parts that require them: the cost volume's history slots come from a no-grad pass.
  torch::Tensor forward_parts(const std::vector<torch::Tensor>& parts);
  /// The convolution computed by the caller: `convolution(weight, bias)` returns the convolution of an input this
  /// module never sees (the fused cost volume, ops::cost_volume_conv) with the weight and bias it is given (in
  /// inference the BatchNorm folded into them, as forward does); the module adds its norm and activation.
  using Convolution = std::function<torch::Tensor(const torch::Tensor& weight, const torch::Tensor& bias)>;
  torch::Tensor forward_with(const Convolution& convolution);
  /// Whether this module convolves an input of `voxels` voxels through the depth-slice form (see convolve).
  bool uses_depth_slices(int64_t voxels) const;
  bool fused_depth_sum() const { return fused_depth_sum_; }
  /// The depth-slice form's shifted sum through its own kernel (default) or ATen ops (ops::conv3d_depth_slices).
  void set_fused_depth_sum(bool on) { fused_depth_sum_ = on; }
  bool channels_last_slices() const { return channels_last_slices_; }
  /// The depth-slice form's 2-D convolution channels-last (default) or NCHW (ops::conv3d_depth_slices).
  void set_channels_last_slices(bool on) { channels_last_slices_ = on; }
  /// In inference (eval mode, no gradient) the BatchNorm folded into the convolution (default) or run apart.
  void set_fold_norm(bool on) { fold_norm_ = on; }
  torch::nn::Conv3d conv{nullptr};
  torch::nn::BatchNorm3d bn{nullptr};

 private:
  /// The convolution alone (no norm, no activation) with `weight` and `bias` (undefined: none).
  torch::Tensor convolve(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias) const;
  ConvModuleOptions opts_;
  bool relu_;
  bool fused_depth_sum_ = true;
  bool channels_last_slices_ = true;
  bool fold_norm_ = true;
};
TORCH_MODULE(ConvModule3d);

/// 2-D ConvModule (the decoder, ASPP). forward: (N, in, H, W) -> (N, out, H', W').
class ConvModule2dImpl : public torch::nn::Module {
 public:
  explicit ConvModule2dImpl(const ConvModuleOptions& o);
  torch::Tensor forward(const torch::Tensor& x);
  /// In inference (eval mode, no gradient) the BatchNorm folded into the convolution (default) or run apart.
  void set_fold_norm(bool on) { fold_norm_ = on; }
  torch::nn::Conv2d conv{nullptr};
  torch::nn::BatchNorm2d bn{nullptr};

 private:
  ConvModuleOptions opts_;
  bool relu_;
  bool fold_norm_ = true;
};
TORCH_MODULE(ConvModule2d);

}  // namespace cvtocc
