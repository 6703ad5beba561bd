// SOLOFusion's short-term stereo (spec §3.12) tests a few depths per pixel, not all D bins: the hypotheses are
// drawn from the mono depth distribution one after another, each the most probable bin left after the earlier
// ones have been suppressed by a Gaussian around them:
//   b_1 = argmax_b p(b);  p ← p · (1 − exp(−(b − b_1)² / (2σ²)));  b_2 = argmax_b p(b);  ...
// (σ in bins: 2 at paper scale, 7 hypotheses). A tie takes the first bin (the nearest depth).
#pragma once

#include <torch/types.h>

namespace cvtocc {

/// prob (N, D, h, w) non-negative (a softmax over D) -> the bins (N, k, h, w) int64, in the order drawn.
torch::Tensor sample_depth_hypotheses(const torch::Tensor& prob, int64_t k, double sigma_bins);

}  // namespace cvtocc
