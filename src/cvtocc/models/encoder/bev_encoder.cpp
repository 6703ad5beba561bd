#include "cvtocc/models/encoder/bev_encoder.h"

#include "cvtocc/core/precision.h"

#include <ATen/record_function.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/dropout.h>
#include <torch/nn/modules/linear.h>

#include "cvtocc/geometry/camera.h"

namespace cvtocc {

void EncoderConfig::visit(ConfigVisitor& v) {
  field(v, "embed_dims", embed_dims, "BEV feature width E (= FPN width = per-voxel channels x Z)");
  field(v, "num_layers", num_layers, "encoder layers (Waymo 4, nuScenes 6)");
  field(v, "num_heads", num_heads, "attention heads");
  field(v, "num_levels", num_levels, "feature levels attended (= neck.num_outs)");
  field(v, "num_points", num_points, "spatial cross-attention points per head and level (Waymo 4, nuScenes 8)");
  field(v, "num_points_in_pillar", num_points_in_pillar, "reference anchors per BEV pillar");
  field(v, "ffn_channels", ffn_channels,
        "FFN hidden width: the deprecated argument that wins over ffn_cfgs (spec section 3.5)");
  field(v, "dropout", dropout, "dropout of the attention outputs and the FFN");
  field(v, "tsa_points", tsa_points, "temporal self-attention points per head (bevformer fusion only)");
  v.check(embed_dims > 0 && num_heads > 0 && embed_dims % num_heads == 0, "embed_dims",
          "must be a positive multiple of num_heads");
  v.check(num_layers >= 1, "num_layers", "must be at least 1");
  v.check(num_points_in_pillar >= 1 && num_points % num_points_in_pillar == 0, "num_points",
          "must be a multiple of num_points_in_pillar");
  v.check(dropout >= 0 && dropout < 1, "dropout", "must be in [0, 1)");
}

torch::Tensor pillar_reference_points(const VoxelGrid& grid, int64_t A) {
  const auto& r = grid.range();
  const int64_t W = grid.size_x(), H = grid.size_y();
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat32);
  const double Z = r[5] - r[2];
  const auto zs = (torch::linspace(0.5, Z - 0.5, A, f32) / static_cast<float>(Z)).view({A, 1, 1}).expand({A, H, W});
  const auto xs = (torch::linspace(0.5, W - 0.5, W, f32) / static_cast<float>(W)).view({1, 1, W}).expand({A, H, W});
  const auto ys = (torch::linspace(0.5, H - 0.5, H, f32) / static_cast<float>(H)).view({1, H, 1}).expand({A, H, W});
  const auto x = xs * static_cast<float>(r[3] - r[0]) + static_cast<float>(r[0]);
  const auto y = ys * static_cast<float>(r[4] - r[1]) + static_cast<float>(r[1]);
  const auto z = zs * static_cast<float>(r[5] - r[2]) + static_cast<float>(r[2]);
  return torch::stack({x, y, z}, -1).reshape({A, H * W, 3});
}

torch::Tensor bev_reference_points_2d(int64_t H, int64_t W) {
  const auto f32 = torch::TensorOptions().dtype(torch::kFloat32);
  const auto xs = (torch::linspace(0.5, W - 0.5, W, f32) / static_cast<float>(W)).view({1, W}).expand({H, W});
  const auto ys = (torch::linspace(0.5, H - 0.5, H, f32) / static_cast<float>(H)).view({H, 1}).expand({H, W});
  return torch::stack({xs, ys}, -1).reshape({H * W, 2});
}

CameraSampling project_pillars(const torch::Tensor& anchors, const torch::Tensor& ego2img, int64_t image_h,
                               int64_t image_w) {
  const int64_t A = anchors.size(0), Q = anchors.size(1), N = ego2img.size(0);
  // float32 like the official point_sampling (lidar2img is cast to the reference points' dtype).
  const auto proj = project_points(ego2img.to(torch::kFloat32), anchors.reshape({A * Q, 3}).to(torch::kFloat32),
                                   static_cast<double>(image_w), static_cast<double>(image_h));
  CameraSampling s;
  s.reference_points_cam = proj.uv.view({N, A, Q, 2}).permute({0, 2, 1, 3}).contiguous();
  s.bev_mask = proj.mask.view({N, A, Q}).permute({0, 2, 1}).contiguous();
  return s;
}

FeedForwardImpl::FeedForwardImpl(int64_t embed_dims, int64_t hidden, double p) {
  layers = register_module("layers", torch::nn::ModuleList());
  layers->push_back(torch::nn::Sequential(torch::nn::Linear(embed_dims, hidden), torch::nn::ReLU(), torch::nn::Dropout(p)));
  layers->push_back(torch::nn::Linear(hidden, embed_dims));
  layers->push_back(torch::nn::Dropout(p));
}

torch::Tensor FeedForwardImpl::forward(const torch::Tensor& x) {
  auto y = layers[0]->as<torch::nn::SequentialImpl>()->forward(x);
  y = layers[2]->as<torch::nn::DropoutImpl>()->forward(layers[1]->as<torch::nn::LinearImpl>()->forward(y));
  return x + y;
}

