// SOLOFusion's short-term stereo (spec §3.12): the current frame's stereo features are matched against those of
// the frame `prev_step` frames back (t − 5, 0.5 s at 10 Hz) at a few depth hypotheses per pixel, and the matching
// cost is added to the mono depth logits.
//
//   1. hypotheses: k bins per 1/16 pixel drawn from the mono depth distribution (sample_depth_hypotheses),
//      shared by the pixels of the 1/4 stereo map inside it (nearest upsampling);
//   2. geometry: the centre of every 1/4 pixel of camera n, back-projected at each hypothesis depth through
//      ego2img_t[n]⁻¹, moved into the earlier ego frame by P_{t−5}⁻¹ P_t and projected by every camera m of t − 5
//      (valid: in front of the camera and inside its image);
//   3. matching: the earlier features sampled there (bilinear, zeros outside) and correlated with the current
//      ones in `groups` groups of channels (dot products), averaged over the cameras m where the point is valid
//      (0 where none is): ops::stereo_correlation, which never writes the sampled features out;
//   4. similarity_net (Conv3d 1x1x1 groups -> 16 -> groups with BN and ReLU, then groups -> 1) gives one cost per
//      hypothesis and 1/4 pixel; average-pooled to 1/16; interpolated onto the D bins (piecewise-linear between
//      the hypotheses sorted by depth, zero outside the nearest and the farthest: the authors' interp_zeroends).
// The hypotheses' depths are the bins' centres (SoloFusionNetwork::stereo_depths), as the authors' stereo has them.
// The hypotheses are indices (no gradient); the earlier frame's features come from the history (detached).
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>

#include "cvtocc/core/config.h"

namespace cvtocc {

struct StereoConfig {
  bool enabled = true;
  int64_t prev_step = 5;      ///< the frame matched against: t − prev_step
  int64_t hypotheses = 7;     ///< depth hypotheses per pixel
  double sigma_bins = 2.0;    ///< the Gaussian suppression between hypotheses, in bins
  int64_t groups = 8;         ///< correlation groups
  int64_t downsample = 4;     ///< the stereo map's stride in the image
  int64_t channels = 64;      ///< the stereo neck's width
  void visit(ConfigVisitor& v);
};

/// Step 2 for one earlier camera m: the sampling grid (N·k·H, W, 2) of grid_sample (align_corners = false) into
/// camera m's stereo map of an image_h x image_w image, and the validity (N, k, H, W) bool, for the 1/4-pixel
/// centres of every current camera at depths (N, k, H, W) float64. cur2prev: P_{t−5}⁻¹ P_t (4, 4).
struct StereoSampling {
  torch::Tensor grid, valid;
};
StereoSampling stereo_sampling(const torch::Tensor& depths, const torch::Tensor& cur_ego2img,
                               const torch::Tensor& prev_ego2img_m, const torch::Tensor& cur2prev, int64_t downsample,
                               int64_t image_h, int64_t image_w);

/// Step 4's last part: costs (N, k, h, w) at the bins (N, k, h, w) int64 -> (N, D, h, w), piecewise-linear in the
/// bin index between the hypotheses sorted by bin, exact at each, and zero below the first and above the last
/// (the authors' interp_zeroends).
torch::Tensor interpolate_onto_bins(const torch::Tensor& costs, const torch::Tensor& bins, int64_t D);

class ShortTermStereoImpl : public torch::nn::Module {
 public:
  explicit ShortTermStereoImpl(const StereoConfig& cfg);
  /// mono_logits (N, D, h, w); bin_depths (D) float64, the depth of each bin's hypothesis; cur/prev features (N, C, H, W) at 1/downsample, L2-normal;
  /// ego2img (N, 4, 4) of both frames (resize included); cur2prev P_{t−5}⁻¹ P_t (4, 4) float64 -> the stereo
  /// logits (N, D, h, w) to add to the mono ones.
  torch::Tensor forward(const torch::Tensor& mono_logits, const torch::Tensor& bin_depths, const torch::Tensor& cur_features,
                        const torch::Tensor& cur_ego2img, const torch::Tensor& prev_features,
                        const torch::Tensor& prev_ego2img, const torch::Tensor& cur2prev, int64_t image_h,
                        int64_t image_w);
  /// Steps 2-3: the grouped correlation (N, groups, k, H, W) at the hypothesis depths (N, k, H, W).
  torch::Tensor correlation(const torch::Tensor& depths, const torch::Tensor& cur_features, const torch::Tensor& cur_ego2img,
                            const torch::Tensor& prev_features, const torch::Tensor& prev_ego2img,
                            const torch::Tensor& cur2prev, int64_t image_h, int64_t image_w) const;
  int64_t macs(int64_t H, int64_t W, int64_t cameras) const;  ///< the similarity net, per hypothesis map

  torch::nn::Sequential similarity_net{nullptr};

 private:
  StereoConfig cfg_;
};
TORCH_MODULE(ShortTermStereo);

}  // namespace cvtocc
