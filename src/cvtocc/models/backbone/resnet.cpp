#include "cvtocc/models/backbone/resnet.h"

#include "cvtocc/models/conv_module.h"

#include <algorithm>
#include <string>

#include <ATen/record_function.h>

#include <torch/nn/functional/pooling.h>
#include <torch/nn/init.h>

namespace cvtocc {

void BackboneConfig::visit(ConfigVisitor& v) {
  field(v, "depth", depth, "ResNet depth: 18, 34 (BasicBlock), 50 or 101 (Bottleneck)");
  enum_field(v, "style", style, {{"caffe", ResNetStyle::Caffe}, {"pytorch", ResNetStyle::Pytorch}},
             "where a block's stride sits: caffe on the first 1x1 conv, pytorch on the 3x3");
  field(v, "frozen_stages", frozen_stages, "-1 trains everything; 0 freezes the stem; k freezes the stem and layer1..k");
  field(v, "out_indices", out_indices, "stages whose outputs feed the neck (0 = layer1)");
  field(v, "dcn_stages", dcn_stages, "per stage, 1 = DCNv2 replaces conv2 of every block");
  field(v, "norm_eval", norm_eval, "BatchNorm always uses its running statistics");
  field(v, "norm_requires_grad", norm_requires_grad, "BatchNorm affine parameters are trained");
  v.check(depth == 18 || depth == 34 || depth == 50 || depth == 101, "depth", "must be 18, 34, 50 or 101");
  v.check(frozen_stages >= -1 && frozen_stages <= 4, "frozen_stages", "must be in [-1, 4]");
  v.check(!out_indices.empty(), "out_indices", "must not be empty");
  for (size_t i = 0; i < out_indices.size(); ++i) {
    v.check(out_indices[i] >= 0 && out_indices[i] < 4, "out_indices", "entries must be in [0, 3]");
    v.check(i == 0 || out_indices[i] > out_indices[i - 1], "out_indices", "must be increasing");
  }
  v.check(dcn_stages.size() == 4, "dcn_stages", "must have 4 entries");
}

namespace {

torch::nn::Conv2d conv(int64_t in, int64_t out, int64_t k, int64_t stride) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, k).stride(stride).padding(k / 2).bias(false));
}

torch::nn::BatchNorm2d batch_norm(int64_t c) {
  return torch::nn::BatchNorm2d(torch::nn::BatchNormOptions(c).eps(1e-5).momentum(0.1));
}

std::vector<int64_t> blocks_of(int64_t depth) {
  switch (depth) {
    case 18: return {2, 2, 2, 2};
    case 34: return {3, 4, 6, 3};
    case 50: return {3, 4, 6, 3};
    default: return {3, 4, 23, 3};
  }
}

/// conv then BatchNorm; with `fold` one convolution with the norm folded into its weight and bias.
torch::Tensor conv_norm(torch::nn::Conv2dImpl& c, torch::nn::BatchNorm2dImpl& bn, const torch::Tensor& x,
                        bool fold) {
  if (!fold) return bn.forward(c.forward(x));
  const auto f = fold_batch_norm(c.weight, c.bias, bn.weight, bn.bias, bn.running_mean, bn.running_var,
                                 bn.options.eps());
  const auto& o = c.options;
  // Every conv of the backbone pads by dilation · (kernel − 1) / 2 (conv2d_macs relies on it too).
  const auto k = *o.kernel_size();
  const auto d = *o.dilation();
  return torch::conv2d(x, f.weight, f.bias, *o.stride(), {d[0] * (k[0] - 1) / 2, d[1] * (k[1] - 1) / 2}, d, o.groups());
}

}  // namespace

ResNetBlockImpl::ResNetBlockImpl(bool bottleneck, int64_t in, int64_t planes, int64_t stride, bool caffe, bool dcn)
    : bottleneck_(bottleneck), stride_(stride), caffe_(caffe) {
  out_ = bottleneck ? planes * 4 : planes;
  if (bottleneck) {
    const int64_t s1 = caffe ? stride : 1, s2 = caffe ? 1 : stride;
    conv1 = register_module("conv1", conv(in, planes, 1, s1));
    bn1 = register_module("bn1", batch_norm(planes));
    if (dcn) {
      conv2_dcn = register_module("conv2", ModulatedDeformConv2dPack(planes, planes, s2, 1, 1));
    } else {
      conv2 = register_module("conv2", conv(planes, planes, 3, s2));
    }
    bn2 = register_module("bn2", batch_norm(planes));
    conv3 = register_module("conv3", conv(planes, out_, 1, 1));
    bn3 = register_module("bn3", batch_norm(out_));
  } else {
    // mmdet's BasicBlock has no DCN; cvtocc allows it on conv2 (stride 1) so small configs exercise the op.
    conv1 = register_module("conv1", conv(in, planes, 3, stride));
    bn1 = register_module("bn1", batch_norm(planes));
    if (dcn) {
      conv2_dcn = register_module("conv2", ModulatedDeformConv2dPack(planes, planes, 1, 1, 1));
    } else {
      conv2 = register_module("conv2", conv(planes, planes, 3, 1));
    }
    bn2 = register_module("bn2", batch_norm(planes));
  }
  if (stride != 1 || in != out_) {
    downsample = register_module("downsample", torch::nn::Sequential(conv(in, out_, 1, stride), batch_norm(out_)));
  }
}