BEVEncoderLayerImpl::BEVEncoderLayerImpl(const EncoderConfig& cfg, int64_t num_cams, bool tsa) : tsa_(tsa) {
  (void)num_cams;
  attentions = register_module("attentions", torch::nn::ModuleList());
  ffns = register_module("ffns", torch::nn::ModuleList());
  norms = register_module("norms", torch::nn::ModuleList());
  if (tsa) {
    TemporalSelfAttentionOptions t;
    t.embed_dims = cfg.embed_dims;
    t.num_heads = cfg.num_heads;
    t.num_points = cfg.tsa_points;
    t.dropout = cfg.dropout;
    attentions->push_back(TemporalSelfAttention(t));
  }
  DeformableAttentionOptions d;
  d.embed_dims = cfg.embed_dims;
  d.num_heads = cfg.num_heads;
  d.num_levels = cfg.num_levels;
  d.num_points = cfg.num_points;
  d.num_anchors = cfg.num_points_in_pillar;
  attentions->push_back(SpatialCrossAttention(d, cfg.dropout));
  ffns->push_back(FeedForward(cfg.embed_dims, cfg.ffn_channels, cfg.dropout));
  for (int i = 0; i < (tsa ? 3 : 2); ++i) {
    norms->push_back(torch::nn::LayerNorm(torch::nn::LayerNormOptions({cfg.embed_dims}).eps(1e-5)));
  }
}

torch::Tensor BEVEncoderLayerImpl::forward(const torch::Tensor& query, const EncoderInputs& in) {
  TORCH_CHECK(!tsa_ || query.dim() == 2, "BEVEncoderLayer: temporal self-attention encodes one frame at a time, got ",
              "queries ", query.sizes());
  auto q = query;
  int64_t norm = 0;
  // LayerNorm is a float32 island under autocast (core/precision.h): its CPU kernel takes no bfloat16 input
  // beside float32 weights.
  auto apply_norm = [&](const torch::Tensor& x) {
    return norms[norm++]->as<torch::nn::LayerNormImpl>()->forward(float32_input(x));
  };
  if (tsa_) {
    q = apply_norm(attentions[0]->as<TemporalSelfAttentionImpl>()->forward(q, in.bev_pos, in.tsa_value, in.ref_2d,
                                                                            in.bev_h, in.bev_w));
  }
  q = apply_norm(attentions[tsa_ ? 1 : 0]->as<SpatialCrossAttentionImpl>()->forward(
      q, in.value, in.sampling.reference_points_cam, in.sampling.bev_mask, in.spatial_shapes, in.level_start_index));
  // F frames at once: the FFN on the (F·Q, E) rows, whose linear layers then take one addmm each (LibTorch 1.13
  // runs a 3-D input as a batched matmul and a separate bias add).
  if (q.dim() == 3) return apply_norm(ffns[0]->as<FeedForwardImpl>()->forward(q.reshape({-1, q.size(2)}))).view(q.sizes());
  return apply_norm(ffns[0]->as<FeedForwardImpl>()->forward(q));
}

int64_t BEVEncoderLayerImpl::macs(int64_t Q, int64_t num_cams, int64_t S) const {
  int64_t total = 0;
  if (tsa_) total += attentions->ptr(0)->as<TemporalSelfAttentionImpl>()->macs(Q);
  total += attentions->ptr(tsa_ ? 1 : 0)->as<SpatialCrossAttentionImpl>()->macs(Q, num_cams, S);
  for (const auto& p : ffns->ptr(0)->parameters()) {
    if (p.dim() == 2) total += Q * p.numel();
  }
  return total;
}

BEVEncoderImpl::BEVEncoderImpl(const EncoderConfig& cfg, int64_t num_cams, bool tsa) {
  layers = register_module("layers", torch::nn::ModuleList());
  for (int64_t i = 0; i < cfg.num_layers; ++i) layers->push_back(BEVEncoderLayer(cfg, num_cams, tsa));
}

torch::Tensor BEVEncoderImpl::forward(const torch::Tensor& bev_query, const EncoderInputs& in) {
  auto q = bev_query;
  for (size_t i = 0; i < layers->size(); ++i) {
    RECORD_USER_SCOPE(layer_range(i));  // a named range for the op profiler
    q = layers[i]->as<BEVEncoderLayerImpl>()->forward(q, in);
  }
  return q;
}

void BEVEncoderImpl::reset_attention_parameters() {
  for (auto& m : modules(false)) {
    if (auto* a = m->as<MSDeformableAttention3DImpl>()) a->reset_parameters();
    if (auto* s = m->as<SpatialCrossAttentionImpl>()) s->reset_parameters();
    if (auto* t = m->as<TemporalSelfAttentionImpl>()) t->reset_parameters();
  }
}

int64_t BEVEncoderImpl::macs(int64_t Q, int64_t num_cams, int64_t S) const {
  int64_t total = 0;
  for (const auto& layer : *layers) total += layer->as<BEVEncoderLayerImpl>()->macs(Q, num_cams, S);
  return total;
}

}  // namespace cvtocc
