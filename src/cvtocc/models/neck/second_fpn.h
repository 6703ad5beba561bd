// mmdet3d's SECONDFPN as SOLOFusion uses it (spec §3.12): every input map brought to one stride by its own
// deblock (a transposed conv of kernel = stride = s for an upsampling stride s ≥ 1, a conv of kernel = stride =
// 1/s for s < 1; no bias), BatchNorm (eps 1e-3, momentum 0.01) and ReLU, then concatenated along channels.
// SOLOFusion builds three: the image neck ([256, 512, 1024, 2048] at strides [0.25, 0.5, 1, 2] -> 4 x 128 at
// 1/16), the stereo neck (strides [1, 2, 4, 8] -> 4 x 64 at 1/4, then its final_conv to 64) and the BEV
// encoder's neck. The optional final_conv (SECONDFPN_solo's `final_conv_feature_dim`) follows the concatenation:
// a 3x3 conv to half the concatenated width, BN, ReLU and a 1x1 conv to the final width, neither conv with bias.
// Parameter names: deblocks.{i}.0.weight (conv), deblocks.{i}.1.* (BN), final_conv.{0,1,3}.*.
#pragma once

#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/container/sequential.h>

namespace cvtocc {

class SecondFPNImpl : public torch::nn::Module {
 public:
  /// One deblock per input map: in_channels[i] -> out_channels[i] at upsample_strides[i] (0.25 = a stride-4 conv);
  /// final_conv_channels > 0 adds the final_conv to that width.
  SecondFPNImpl(const std::vector<int64_t>& in_channels, const std::vector<int64_t>& out_channels,
                const std::vector<double>& upsample_strides, int64_t final_conv_channels = 0);
  /// The maps, shallowest first (as many as deblocks) -> (N, Σ out_channels, h, w).
  torch::Tensor forward(const std::vector<torch::Tensor>& inputs);
  /// Multiply-accumulates given the input maps' sizes (h, w).
  int64_t macs(const std::vector<std::pair<int64_t, int64_t>>& sizes) const;
  int64_t out_channels() const;

  torch::nn::ModuleList deblocks{nullptr};
  torch::nn::Sequential final_conv{nullptr};  ///< null without final_conv_channels

 private:
  std::vector<int64_t> in_, out_;
  int64_t final_ = 0;
  std::vector<double> strides_;
};
TORCH_MODULE(SecondFPN);

}  // namespace cvtocc
