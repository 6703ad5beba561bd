// BEVFormer's temporal self-attention (spec §3.5), the attention of the "bevformer" baseline: each BEV
// query attends, by deformable attention over the BEV plane, to the previous BEV and to the initial BEV
// query; the two results are averaged.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/dropout.h>
#include <torch/nn/modules/linear.h>

namespace cvtocc {

struct TemporalSelfAttentionOptions {
  int64_t embed_dims = 256;
  int64_t num_heads = 8;
  int64_t num_points = 4;
  int64_t num_bev_queue = 2;  ///< previous BEV and the initial query
  double dropout = 0.1;
};

class TemporalSelfAttentionImpl : public torch::nn::Module {
 public:
  explicit TemporalSelfAttentionImpl(const TemporalSelfAttentionOptions& o);
  /// query (Q, E) the layer's current BEV; query_pos (Q, E); value (2, Q, E) = [previous BEV; initial query],
  /// or undefined for [query; query]; ref_2d (Q, 2) normalised BEV cell centres; bev_hw = (H, W).
  /// Returns Dropout(output_proj(mean over the queue)) + query, (Q, E).
  torch::Tensor forward(const torch::Tensor& query, const torch::Tensor& query_pos, const torch::Tensor& value,
                        const torch::Tensor& ref_2d, int64_t bev_h, int64_t bev_w);
  void reset_parameters();
  int64_t macs(int64_t Q) const;

  torch::nn::Linear sampling_offsets{nullptr}, attention_weights{nullptr}, value_proj{nullptr}, output_proj{nullptr};
  torch::nn::Dropout dropout{nullptr};

 private:
  TemporalSelfAttentionOptions o_;
};
TORCH_MODULE(TemporalSelfAttention);

}  // namespace cvtocc
