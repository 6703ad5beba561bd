#include "cvtocc/models/fusion/temporal_net.h"

#include <ATen/record_function.h>

namespace cvtocc {

ResidualBlock3dImpl::ResidualBlock3dImpl(int64_t in, int64_t out) {
  conv1 = register_module("conv1", ConvModule3d(ConvModuleOptions{in, out, 3, 1, 1, 1, true, true}));
  conv2 = register_module("conv2", ConvModule3d(ConvModuleOptions{out, out, 3, 1, 1, 1, true, false}));
  downsample = register_module("downsample", ConvModule3d(ConvModuleOptions{in, out, 1, 1, 0, 1, true, false}));
}

torch::Tensor ResidualBlock3dImpl::forward(const torch::Tensor& x) {
  auto y = conv2(conv1(x));
  if (!torch::GradMode::is_enabled()) return y.add_(downsample(x)).relu_();  // inference: in place, same bits
  return torch::relu(y + downsample(x));
}

TemporalNetImpl::TemporalNetImpl(int64_t in_channels, const std::vector<int64_t>& plan, int64_t out_channels) {
  TORCH_CHECK(plan.size() == 4, "TemporalNet: expected a channel plan of 4 widths [head, l1, l2, l3], got ", plan.size());
  conv_head = register_module("conv_head", ConvModule3d(ConvModuleOptions{in_channels, plan[0], 3, 1, 1, 1, true, true}));
  auto stage = [](int64_t in, int64_t out) {
    torch::nn::Sequential s;
    s->push_back(ResidualBlock3d(in, out));  // named "0"
    s->push_back(ResidualBlock3d(out, out));  // named "1"
    return s;
  };
  layer1 = register_module("layer1", stage(plan[0], plan[1]));
  layer2 = register_module("layer2", stage(plan[1], plan[2]));
  layer3 = register_module("layer3", stage(plan[2], plan[3]));
  conv_back = register_module("conv_back", ConvModule3d(ConvModuleOptions{plan[3], out_channels, 1, 1, 0, 1, true, false}));
}

namespace {

/// layer1..3 and conv_back on conv_head's output.
torch::Tensor after_head(TemporalNetImpl& net, torch::Tensor x) {
  // Each layer is a named range for the op profiler (`bench model --profile`'s per-layer table; free when off).
  {
    RECORD_USER_SCOPE(TemporalNetImpl::scope("layer1"));
    x = net.layer1->forward(x);
  }
  {
    RECORD_USER_SCOPE(TemporalNetImpl::scope("layer2"));
    x = net.layer2->forward(x);
  }
  {
    RECORD_USER_SCOPE(TemporalNetImpl::scope("layer3"));
    x = net.layer3->forward(x);
  }
  RECORD_USER_SCOPE(TemporalNetImpl::scope("conv_back"));
  return net.conv_back(x);
}

}  // namespace

torch::Tensor TemporalNetImpl::forward(const torch::Tensor& x) { return forward_parts({x}); }

torch::Tensor TemporalNetImpl::forward_parts(const std::vector<torch::Tensor>& parts) {
  torch::Tensor x;
  {
    RECORD_USER_SCOPE(TemporalNetImpl::scope("conv_head"));
    x = conv_head->forward_parts(parts);
  }
  return after_head(*this, x);
}

torch::Tensor TemporalNetImpl::forward_with_head(const ConvModule3dImpl::Convolution& head_convolution) {
  torch::Tensor x;
  {
    RECORD_USER_SCOPE(TemporalNetImpl::scope("conv_head"));  // with the fused head: the sampling included
    x = conv_head->forward_with(head_convolution);
  }
  return after_head(*this, x);
}

ConcatFusionBlockImpl::ConcatFusionBlockImpl(int64_t in_channels, int64_t channels) {
  conv1 = register_module("conv1", ConvModule3d(ConvModuleOptions{in_channels, channels, 1, 1, 0, 1, true, true}));
  conv2 = register_module("conv2", ConvModule3d(ConvModuleOptions{channels, channels, 3, 1, 1, 1, true, true}));
  conv3 = register_module("conv3", ConvModule3d(ConvModuleOptions{channels, channels, 1, 1, 0, 1, true, false}));
  downsample = register_module("downsample", ConvModule3d(ConvModuleOptions{in_channels, channels, 1, 1, 0, 1, true, false}));
}

torch::Tensor ConcatFusionBlockImpl::forward(const torch::Tensor& x) {
  auto y = conv3(conv2(conv1(x)));
  if (!torch::GradMode::is_enabled()) return y.add_(downsample(x)).relu_();  // inference: in place, same bits
  return torch::relu(y + downsample(x));
}

LayerMacsList TemporalNetImpl::layer_macs(int64_t voxels) const {
  // Every convolution is stride 1 with "same" padding: weight elements x voxels each.
  const auto convs = [&](const torch::nn::Module& part) {
    int64_t total = 0;
    for (const auto& mod : part.modules(/*include_self=*/true)) {
      if (auto* c = mod->as<ConvModule3dImpl>()) total += c->conv->weight.numel() * voxels;
    }
    return total;
  };
  return {{scope("conv_head"), convs(*conv_head)},
          {scope("layer1"), convs(*layer1)},
          {scope("layer2"), convs(*layer2)},
          {scope("layer3"), convs(*layer3)},
          {scope("conv_back"), convs(*conv_back)}};
}

}  // namespace cvtocc
