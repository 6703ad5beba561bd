// Multi-scale deformable attention sampling (Deformable DETR; mmcv's ms_deform_attn), the core of the
// BEV encoder's spatial cross-attention (spec §3.5).
//
//   value               (B, S, H, D)  S = Σ_l H_l·W_l tokens of all levels, H heads, D channels per head
//   spatial_shapes      (L, 2) int64  (H_l, W_l) per level
//   level_start_index   (L)   int64   first token of each level
//   sampling_locations  (B, Q, H, L, P, 2)  normalised (x, y) in [0, 1] of each level's map
//   attention_weights   (B, Q, H, L, P)
//   returns             (B, Q, H·D) = Σ_{l,p} w · bilinear(value_l, loc)
//
// Bilinear sampling follows grid_sample(align_corners = false, padding zeros): pixel x = loc_x·W_l − 0.5.
// ms_deform_attn is the direct kernel (parallel, custom backward); ms_deform_attn_reference is the plain
// per-level grid_sample formulation kept beside it as the reference.
#pragma once

#include <torch/types.h>

namespace cvtocc::ops {

torch::Tensor ms_deform_attn(const torch::Tensor& value, const torch::Tensor& spatial_shapes,
                             const torch::Tensor& level_start_index, const torch::Tensor& sampling_locations,
                             const torch::Tensor& attention_weights);

torch::Tensor ms_deform_attn_reference(const torch::Tensor& value, const torch::Tensor& spatial_shapes,
                                       const torch::Tensor& level_start_index, const torch::Tensor& sampling_locations,
                                       const torch::Tensor& attention_weights);

}  // namespace cvtocc::ops
