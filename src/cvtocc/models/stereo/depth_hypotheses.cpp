#include "cvtocc/models/stereo/depth_hypotheses.h"

#include <torch/torch.h>

namespace cvtocc {

torch::Tensor sample_depth_hypotheses(const torch::Tensor& prob, int64_t k, double sigma_bins) {
  TORCH_CHECK(prob.dim() == 4, "sample_depth_hypotheses: expected prob (N, D, h, w), got ", prob.sizes());
  TORCH_CHECK(k >= 1 && k <= prob.size(1), "sample_depth_hypotheses: expected 1 <= k <= D = ", prob.size(1), ", got ",
              k);
  TORCH_CHECK(sigma_bins > 0, "sample_depth_hypotheses: sigma must be positive, got ", sigma_bins);
  torch::NoGradGuard no_grad;  // the hypotheses are indices: nothing to differentiate
  auto p = prob.to(torch::kFloat64);  // a new tensor for float32 input; never written in place
  const int64_t D = p.size(1);
  const auto bins = torch::arange(D, p.options()).view({1, D, 1, 1});
  std::vector<torch::Tensor> drawn;
  for (int64_t n = 0; n < k; ++n) {
    const auto b = p.argmax(1, /*keepdim=*/true);  // (N, 1, h, w); the first maximum
    drawn.push_back(b);
    const auto dist = bins - b.to(torch::kFloat64);
    p = p * (1.0 - torch::exp(-dist * dist / (2.0 * sigma_bins * sigma_bins)));
  }
  return torch::cat(drawn, 1);
}

}  // namespace cvtocc
