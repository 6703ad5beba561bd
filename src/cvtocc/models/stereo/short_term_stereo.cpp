#include "cvtocc/models/stereo/short_term_stereo.h"

#include "cvtocc/core/precision.h"

#include <torch/nn/functional/pooling.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/conv.h>

#include "cvtocc/geometry/camera.h"
#include "cvtocc/models/stereo/depth_hypotheses.h"
#include "cvtocc/ops/stereo_correlation.h"

namespace cvtocc {

void StereoConfig::visit(ConfigVisitor& v) {
  field(v, "enabled", enabled, "match against an earlier frame (false: the mono depth alone)");
  field(v, "prev_step", prev_step, "the frame matched against is t - prev_step (history_stereo_prev_step)");
  field(v, "hypotheses", hypotheses, "depth hypotheses per pixel");
  field(v, "sigma_bins", sigma_bins, "the Gaussian suppression between hypotheses, in bins");
  field(v, "groups", groups, "groups of the correlation");
  field(v, "downsample", downsample, "stride of the stereo map in the image");
  field(v, "channels", channels, "width of the stereo neck (divisible by groups)");
  v.check(prev_step >= 1, "prev_step", "must be at least 1");
  v.check(hypotheses >= 2, "hypotheses", "must be at least 2");
  v.check(sigma_bins > 0, "sigma_bins", "must be positive");
  v.check(groups >= 1 && channels % groups == 0, "channels", "must be divisible by groups");
  v.check(downsample >= 1, "downsample", "must be positive");
}

StereoSampling stereo_sampling(const torch::Tensor& depths, const torch::Tensor& cur_ego2img,
                               const torch::Tensor& prev_ego2img_m, const torch::Tensor& cur2prev, int64_t downsample,
                               int64_t image_h, int64_t image_w) {
  TORCH_CHECK(depths.dim() == 4 && cur_ego2img.dim() == 3 && cur_ego2img.size(0) == depths.size(0),
              "stereo_sampling: expected depths (N, k, H, W) and ego2img (N, 4, 4), got ", depths.sizes(), " and ",
              cur_ego2img.sizes());
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  const int64_t N = depths.size(0), k = depths.size(1), H = depths.size(2), W = depths.size(3);
  const double s = static_cast<double>(downsample);
  const auto d = depths.to(torch::kCPU, torch::kFloat64);
  const auto u = ((torch::arange(W, f64) + 0.5) * s).view({1, 1, 1, W}).expand({N, k, H, W});
  const auto v = ((torch::arange(H, f64) + 0.5) * s).view({1, 1, H, 1}).expand({N, k, H, W});
  const auto img = torch::stack({u * d, v * d, d, torch::ones_like(d)}, -1);  // (N, k, H, W, 4)
  // current camera n's image -> current ego -> earlier ego -> earlier camera m's image.
  const auto to_prev = torch::matmul(torch::matmul(prev_ego2img_m.to(torch::kCPU, torch::kFloat64), cur2prev.to(torch::kCPU, torch::kFloat64)),
                                     torch::inverse(cur_ego2img.to(torch::kCPU, torch::kFloat64)));  // (N, 4, 4)
  const auto q = torch::einsum("nij,nkhwj->nkhwi", {to_prev, img});
  const auto z = q.select(-1, 2);
  const auto zs = z.clamp_min(kMinProjectionDepth);
  const auto px = q.select(-1, 0) / zs, py = q.select(-1, 1) / zs;
  const auto valid = (z > kMinProjectionDepth) & (px >= 0) & (px < static_cast<double>(image_w)) & (py >= 0) &
                     (py < static_cast<double>(image_h));
  const auto gx = px * (2.0 / static_cast<double>(image_w)) - 1.0, gy = py * (2.0 / static_cast<double>(image_h)) - 1.0;
  // Points behind the camera are sent far outside (zeros), whatever their projection.
  const auto far = torch::full_like(gx, -4.0);
  const auto grid = torch::stack({torch::where(valid, gx, far), torch::where(valid, gy, far)}, -1);
  return {grid.view({N * k * H, W, 2}).to(torch::kFloat32), valid};
}

torch::Tensor interpolate_onto_bins(const torch::Tensor& costs, const torch::Tensor& bins, int64_t D) {
  TORCH_CHECK(costs.dim() == 4 && bins.sizes() == costs.sizes() && costs.size(1) >= 2,
              "interpolate_onto_bins: expected costs and bins (N, k >= 2, h, w) alike, got ", costs.sizes(), " and ",
              bins.sizes());
  const int64_t k = costs.size(1);
  const auto sorted = bins.sort(1);
  const auto s = std::get<0>(sorted), order = std::get<1>(sorted);
  const auto c = costs.gather(1, order.to(costs.device()));
  const auto sb = s.to(costs.device(), costs.scalar_type());                                  // (N, k, h, w)
  const auto b = torch::arange(D, costs.options()).view({1, D, 1, 1});                         // (1, D, 1, 1)
  // Segment of bin b: the last hypothesis at or below it, clamped to [0, k − 2].
  const auto below = (sb.unsqueeze(1) <= b.unsqueeze(2)).sum(2);                              // (N, D, h, w)
  const auto seg = (below - 1).clamp(0, k - 2);
  const auto s0 = sb.gather(1, seg), s1 = sb.gather(1, seg + 1);
  const auto c0 = c.gather(1, seg), c1 = c.gather(1, seg + 1);
  const auto t = ((b - s0) / (s1 - s0).clamp_min(1e-6)).clamp(0.0, 1.0);
  // Zero outside [first, last] hypothesis (interp_zeroends), the ends themselves included in the range.
  const auto inside = (b >= sb.select(1, 0).unsqueeze(1)) & (b <= sb.select(1, k - 1).unsqueeze(1));
  return torch::where(inside, c0 + (c1 - c0) * t, torch::zeros_like(c0));
}

ShortTermStereoImpl::ShortTermStereoImpl(const StereoConfig& cfg) : cfg_(cfg) {
  const int64_t g = cfg.groups;
  auto conv = [](int64_t in, int64_t out, bool bias) {
    return torch::nn::Conv3d(torch::nn::Conv3dOptions(in, out, 1).bias(bias));
  };
  similarity_net = register_module(
      "similarity_net",
      torch::nn::Sequential(conv(g, 16, false), torch::nn::BatchNorm3d(16), torch::nn::ReLU(), conv(16, g, false),
                            torch::nn::BatchNorm3d(g), torch::nn::ReLU(), conv(g, 1, true)));
}

torch::Tensor ShortTermStereoImpl::correlation(const torch::Tensor& depths, const torch::Tensor& cur_features,
                                               const torch::Tensor& cur_ego2img, const torch::Tensor& prev_features,
                                               const torch::Tensor& prev_ego2img, const torch::Tensor& cur2prev,
                                               int64_t image_h, int64_t image_w) const {
  const int64_t N = cur_features.size(0), C = cur_features.size(1), H = cur_features.size(2), W = cur_features.size(3);
  const int64_t k = depths.size(1), G = cfg_.groups, M = prev_features.size(0);
  TORCH_CHECK(C % G == 0 && depths.size(0) == N && depths.size(2) == H && depths.size(3) == W &&
                  prev_features.size(1) == C && prev_ego2img.size(0) == M,
              "ShortTermStereo: expected depths (", N, ", k, ", H, ", ", W, "), features of ", C,
              " channels in groups of ", G, " and one ego2img per earlier camera");
  std::vector<torch::Tensor> grids, valid;
  for (int64_t m = 0; m < M; ++m) {
    auto smp = stereo_sampling(depths, cur_ego2img, prev_ego2img[m], cur2prev, cfg_.downsample, image_h, image_w);
    grids.push_back(smp.grid.view({N, k, H, W, 2}));
    valid.push_back(smp.valid);
  }
  // The sampling positions in the features' type, but never in bfloat16 (under autocast, core/precision.h): its
  // 8-bit mantissa would round them to about 0.4 % of the image width.
  const auto grid = torch::stack(grids).to(cur_features.device(), float32_type(cur_features.scalar_type()));
  const auto seen = torch::stack(valid).to(cur_features.device());
  // The earlier features come from the history: detached, as the spec has them.
  return ops::stereo_correlation(cur_features, prev_features.detach(), grid, seen, G);
}

torch::Tensor ShortTermStereoImpl::forward(const torch::Tensor& mono_logits, const torch::Tensor& bin_depths,
                                           const torch::Tensor& cur_features, const torch::Tensor& cur_ego2img,
                                           const torch::Tensor& prev_features, const torch::Tensor& prev_ego2img,
                                           const torch::Tensor& cur2prev, int64_t image_h, int64_t image_w) {
  namespace F = torch::nn::functional;
  const int64_t D = mono_logits.size(1), h = mono_logits.size(2), w = mono_logits.size(3);
  const int64_t H = cur_features.size(2), W = cur_features.size(3);
  TORCH_CHECK(H % h == 0 && W % w == 0 && H / h == W / w,
              "ShortTermStereo: the stereo map ", H, " x ", W, " is not an integer refinement of the depth map ", h,
              " x ", w);
  const int64_t r = H / h;
  const auto bins = sample_depth_hypotheses(torch::softmax(mono_logits.detach(), 1), cfg_.hypotheses, cfg_.sigma_bins);
  // (N, k, h, w) -> nearest to (N, k, H, W), then the bins' depths.
  const auto fine_bins = bins.repeat_interleave(r, 2).repeat_interleave(r, 3);
  const auto depths = bin_depths.to(torch::kCPU, torch::kFloat64).index({fine_bins.to(torch::kCPU)});
  const auto corr = correlation(depths, cur_features, cur_ego2img, prev_features, prev_ego2img, cur2prev, image_h, image_w);
  const auto cost = similarity_net->forward(corr).squeeze(1);  // (N, k, H, W)
  const auto pooled = F::avg_pool2d(cost, F::AvgPool2dFuncOptions(r).stride(r));  // (N, k, h, w)
  return interpolate_onto_bins(pooled, bins.to(pooled.device()), D);
}

int64_t ShortTermStereoImpl::macs(int64_t H, int64_t W, int64_t cameras) const {
  const int64_t g = cfg_.groups;
  return cameras * cfg_.hypotheses * H * W * (g * 16 + 16 * g + g);
}

}  // namespace cvtocc
