// Spatial cross-attention of the BEV encoder (spec §3.5): each BEV query attends, through multi-scale
// deformable attention, to the image features of the cameras that see at least one of its pillar anchors.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/dropout.h>
#include <torch/nn/modules/linear.h>

namespace cvtocc {

struct DeformableAttentionOptions {
  int64_t embed_dims = 256;
  int64_t num_heads = 8;
  int64_t num_levels = 4;
  int64_t num_points = 4;   ///< per head and level; point p belongs to pillar anchor p mod num_anchors
  int64_t num_anchors = 4;  ///< num_points_in_pillar
};

/// MSDeformableAttention3D: value_proj, sampling_offsets, attention_weights; no output projection, no residual.
class MSDeformableAttention3DImpl : public torch::nn::Module {
 public:
  explicit MSDeformableAttention3DImpl(const DeformableAttentionOptions& o);
  /// query (B, L, E), value (B, S, E), reference_points (B, L, A, 2) normalised image (u, v),
  /// spatial_shapes (levels, 2) int64 (h, w), level_start_index (levels) -> (B, L, E).
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& value, const torch::Tensor& reference_points,
                        const torch::Tensor& spatial_shapes, const torch::Tensor& level_start_index);
  /// The official init (spec §3.14): offsets along the head directions scaled by point index, zero attention.
  void reset_parameters();
  /// Multiply-accumulates for L queries and S values (the projections and 4 bilinear taps per sample).
  int64_t macs(int64_t L, int64_t S) const;

  torch::nn::Linear sampling_offsets{nullptr}, attention_weights{nullptr}, value_proj{nullptr};

 private:
  DeformableAttentionOptions o_;
};
TORCH_MODULE(MSDeformableAttention3D);

class SpatialCrossAttentionImpl : public torch::nn::Module {
 public:
  SpatialCrossAttentionImpl(const DeformableAttentionOptions& o, double dropout);
  /// query (Q, E); value (N_cam, S, E); reference_points_cam (N_cam, Q, A, 2); bev_mask (N_cam, Q, A) bool.
  /// Returns Dropout(output_proj(Σ_cam attn / max(1, cameras seeing the query))) + query, (Q, E).
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& value,
                        const torch::Tensor& reference_points_cam, const torch::Tensor& bev_mask,
                        const torch::Tensor& spatial_shapes, const torch::Tensor& level_start_index);
  void reset_parameters();
  int64_t macs(int64_t Q, int64_t num_cams, int64_t S) const;

  MSDeformableAttention3D deformable_attention{nullptr};
  torch::nn::Linear output_proj{nullptr};
  torch::nn::Dropout dropout{nullptr};
};
TORCH_MODULE(SpatialCrossAttention);

}  // namespace cvtocc