torch::Tensor ResNetBlockImpl::forward_folded(const torch::Tensor& x, bool fold) {
  // Without a gradient (inference, the history pass) the ReLUs and the residual add run in place: same bits.
  auto y = relu_for_inference(conv_norm(*conv1, *bn1, x, fold));
  if (conv2_dcn && fold) {
    const auto f = fold_batch_norm(conv2_dcn->weight, {}, bn2->weight, bn2->bias, bn2->running_mean, bn2->running_var,
                                   bn2->options.eps());
    // The op computes in NCHW; its output goes back to the layout the block runs in (channels-last in inference).
    const auto format = y.suggest_memory_format();
    y = conv2_dcn->forward_with_weight(y, f.weight, f.bias).contiguous(format);
  } else {
    y = conv2_dcn ? bn2(conv2_dcn(y)) : conv_norm(*conv2, *bn2, y, fold);
  }
  if (bottleneck_) y = conv_norm(*conv3, *bn3, relu_for_inference(y), fold);
  torch::Tensor identity = x;
  if (downsample) {
    identity = conv_norm(*downsample->ptr(0)->as<torch::nn::Conv2dImpl>(),
                         *downsample->ptr(1)->as<torch::nn::BatchNorm2dImpl>(), x, fold);
  }
  if (!torch::GradMode::is_enabled()) return y.add_(identity).relu_();
  return torch::relu(y + identity);
}

int64_t ResNetBlockImpl::macs(int64_t H, int64_t W, int64_t* Ho, int64_t* Wo) const {
  int64_t h = 0, w = 0, total = conv2d_macs(*conv1, H, W, &h, &w);
  int64_t h2 = h, w2 = w;
  if (conv2_dcn) {
    total += conv2_dcn->macs(h, w);
    if (bottleneck_ && !caffe_) {
      h2 = conv_output_size(h, 3, stride_, 1, 1);
      w2 = conv_output_size(w, 3, stride_, 1, 1);
    }
  } else {
    total += conv2d_macs(*conv2, h, w, &h2, &w2);
  }
  if (bottleneck_) total += conv2d_macs(*conv3, h2, w2);
  if (downsample) total += conv2d_macs(*downsample->ptr(0)->as<torch::nn::Conv2dImpl>(), H, W);
  *Ho = h2;
  *Wo = w2;
  return total;
}

ResNetImpl::ResNetImpl(const BackboneConfig& cfg) : cfg_(cfg) {
  const bool bottleneck = cfg.depth >= 50;
  const bool caffe = cfg.style == ResNetStyle::Caffe;
  conv1 = register_module("conv1", torch::nn::Conv2d(torch::nn::Conv2dOptions(3, 64, 7).stride(2).padding(3).bias(false)));
  bn1 = register_module("bn1", batch_norm(64));
  const auto blocks = blocks_of(cfg.depth);
  int64_t in = 64;
  for (int64_t s = 0; s < 4; ++s) {
    const int64_t planes = 64 << s;
    torch::nn::Sequential layer;
    for (int64_t b = 0; b < blocks[s]; ++b) {
      ResNetBlock block(bottleneck, in, planes, (b == 0 && s > 0) ? 2 : 1, caffe, cfg.dcn_stages[s] != 0);
      in = block->out_channels();
      layer->push_back(block);
    }
    stage_channels_.push_back(in);
    layers.push_back(register_module("layer" + std::to_string(s + 1), layer));
  }

  // mmdet's default init: Kaiming normal (fan_out, relu) for convs, BN weight 1 and bias 0, and the last BN of
  // every block at 0 (zero_init_residual). DCN offset convs stay zero (the layer starts as a plain conv).
  torch::NoGradGuard no_grad;
  for (auto& m : modules(/*include_self=*/false)) {
    if (auto* c = m->as<torch::nn::Conv2d>()) {
      torch::nn::init::kaiming_normal_(c->weight, 0.0, torch::kFanOut, torch::kReLU);
    } else if (auto* bn = m->as<torch::nn::BatchNorm2d>()) {
      bn->weight.fill_(1.0);
      bn->bias.zero_();
    }
  }
  // The pass above also hit the DCN offset convs: back to zero, so the DCN layers start as plain convs.
  for (auto& m : modules(false)) {
    if (auto* dcn = m->as<ModulatedDeformConv2dPackImpl>()) dcn->zero_offsets();
  }
  for (auto& layer : layers) {
    for (auto& child : layer->children()) {
      auto* block = child->as<ResNetBlockImpl>();
      (bottleneck ? block->bn3 : block->bn2)->weight.zero_();
    }
  }

  // Frozen stages and frozen BN parameters.
  auto freeze = [](torch::nn::Module& m) {
    for (auto& p : m.parameters()) p.set_requires_grad(false);
  };
  if (cfg.frozen_stages >= 0) {
    freeze(*conv1);
    freeze(*bn1);
  }
  for (int64_t s = 0; s < cfg.frozen_stages; ++s) freeze(*layers[s]);
  if (!cfg.norm_requires_grad) {
    for (auto& m : modules(false)) {
      if (m->as<torch::nn::BatchNorm2d>()) freeze(*m);
    }
  }
  train(true);
}

