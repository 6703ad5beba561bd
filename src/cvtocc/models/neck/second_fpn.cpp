#include "cvtocc/models/neck/second_fpn.h"

#include <cmath>
#include <numeric>

#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>

namespace cvtocc {

namespace {
int64_t integer_factor(double s) { return static_cast<int64_t>(std::lround(s >= 1.0 ? s : 1.0 / s)); }
}  // namespace

SecondFPNImpl::SecondFPNImpl(const std::vector<int64_t>& in_channels, const std::vector<int64_t>& out_channels,
                             const std::vector<double>& upsample_strides, int64_t final_conv_channels)
    : in_(in_channels), out_(out_channels), final_(final_conv_channels), strides_(upsample_strides) {
  TORCH_CHECK(!in_.empty() && in_.size() == out_.size() && in_.size() == strides_.size(),
              "SecondFPN: expected as many in_channels, out_channels and upsample_strides, got ", in_.size(), ", ",
              out_.size(), ", ", strides_.size());
  deblocks = register_module("deblocks", torch::nn::ModuleList());
  for (size_t i = 0; i < in_.size(); ++i) {
    const double s = strides_[i];
    const int64_t k = integer_factor(s);
    TORCH_CHECK(s > 0 && std::abs((s >= 1.0 ? s : 1.0 / s) - static_cast<double>(k)) < 1e-9,
                "SecondFPN: upsample stride ", s, " is neither an integer nor the inverse of one");
    torch::nn::Sequential block;
    if (s >= 1.0) {
      block->push_back(torch::nn::ConvTranspose2d(torch::nn::ConvTranspose2dOptions(in_[i], out_[i], k).stride(k).bias(false)));
    } else {
      block->push_back(torch::nn::Conv2d(torch::nn::Conv2dOptions(in_[i], out_[i], k).stride(k).bias(false)));
    }
    block->push_back(torch::nn::BatchNorm2d(torch::nn::BatchNormOptions(out_[i]).eps(1e-3).momentum(0.01)));
    block->push_back(torch::nn::ReLU());
    deblocks->push_back(block);
  }
  if (final_ > 0) {
    const int64_t cat = std::accumulate(out_.begin(), out_.end(), int64_t{0}), half = cat / 2;
    TORCH_CHECK(half >= 1, "SecondFPN: a final_conv needs at least 2 concatenated channels, got ", cat);
    final_conv = register_module(
        "final_conv",
        torch::nn::Sequential(
            torch::nn::Conv2d(torch::nn::Conv2dOptions(cat, half, 3).padding(1).bias(false)),
            torch::nn::BatchNorm2d(torch::nn::BatchNormOptions(half).eps(1e-3).momentum(0.01)), torch::nn::ReLU(),
            torch::nn::Conv2d(torch::nn::Conv2dOptions(half, final_, 1).bias(false))));
  }
}

torch::Tensor SecondFPNImpl::forward(const std::vector<torch::Tensor>& inputs) {
  TORCH_CHECK(inputs.size() == deblocks->size(), "SecondFPN: expected ", deblocks->size(), " maps, got ",
              inputs.size());
  std::vector<torch::Tensor> ups;
  for (size_t i = 0; i < inputs.size(); ++i) ups.push_back(deblocks[i]->as<torch::nn::SequentialImpl>()->forward(inputs[i]));
  auto out = ups.size() == 1 ? ups[0] : torch::cat(ups, 1);
  return final_conv ? final_conv->forward(out) : out;
}

int64_t SecondFPNImpl::macs(const std::vector<std::pair<int64_t, int64_t>>& sizes) const {
  int64_t total = 0;
  for (size_t i = 0; i < sizes.size() && i < in_.size(); ++i) {
    const int64_t k = integer_factor(strides_[i]);
    const auto [h, w] = sizes[i];
    // Either way one k x k kernel per input pixel (upsampling) or per output pixel (downsampling).
    const int64_t pixels = strides_[i] >= 1.0 ? h * w : (h / k) * (w / k);
    total += pixels * k * k * in_[i] * out_[i];
  }
  if (final_ > 0 && !sizes.empty() && !in_.empty()) {  // at the common output resolution
    const auto [h, w] = sizes[0];
    const int64_t pixels = strides_[0] >= 1.0 ? h * w * integer_factor(strides_[0]) * integer_factor(strides_[0])
                                              : (h / integer_factor(strides_[0])) * (w / integer_factor(strides_[0]));
    const int64_t cat = std::accumulate(out_.begin(), out_.end(), int64_t{0}), half = cat / 2;
    total += pixels * (9 * cat * half + half * final_);
  }
  return total;
}

int64_t SecondFPNImpl::out_channels() const {
  return final_ > 0 ? final_ : std::accumulate(out_.begin(), out_.end(), int64_t{0});
}

}  // namespace cvtocc
