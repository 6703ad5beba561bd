// SOLOFusion's stereo matching cost (spec §3.12, models/stereo/short_term_stereo.h): the current stereo features
// correlated in groups with the earlier frame's features sampled where each depth hypothesis projects, averaged
// over the earlier cameras that see the point.
//
//   cur      (N, C, H, W)        the current cameras' features
//   prev     (M, C, Hp, Wp)      the earlier cameras' features
//   grid     (M, N, K, H, W, 2)  where hypothesis k of current pixel (n, h, w) lands in earlier camera m, in
//                                grid_sample's normalised (x, y) (align_corners = false, zeros outside)
//   valid    (M, N, K, H, W)     bool: whether camera m sees the point
//   returns  (N, G, K, H, W) = Σ_m valid · Σ_{c in group g} cur(n, c, h, w) · bilinear(prev_m, c, grid) / max(Σ_m valid, 1)
//
// stereo_correlation computes it point by point without the sampled features (N·K·H·W·C values per earlier
// camera: 1.4 GB each at paper scale), its backward recomputing the samples; the gradient flows to `cur` only:
// the earlier features come from the history and are detached (an input that requires a gradient is refused).
// stereo_correlation_reference is the plain formulation beside it: grid_sample per camera, products, sums.
#pragma once

#include <torch/types.h>

namespace cvtocc::ops {

torch::Tensor stereo_correlation(const torch::Tensor& cur, const torch::Tensor& prev, const torch::Tensor& grid,
                                 const torch::Tensor& valid, int64_t groups);

torch::Tensor stereo_correlation_reference(const torch::Tensor& cur, const torch::Tensor& prev, const torch::Tensor& grid,
                                           const torch::Tensor& valid, int64_t groups);

}  // namespace cvtocc::ops