void ResNetImpl::train(bool on) {
  torch::nn::Module::train(on);
  if (!on) return;
  if (cfg_.frozen_stages >= 0) {
    conv1->eval();
    bn1->eval();
  }
  for (int64_t s = 0; s < cfg_.frozen_stages; ++s) layers[s]->eval();
  if (cfg_.norm_eval) {
    for (auto& m : modules(false)) {
      if (m->as<torch::nn::BatchNorm2d>()) m->eval();
    }
  }
}

std::vector<torch::Tensor> ResNetImpl::forward(const torch::Tensor& images) {
  // Inference only (see set_fold_norm); every BatchNorm is then in eval mode, as is the whole module.
  const bool fold = fold_norm_ && !is_training() && !torch::GradMode::is_enabled();
  // Each stage is a named range for the op profiler (`bench model --profile`'s per-layer table; free when off).
  torch::Tensor x;
  {
    RECORD_USER_SCOPE(stem_scope());
    x = relu_for_inference(conv_norm(*conv1, *bn1, images, fold));
    x = torch::nn::functional::max_pool2d(x, torch::nn::functional::MaxPool2dFuncOptions(3).stride(2).padding(1));
  }
  std::vector<torch::Tensor> outs;
  for (int64_t s = 0; s < 4; ++s) {
    {
      RECORD_USER_SCOPE(stage_scope(s));
      for (const auto& child : layers[s]->children()) x = child->as<ResNetBlockImpl>()->forward_folded(x, fold);
    }
    if (std::find(cfg_.out_indices.begin(), cfg_.out_indices.end(), s) != cfg_.out_indices.end()) outs.push_back(x);
    if (s == cfg_.out_indices.back()) break;
  }
  return outs;
}

std::vector<std::pair<int64_t, int64_t>> ResNetImpl::out_sizes(int64_t H, int64_t W) const {
  // Stem /2, max-pool /2, then /2 per stage after layer1 (every stride-2 conv maps h to (h − 1)/2 + 1).
  int64_t h = conv_output_size(conv_output_size(H, 7, 2, 3, 1), 3, 2, 1, 1);
  int64_t w = conv_output_size(conv_output_size(W, 7, 2, 3, 1), 3, 2, 1, 1);
  std::vector<std::pair<int64_t, int64_t>> sizes;
  for (int64_t s = 0; s <= cfg_.out_indices.back(); ++s) {
    if (s > 0) {
      h = (h - 1) / 2 + 1;
      w = (w - 1) / 2 + 1;
    }
    for (int64_t o : cfg_.out_indices) {
      if (o == s) sizes.emplace_back(h, w);
    }
  }
  return sizes;
}

std::vector<int64_t> ResNetImpl::out_channels() const {
  std::vector<int64_t> c;
  for (int64_t s : cfg_.out_indices) c.push_back(stage_channels_[s]);
  return c;
}

int64_t ResNetImpl::macs(int64_t H, int64_t W) const {
  int64_t total = 0;
  for (const auto& l : layer_macs(H, W)) total += l.macs;
  return total;
}

LayerMacsList ResNetImpl::layer_macs(int64_t H, int64_t W) const {
  LayerMacsList out;
  int64_t h = 0, w = 0;
  out.push_back({stem_scope(), conv2d_macs(*conv1, H, W, &h, &w)});
  h = conv_output_size(h, 3, 2, 1, 1);
  w = conv_output_size(w, 3, 2, 1, 1);
  for (int64_t s = 0; s <= cfg_.out_indices.back(); ++s) {
    int64_t total = 0;
    for (const auto& child : layers[s]->children()) total += child->as<ResNetBlockImpl>()->macs(h, w, &h, &w);
    out.push_back({stage_scope(s), total});
  }
  return out;
}

}  // namespace cvtocc
