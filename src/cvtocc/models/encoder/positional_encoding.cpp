#include "cvtocc/models/encoder/positional_encoding.h"

namespace cvtocc {

LearnedPositionalEncodingImpl::LearnedPositionalEncodingImpl(int64_t embed_dims, int64_t bev_h, int64_t bev_w,
                                                             int64_t height_rows)
    : h_(bev_h), w_(bev_w) {
  const int64_t split = height_rows > 0 ? embed_dims / 3 : embed_dims / 2;
  row_embed = register_module("row_embed", torch::nn::Embedding(bev_h, split));
  col_embed = register_module("col_embed", torch::nn::Embedding(bev_w, split));
  if (height_rows > 0) {
    height_embed = register_module("height_embed", torch::nn::Embedding(height_rows, embed_dims - 2 * split));
  } else {
    TORCH_CHECK(embed_dims % 2 == 0, "LearnedPositionalEncoding: 2-D needs an even embed_dims, got ", embed_dims);
  }
}

torch::Tensor LearnedPositionalEncodingImpl::forward() {
  const auto col = col_embed->weight.unsqueeze(0).expand({h_, w_, -1});  // [h, w] -> col[w]
  const auto row = row_embed->weight.unsqueeze(1).expand({h_, w_, -1});  // [h, w] -> row[h]
  std::vector<torch::Tensor> parts{col, row};
  if (height_embed) parts.push_back(height_embed->weight[0].view({1, 1, -1}).expand({h_, w_, -1}));
  return torch::cat(parts, -1).reshape({h_ * w_, -1});
}

}  // namespace cvtocc
