// Learned BEV positional encodings (spec §3.4). Only temporal self-attention consumes them; in the configs
// without TSA they exist (for checkpoint parity) and have no effect.
//   3-D (Waymo, LearnedPositionalEncoding3D): pos[q] = col_embed[w] ⊕ row_embed[h] ⊕ height_embed[0]
//   2-D (nuScenes, LearnedPositionalEncoding): pos[q] = col_embed[w] ⊕ row_embed[h]
// with q = h·W + w. Widths: 3-D splits E as [E/3, E/3, E − 2·(E/3)] (256 -> 85, 85, 86); 2-D as [E/2, E/2].
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/embedding.h>

namespace cvtocc {

class LearnedPositionalEncodingImpl : public torch::nn::Module {
 public:
  /// height_rows > 0 gives the 3-D variant (official: 9999 rows, of which only row 0 is ever read).
  LearnedPositionalEncodingImpl(int64_t embed_dims, int64_t bev_h, int64_t bev_w, int64_t height_rows);
  /// (H·W, E)
  torch::Tensor forward();

  torch::nn::Embedding row_embed{nullptr}, col_embed{nullptr}, height_embed{nullptr};

 private:
  int64_t h_, w_;
};
TORCH_MODULE(LearnedPositionalEncoding);

}  // namespace cvtocc
