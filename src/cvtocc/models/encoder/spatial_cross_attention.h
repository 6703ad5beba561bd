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
  /// forward() on gathered queries without gathering them first: the projections run once on the query rows
  /// (R, E) and their results are gathered by rows (B, L) int64 (row rows[b][l] is query l of batch b). Equal to
  /// forward(query_rows.index_select(0, rows.flatten()).view({B, L, E}), ...) up to rounding. It projects R rows
  /// instead of B·L: fewer where the batches share queries (the cameras of a frame see overlapping sets of them).
  torch::Tensor forward_rows(const torch::Tensor& query_rows, const torch::Tensor& rows, const torch::Tensor& value,
                             const torch::Tensor& reference_points, const torch::Tensor& spatial_shapes,
                             const torch::Tensor& level_start_index);
  /// The official init (spec §3.14): offsets along the head directions scaled by point index, zero attention.
  void reset_parameters();
  /// Multiply-accumulates for L queries and S values (the projections and 4 bilinear taps per sample).
  int64_t macs(int64_t L, int64_t S) const;

  torch::nn::Linear sampling_offsets{nullptr}, attention_weights{nullptr}, value_proj{nullptr};

 private:
  /// The sampling and its weighting from the projected offsets (B, L, H, lv, P, 2) and softmax weights;
  /// flat_value projects the values as (B·S, E) rows (forward_rows) instead of a (B, S, E) batch (forward).
  torch::Tensor sample(const torch::Tensor& value, const torch::Tensor& offsets, const torch::Tensor& weights,
                       const torch::Tensor& reference_points, const torch::Tensor& spatial_shapes,
                       const torch::Tensor& level_start_index, bool flat_value = false);
  DeformableAttentionOptions o_;
};
TORCH_MODULE(MSDeformableAttention3D);

class SpatialCrossAttentionImpl : public torch::nn::Module {
 public:
  SpatialCrossAttentionImpl(const DeformableAttentionOptions& o, double dropout);
  /// query (Q, E); value (N_cam, S, E); reference_points_cam (N_cam, Q, A, 2); bev_mask (N_cam, Q, A) bool.
  /// Returns Dropout(output_proj(Σ_cam attn / max(1, cameras seeing the query))) + query, (Q, E).
  /// F frames at once: query (F, Q, E), value, reference points and mask with F·N_cam cameras, frame-major;
  /// returns (F, Q, E), each frame as if alone.
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& value,
                        const torch::Tensor& reference_points_cam, const torch::Tensor& bev_mask,
                        const torch::Tensor& spatial_shapes, const torch::Tensor& level_start_index);
  /// The fast path on (default) or off. On: every frame's and camera's visible queries gathered by one index
  /// (the projections of the deformable attention on the Q·F distinct queries, forward_rows) and scattered back
  /// by one index_add in camera order. Off, the plain path: per frame and camera an index_select, a padded
  /// copy, the projections on the padded batch, and an index_add of its own, as the official rebatch does.
  void set_fast_path(bool on) { fast_path_ = on; }
  bool fast_path() const { return fast_path_; }
  void reset_parameters();
  int64_t macs(int64_t Q, int64_t num_cams, int64_t S) const;

  MSDeformableAttention3D deformable_attention{nullptr};
  torch::nn::Linear output_proj{nullptr};
  torch::nn::Dropout dropout{nullptr};

 private:
  torch::Tensor forward_plain(const torch::Tensor& query, const torch::Tensor& value,
                              const torch::Tensor& reference_points_cam, const torch::Tensor& bev_mask,
                              const torch::Tensor& spatial_shapes, const torch::Tensor& level_start_index);
  torch::Tensor forward_fast(const torch::Tensor& query, const torch::Tensor& value,
                             const torch::Tensor& reference_points_cam, const torch::Tensor& bev_mask,
                             const torch::Tensor& spatial_shapes, const torch::Tensor& level_start_index);
  bool fast_path_ = true;
};
TORCH_MODULE(SpatialCrossAttention);

}  // namespace cvtocc
