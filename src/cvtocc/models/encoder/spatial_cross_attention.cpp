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
  const int64_t B = query.size(0), L = query.size(1);
  const int64_t H = o_.num_heads, lv = o_.num_levels, P = o_.num_points;
  torch::Tensor offsets, weights;
  {
    // The sampling positions and their softmax weights are a float32 island under autocast (core/precision.h).
    const Float32Island island;
    const auto q = float32_input(query);
    offsets = sampling_offsets(q).view({B, L, H, lv, P, 2});
    weights = torch::softmax(attention_weights(q).view({B, L, H, lv * P}), -1).view({B, L, H, lv, P});
  }
  return sample(value, offsets, weights, reference_points, spatial_shapes, level_start_index);
}

torch::Tensor MSDeformableAttention3DImpl::forward_rows(const torch::Tensor& query_rows, const torch::Tensor& rows,
                                                        const torch::Tensor& value,
                                                        const torch::Tensor& reference_points,
                                                        const torch::Tensor& spatial_shapes,
                                                        const torch::Tensor& level_start_index) {
  TORCH_CHECK(query_rows.dim() == 2 && rows.dim() == 2 && rows.scalar_type() == torch::kInt64,
              "MSDeformableAttention3D::forward_rows: expected query rows (R, E) and int64 rows (B, L), got ",
              query_rows.sizes(), " and ", rows.sizes(), " ", rows.scalar_type());
  const int64_t R = query_rows.size(0), B = rows.size(0), L = rows.size(1);
  const int64_t H = o_.num_heads, lv = o_.num_levels, P = o_.num_points;
  const auto flat = rows.reshape({-1});
  torch::Tensor offsets, weights;
  {
    const Float32Island island;  // as in forward()
    const auto q = float32_input(query_rows);
    offsets = sampling_offsets(q).index_select(0, flat).view({B, L, H, lv, P, 2});
    weights = torch::softmax(attention_weights(q).view({R, H, lv * P}), -1).index_select(0, flat).view({B, L, H, lv, P});
  }
  return sample(value, offsets, weights, reference_points, spatial_shapes, level_start_index, /*flat_value=*/true);
}

torch::Tensor MSDeformableAttention3DImpl::sample(const torch::Tensor& value, const torch::Tensor& offsets_px,
                                                  const torch::Tensor& weights, const torch::Tensor& reference_points,
                                                  const torch::Tensor& spatial_shapes,
                                                  const torch::Tensor& level_start_index, bool flat_value) {
  const int64_t B = offsets_px.size(0), L = offsets_px.size(1), S = value.size(1);
  const int64_t H = o_.num_heads, lv = o_.num_levels, P = o_.num_points, A = reference_points.size(2);
  TORCH_CHECK(A == o_.num_anchors, "MSDeformableAttention3D: expected ", o_.num_anchors, " anchors, got ", A);
  TORCH_CHECK(spatial_shapes.size(0) == lv, "MSDeformableAttention3D: expected ", lv, " levels, got ",
              spatial_shapes.size(0));
  TORCH_CHECK(value.size(0) == B && reference_points.size(0) == B && reference_points.size(1) == L,
              "MSDeformableAttention3D: expected value (", B, ", S, E) and reference points (", B, ", ", L,
              ", A, 2), got ", value.sizes(), " and ", reference_points.sizes());
  // flat_value: the projection on the (B·S, E) rows: one addmm, where LibTorch 1.13 runs a 3-D input as a batched
  // matmul and a separate bias add (2.x fuses contiguous 3-D inputs itself).
  const auto v = (flat_value ? value_proj(value.reshape({B * S, -1})) : value_proj(value)).view({B, S, H, o_.embed_dims / H});
  // Offsets are in pixels of each level: normalise by (W_l, H_l).
  const auto shapes = spatial_shapes.to(offsets_px.scalar_type());
  const auto normalizer = torch::stack({shapes.select(1, 1), shapes.select(1, 0)}, -1).view({1, 1, 1, lv, 1, 2});
  const auto offsets = (offsets_px / normalizer).view({B, L, H, lv, P / A, A, 2});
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
  TORCH_CHECK(query.dim() == 2 || query.dim() == 3, "SpatialCrossAttention: expected queries (Q, E) or (F, Q, E), got ",
              query.sizes());
  const int64_t F = query.dim() == 3 ? query.size(0) : 1, C = value.size(0);
  TORCH_CHECK(F > 0, "SpatialCrossAttention: expected at least one frame, got queries ", query.sizes());
  TORCH_CHECK(C % F == 0 && reference_points_cam.size(0) == C && bev_mask.size(0) == C,
              "SpatialCrossAttention: camera counts of value (", C, "), reference points (", reference_points_cam.size(0),
              ") and mask (", bev_mask.size(0), ") differ or are not a multiple of the ", F, " frames");
  if (fast_path_) return forward_fast(query, value, reference_points_cam, bev_mask, spatial_shapes, level_start_index);
  if (query.dim() == 2) {
    return forward_plain(query, value, reference_points_cam, bev_mask, spatial_shapes, level_start_index);
  }
  const int64_t N = C / F;
  std::vector<torch::Tensor> frames;
  for (int64_t f = 0; f < F; ++f) {
    frames.push_back(forward_plain(query[f], value.narrow(0, f * N, N), reference_points_cam.narrow(0, f * N, N),
                                   bev_mask.narrow(0, f * N, N), spatial_shapes, level_start_index));
  }
  return torch::stack(frames);
}

