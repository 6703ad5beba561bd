#include "cvtocc/models/encoder/spatial_cross_attention.h"

#include "cvtocc/core/precision.h"

#include <cmath>

#include <torch/nn/init.h>

#include "cvtocc/ops/ms_deform_attn.h"

namespace cvtocc {

MSDeformableAttention3DImpl::MSDeformableAttention3DImpl(const DeformableAttentionOptions& o) : o_(o) {
  TORCH_CHECK(o.embed_dims % o.num_heads == 0, "MSDeformableAttention3D: embed_dims ", o.embed_dims,
              " is not divisible by num_heads ", o.num_heads);
  TORCH_CHECK(o.num_points % o.num_anchors == 0, "MSDeformableAttention3D: num_points ", o.num_points,
              " is not a multiple of the ", o.num_anchors, " pillar anchors");
  const int64_t n = o.num_heads * o.num_levels * o.num_points;
  sampling_offsets = register_module("sampling_offsets", torch::nn::Linear(o.embed_dims, n * 2));
  attention_weights = register_module("attention_weights", torch::nn::Linear(o.embed_dims, n));
  value_proj = register_module("value_proj", torch::nn::Linear(o.embed_dims, o.embed_dims));
  reset_parameters();
}

void MSDeformableAttention3DImpl::reset_parameters() {
  torch::NoGradGuard no_grad;
  sampling_offsets->weight.zero_();
  const auto heads = torch::arange(o_.num_heads, torch::kFloat32) * (2.0 * M_PI / o_.num_heads);
  auto grid = torch::stack({heads.cos(), heads.sin()}, -1);             // (H, 2)
  grid = grid / std::get<0>(grid.abs().max(-1, /*keepdim=*/true));      // on the unit square's border
  grid = grid.view({o_.num_heads, 1, 1, 2}).repeat({1, o_.num_levels, o_.num_points, 1});
  grid = grid * (torch::arange(o_.num_points, torch::kFloat32) + 1).view({1, 1, -1, 1});
  sampling_offsets->bias.copy_(grid.flatten());
  attention_weights->weight.zero_();
  attention_weights->bias.zero_();
  torch::nn::init::xavier_uniform_(value_proj->weight);
  value_proj->bias.zero_();
}

torch::Tensor MSDeformableAttention3DImpl::forward(const torch::Tensor& query, const torch::Tensor& value,
                                                   const torch::Tensor& reference_points,
                                                   const torch::Tensor& spatial_shapes,
                                                   const torch::Tensor& level_start_index) {
  const int64_t B = query.size(0), L = query.size(1), S = value.size(1);
  const int64_t H = o_.num_heads, lv = o_.num_levels, P = o_.num_points, A = reference_points.size(2);
  TORCH_CHECK(A == o_.num_anchors, "MSDeformableAttention3D: expected ", o_.num_anchors, " anchors, got ", A);
  TORCH_CHECK(spatial_shapes.size(0) == lv, "MSDeformableAttention3D: expected ", lv, " levels, got ",
              spatial_shapes.size(0));
  const auto v = value_proj(value).view({B, S, H, o_.embed_dims / H});
  torch::Tensor offsets, weights;
  {
    // The sampling positions and their softmax weights are a float32 island under autocast (core/precision.h).
    const Float32Island island;
    const auto q = float32_input(query);
    offsets = sampling_offsets(q).view({B, L, H, lv, P, 2});
    weights = torch::softmax(attention_weights(q).view({B, L, H, lv * P}), -1).view({B, L, H, lv, P});
  }
  // Offsets are in pixels of each level: normalise by (W_l, H_l).
  const auto shapes = spatial_shapes.to(offsets.scalar_type());
  const auto normalizer = torch::stack({shapes.select(1, 1), shapes.select(1, 0)}, -1).view({1, 1, 1, lv, 1, 2});
  offsets = (offsets / normalizer).view({B, L, H, lv, P / A, A, 2});
  const auto refs = reference_points.view({B, L, 1, 1, 1, A, 2});
  const auto locations = (refs + offsets).view({B, L, H, lv, P, 2});
  return ops::ms_deform_attn(v, spatial_shapes, level_start_index, locations, weights);
}

int64_t MSDeformableAttention3DImpl::macs(int64_t L, int64_t S) const {
  const int64_t E = o_.embed_dims, n = o_.num_heads * o_.num_levels * o_.num_points;
  return S * E * E + L * E * 3 * n + L * n * (E / o_.num_heads) * 4;
}

SpatialCrossAttentionImpl::SpatialCrossAttentionImpl(const DeformableAttentionOptions& o, double p) {
  deformable_attention = register_module("deformable_attention", MSDeformableAttention3D(o));
  output_proj = register_module("output_proj", torch::nn::Linear(o.embed_dims, o.embed_dims));
  dropout = register_module("dropout", torch::nn::Dropout(p));
  reset_parameters();
}

void SpatialCrossAttentionImpl::reset_parameters() {
  torch::NoGradGuard no_grad;
  torch::nn::init::xavier_uniform_(output_proj->weight);
  output_proj->bias.zero_();
}

torch::Tensor SpatialCrossAttentionImpl::forward(const torch::Tensor& query, const torch::Tensor& value,
                                                 const torch::Tensor& reference_points_cam,
                                                 const torch::Tensor& bev_mask, const torch::Tensor& spatial_shapes,
                                                 const torch::Tensor& level_start_index) {
  const int64_t N = value.size(0), A = reference_points_cam.size(2);
  TORCH_CHECK(reference_points_cam.size(0) == N && bev_mask.size(0) == N,
              "SpatialCrossAttention: camera counts of value, reference points and mask differ");
  // Per camera: the queries with at least one valid anchor, rebatched (zero padded) as the official code does.
  const auto visible = bev_mask.any(-1);  // (N, Q)
  std::vector<torch::Tensor> indexes;
  int64_t max_len = 0;
  for (int64_t c = 0; c < N; ++c) {
    indexes.push_back(visible[c].nonzero().squeeze(-1));
    max_len = std::max(max_len, indexes.back().size(0));
  }
  auto slots = torch::zeros_like(query);
  if (max_len > 0) {
    std::vector<torch::Tensor> queries, refs;
    for (int64_t c = 0; c < N; ++c) {
      const int64_t pad = max_len - indexes[c].size(0);
      queries.push_back(torch::constant_pad_nd(query.index_select(0, indexes[c]), {0, 0, 0, pad}));
      refs.push_back(torch::constant_pad_nd(reference_points_cam[c].index_select(0, indexes[c]), {0, 0, 0, 0, 0, pad}));
    }
    const auto attended = deformable_attention(torch::stack(queries), value, torch::stack(refs).view({N, max_len, A, 2}),
                                               spatial_shapes, level_start_index);  // (N, max_len, E)
    for (int64_t c = 0; c < N; ++c) {
      slots = slots.index_add(0, indexes[c], attended[c].narrow(0, 0, indexes[c].size(0)));
    }
  }
  const auto count = visible.sum(0).clamp_min(1).to(query.scalar_type()).unsqueeze(-1);  // (Q, 1)
  slots = slots / count;
  return dropout(output_proj(slots)) + query;
}

int64_t SpatialCrossAttentionImpl::macs(int64_t Q, int64_t num_cams, int64_t S) const {
  // Upper bound: every camera attends with every query (the rebatch is padded to the busiest camera).
  return num_cams * deformable_attention->macs(Q, S) + Q * output_proj->weight.numel();
}

}  // namespace cvtocc
