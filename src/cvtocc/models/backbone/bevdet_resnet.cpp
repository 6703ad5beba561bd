#include "cvtocc/models/backbone/bevdet_resnet.h"

#include "cvtocc/models/backbone/deform_conv.h"

namespace cvtocc {

namespace {
torch::nn::Conv2d conv3x3(int64_t in, int64_t out, int64_t stride, bool bias) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 3).stride(stride).padding(1).bias(bias));
}
torch::nn::BatchNorm2d norm(int64_t c) { return torch::nn::BatchNorm2d(torch::nn::BatchNormOptions(c).eps(1e-5).momentum(0.1)); }
}  // namespace

BEVDetBasicBlockImpl::BEVDetBasicBlockImpl(int64_t in, int64_t out, int64_t stride, bool with_downsample)
    : in_(in), out_(out), stride_(stride) {
  TORCH_CHECK(with_downsample || (in == out && stride == 1),
              "BEVDetBasicBlock: a block changing width or stride needs its downsample (", in, " -> ", out,
              ", stride ", stride, ")");
  conv1 = register_module("conv1", conv3x3(in, out, stride, false));
  bn1 = register_module("bn1", norm(out));
  conv2 = register_module("conv2", conv3x3(out, out, 1, false));
  bn2 = register_module("bn2", norm(out));
  if (with_downsample) downsample = register_module("downsample", conv3x3(in, out, stride, true));
}

torch::Tensor BEVDetBasicBlockImpl::forward(const torch::Tensor& x) {
  auto y = torch::relu(bn1(conv1(x)));
  y = bn2(conv2(y));
  return torch::relu(y + (downsample ? downsample(x) : x));
}

int64_t BEVDetBasicBlockImpl::macs(int64_t H, int64_t W) const {
  const int64_t Ho = conv_output_size(H, 3, stride_, 1, 1), Wo = conv_output_size(W, 3, stride_, 1, 1);
  return Ho * Wo * 9 * out_ * (in_ + out_ + (downsample ? in_ : 0));
}

BEVDetResNetImpl::BEVDetResNetImpl(int64_t in_channels, const std::vector<int64_t>& num_layer,
                                   const std::vector<int64_t>& num_channels, const std::vector<int64_t>& stride)
    : channels_(num_channels), strides_(stride) {
  TORCH_CHECK(!num_layer.empty() && num_layer.size() == num_channels.size() && num_layer.size() == stride.size(),
              "BEVDetResNet: expected as many num_layer, num_channels and stride entries");
  layers = register_module("layers", torch::nn::ModuleList());
  int64_t c = in_channels;
  for (size_t i = 0; i < num_layer.size(); ++i) {
    TORCH_CHECK(num_layer[i] >= 1 && stride[i] >= 1, "BEVDetResNet: stage ", i, " needs a block and a stride >= 1");
    torch::nn::Sequential stage;
    stage->push_back(BEVDetBasicBlock(c, num_channels[i], stride[i], true));
    c = num_channels[i];
    for (int64_t b = 1; b < num_layer[i]; ++b) stage->push_back(BEVDetBasicBlock(c, c, 1, false));
    layers->push_back(stage);
  }
}

std::vector<torch::Tensor> BEVDetResNetImpl::forward(const torch::Tensor& x) {
  std::vector<torch::Tensor> outs;
  auto y = x;
  for (const auto& stage : *layers) {
    y = stage->as<torch::nn::SequentialImpl>()->forward(y);
    outs.push_back(y);
  }
  return outs;
}

int64_t BEVDetResNetImpl::macs(int64_t H, int64_t W) const {
  int64_t total = 0;
  for (const auto& stage : *layers) {
    for (const auto& block : stage->as<torch::nn::SequentialImpl>()->children()) {
      const auto* b = block->as<BEVDetBasicBlockImpl>();
      total += b->macs(H, W);
      H = conv_output_size(H, 3, b->conv1->options.stride()->at(0), 1, 1);
      W = conv_output_size(W, 3, b->conv1->options.stride()->at(1), 1, 1);
    }
  }
  return total;
}

}  // namespace cvtocc
