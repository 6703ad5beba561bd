#include "cvtocc/models/encoder/temporal_self_attention.h"

#include "cvtocc/core/precision.h"

#include <cmath>

#include <torch/nn/init.h>

#include "cvtocc/ops/ms_deform_attn.h"

namespace cvtocc {

TemporalSelfAttentionImpl::TemporalSelfAttentionImpl(const TemporalSelfAttentionOptions& o) : o_(o) {
  TORCH_CHECK(o.embed_dims % o.num_heads == 0, "TemporalSelfAttention: embed_dims ", o.embed_dims,
              " is not divisible by num_heads ", o.num_heads);
  const int64_t n = o.num_bev_queue * o.num_heads * o.num_points;  // one level
  sampling_offsets = register_module("sampling_offsets", torch::nn::Linear(o.embed_dims * o.num_bev_queue, n * 2));
  attention_weights = register_module("attention_weights", torch::nn::Linear(o.embed_dims * o.num_bev_queue, n));
  value_proj = register_module("value_proj", torch::nn::Linear(o.embed_dims, o.embed_dims));
  output_proj = register_module("output_proj", torch::nn::Linear(o.embed_dims, o.embed_dims));
  dropout = register_module("dropout", torch::nn::Dropout(o.dropout));
  reset_parameters();
}

void TemporalSelfAttentionImpl::reset_parameters() {
  torch::NoGradGuard no_grad;
  sampling_offsets->weight.zero_();
  const auto heads = torch::arange(o_.num_heads, torch::kFloat32) * (2.0 * M_PI / o_.num_heads);
  auto grid = torch::stack({heads.cos(), heads.sin()}, -1);
  grid = grid / std::get<0>(grid.abs().max(-1, true));
  grid = grid.view({o_.num_heads, 1, 1, 2}).repeat({1, o_.num_bev_queue, o_.num_points, 1});
  grid = grid * (torch::arange(o_.num_points, torch::kFloat32) + 1).view({1, 1, -1, 1});
  sampling_offsets->bias.copy_(grid.flatten());
  attention_weights->weight.zero_();
  attention_weights->bias.zero_();
  for (auto* l : {&value_proj, &output_proj}) {
    torch::nn::init::xavier_uniform_((*l)->weight);
    (*l)->bias.zero_();
  }
}

torch::Tensor TemporalSelfAttentionImpl::forward(const torch::Tensor& query, const torch::Tensor& query_pos,
                                                 const torch::Tensor& value_in, const torch::Tensor& ref_2d,
                                                 int64_t bev_h, int64_t bev_w) {
  const int64_t Q = query.size(0), E = o_.embed_dims, Hd = o_.num_heads, nq = o_.num_bev_queue, P = o_.num_points;
  TORCH_CHECK(nq == 2, "TemporalSelfAttention: only a queue of 2 (previous BEV, initial query) is supported");
  const auto value = value_in.defined() ? value_in : torch::stack({query, query});  // (2, Q, E)
  const auto q = query_pos.defined() ? query + query_pos : query;
  const auto offset_query = torch::cat({value[0], q}, -1);  // (Q, 2E)
  const auto v = value_proj(value).view({nq, Q, Hd, E / Hd});
  // (Q, heads, queue, level, points, 2) -> (queue, Q, heads, level, points, 2)
  torch::Tensor offsets, weights;
  {
    // The sampling positions and their softmax weights are a float32 island under autocast (core/precision.h).
    const Float32Island island;
    const auto oq = float32_input(offset_query);
    offsets = sampling_offsets(oq).view({Q, Hd, nq, 1, P, 2}).permute({2, 0, 1, 3, 4, 5});
    weights = torch::softmax(attention_weights(oq).view({Q, Hd, nq, P}), -1)
                  .view({Q, Hd, nq, 1, P})
                  .permute({2, 0, 1, 3, 4})
                  .contiguous();
  }
  const auto normalizer = torch::tensor({static_cast<double>(bev_w), static_cast<double>(bev_h)}, query.options());
  const auto locations = (ref_2d.view({1, Q, 1, 1, 1, 2}) + offsets / normalizer).contiguous();
  const auto opts = torch::TensorOptions().dtype(torch::kInt64).device(query.device());
  const auto shapes = torch::tensor({bev_h, bev_w}, opts).view({1, 2});
  const auto start = torch::zeros({1}, opts);
  const auto out = ops::ms_deform_attn(v, shapes, start, locations, weights);  // (2, Q, E)
  return dropout(output_proj(out.mean(0))) + query;
}

int64_t TemporalSelfAttentionImpl::macs(int64_t Q) const {
  const int64_t E = o_.embed_dims, n = o_.num_bev_queue * o_.num_heads * o_.num_points;
  return o_.num_bev_queue * Q * E * E + Q * 2 * E * 3 * n + n * Q * (E / o_.num_heads) * 4 + Q * E * E;
}

}  // namespace cvtocc