torch::Tensor SpatialCrossAttentionImpl::forward_plain(const torch::Tensor& query, const torch::Tensor& value,
                                                       const torch::Tensor& reference_points_cam,
                                                       const torch::Tensor& bev_mask,
                                                       const torch::Tensor& spatial_shapes,
                                                       const torch::Tensor& level_start_index) {
  const int64_t N = value.size(0), A = reference_points_cam.size(2);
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

torch::Tensor SpatialCrossAttentionImpl::forward_fast(const torch::Tensor& query, const torch::Tensor& value,
                                                      const torch::Tensor& reference_points_cam,
                                                      const torch::Tensor& bev_mask,
                                                      const torch::Tensor& spatial_shapes,
                                                      const torch::Tensor& level_start_index) {
  const bool frames = query.dim() == 3;
  const int64_t F = frames ? query.size(0) : 1, Q = query.size(-2), E = query.size(-1);
  const int64_t C = value.size(0), N = C / F, A = reference_points_cam.size(2);
  const auto rows = query.reshape({F * Q, E});  // frame f's query q is row f·Q + q
  const auto visible = bev_mask.any(-1);        // (C, Q)
  const auto counts = visible.sum(1);           // (C) int64
  const int64_t max_len = C > 0 ? counts.max().item<int64_t>() : 0;
  auto slots = torch::zeros({F * Q, E}, query.options());
  if (max_len > 0) {
    const auto i64 = counts.options();
    // Every camera's visible queries in order, as the plain path's per-camera nonzero lists them, laid out in a
    // (C, max_len) batch: entry k of the nonzero list sits at camera·max_len + (k − the camera's first entry).
    const auto nz = visible.nonzero();  // (K, 2) [camera, query], camera-major
    const auto cam = nz.select(1, 0), q = nz.select(1, 1);
    const auto first = counts.cumsum(0) - counts;
    const auto slot = cam * max_len + torch::arange(nz.size(0), i64) - first.index_select(0, cam);
    const auto row = cam.div(N, "floor") * Q + q;
    const auto gather_rows = torch::zeros({C * max_len}, i64).index_copy_(0, slot, row);  // padding reads row 0
    const auto refs = torch::zeros({C * max_len, A, 2}, reference_points_cam.options())
                          .index_copy(0, slot, reference_points_cam.reshape({C * Q, A, 2}).index_select(0, cam * Q + q));
    const auto attended = deformable_attention->forward_rows(rows, gather_rows.view({C, max_len}), value,
                                                             refs.view({C, max_len, A, 2}), spatial_shapes,
                                                             level_start_index);  // (C, max_len, E)
    // The visible entries back to their queries. On the CPU index_add adds its entries in order, so each query
    // sums its cameras in camera order from zero, as the plain path's per-camera index_add does. (On CUDA a
    // query's cameras are added atomically, in no fixed order, where the plain path adds each camera in turn.)
    slots = slots.index_add(0, row, attended.reshape({C * max_len, E}).index_select(0, slot));
  }
  const auto count = visible.view({F, N, Q}).sum(1).reshape({F * Q, 1}).clamp_min(1).to(query.scalar_type());
  const auto out = dropout(output_proj(slots / count)) + rows;
  return frames ? out.view({F, Q, E}) : out;
}

int64_t SpatialCrossAttentionImpl::macs(int64_t Q, int64_t num_cams, int64_t S) const {
  // Upper bound: every camera attends with every query (the rebatch is padded to the busiest camera).
  return num_cams * deformable_attention->macs(Q, S) + Q * output_proj->weight.numel();
}

}  // namespace cvtocc
