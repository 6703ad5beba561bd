// SOLOFusion's view transformer (ViewTransformerSOLOFusion, an LSS "lift, splat" with BEVDepth's depth branch;
// spec §3.12): the neck's map of each camera gives a depth distribution over D bins and a context feature per
// pixel; every (pixel, bin) is a frustum point in the ego frame, and the context weighted by the bin's
// probability is summed into the BEV cell of the point (ops::voxel_pooling).
//
//   depth branch: se (input_conv 1x1 in -> 256, times sigmoid(fc(camera parameters))), extra_depthnet
//                 (ResNetForBEVDet, 3 BasicBlocks of 256), dcn (DCNv2 3x3 + BN), depthnet (1x1 256 -> D)
//   context:      featnet (1x1 in -> numC_Trans)
//   BEV:          x, y cells of the occupancy grid (200 x 200 at paper scale), one z bin over z_range
//
// Where this differs from the official code (documented choices, not in the spec):
//   * frustum pixels sit at the feature pixels' centres ((i + 0.5) · downsample in the image), not at BEVDet's
//     linspace(0, W_img − 1, w), so a bin's point is the ray through the centre of the pixel it describes;
//   * a point's cell is floor((x − x_min) / dx) (BEVDet truncates towards zero, which puts the points up to one
//     cell outside the near edges into the edge cells);
//   * the SE module reads the 12 entries of the camera's ego -> image matrix (its image rows divided by the
//     image width and height) where BEVDepth reads 33 values of intrinsics, augmentation and sensor-to-ego
//     pose: cvtocc's frames carry ego2img, not its factors. se.fc therefore has 12 inputs, not 33.
// The depth bins are BEVDet's: d_k = start + k · step for k = 0 .. D − 1 ([2, 58) at 0.5 m: D = 112).
#pragma once

#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>

#include "cvtocc/core/config.h"
#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/models/backbone/bevdet_resnet.h"
#include "cvtocc/models/backbone/deform_conv.h"

namespace cvtocc {

struct ViewTransformerConfig {
  std::vector<double> depth_bins{2.0, 58.0, 0.5};  ///< start, stop, step (metres)
  int64_t channels = 80;                            ///< numC_Trans: the BEV's width
  int64_t downsample = 16;                          ///< the feature map's stride in the image
  std::vector<double> z_range{-10.0, 10.0};         ///< the one BEV z bin
  int64_t depth_channels = 256;                     ///< width of the depth branch
  int64_t depth_blocks = 3;                         ///< BasicBlocks of the extra depth net
  void visit(ConfigVisitor& v);
  int64_t num_bins() const;
};

/// BEVDepth's SELikeModule: a 1x1 conv in -> out, scaled per channel by sigmoid(Linear(BN(camera parameters))).
class CameraAwareSEImpl : public torch::nn::Module {
 public:
  CameraAwareSEImpl(int64_t in, int64_t out, int64_t camera_params);
  /// x (N, in, h, w), params (N, camera_params) -> (N, out, h, w)
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& params);
  torch::nn::Conv2d input_conv{nullptr};
  torch::nn::Sequential fc{nullptr};  ///< 0 BatchNorm1d, 1 Linear, 2 Sigmoid
};
TORCH_MODULE(CameraAwareSE);

struct ViewTransformerOutput {
  torch::Tensor depth_logits;  ///< (N, D, h, w) the mono depth logits (the stereo term is added to these)
  torch::Tensor context;       ///< (N, C, h, w)
};

class LSSViewTransformerImpl : public torch::nn::Module {
 public:
  static constexpr int64_t kCameraParams = 12;

  /// in_channels: the image neck's width; grid: the BEV's x, y cells.
  LSSViewTransformerImpl(int64_t in_channels, const ViewTransformerConfig& cfg, const VoxelGrid& grid);

  /// The depth branch and the context of the neck's map x (N, in, h, w); ego2img (N, 4, 4) float64 with the
  /// image resize included, image_h, image_w the padded image size.
  ViewTransformerOutput forward(const torch::Tensor& x, const torch::Tensor& ego2img, int64_t image_h,
                                int64_t image_w);
  /// Splat: depth probabilities (N, D, h, w) and context (N, C, h, w) -> the BEV (C, Y, X), cell (j, i) =
  /// query j·X + i of the grid, through the frustum's cells (frustum_cells).
  torch::Tensor splat(const torch::Tensor& depth, const torch::Tensor& context, const torch::Tensor& cells) const;

  /// The ego coordinates (N, D, h, w, 3) float64 of the frustum points of an h x w feature map.
  torch::Tensor frustum_points(const torch::Tensor& ego2img, int64_t h, int64_t w) const;
  /// The flat BEV cell j·X + i of every frustum point (N, D, h, w) int64, −1 outside the BEV.
  torch::Tensor frustum_cells(const torch::Tensor& ego2img, int64_t h, int64_t w) const;
  /// The SE module's camera parameters (N, 12) float32 (see the file comment).
  static torch::Tensor camera_parameters(const torch::Tensor& ego2img, int64_t image_h, int64_t image_w);
  /// The bins' depths (D) float64.
  const torch::Tensor& bin_depths() const { return bins_; }

  int64_t macs(int64_t h, int64_t w) const;  ///< per camera, the pooling not counted

  CameraAwareSE se{nullptr};
  BEVDetResNet extra_depthnet{nullptr};
  torch::nn::Sequential dcn{nullptr};  ///< 0 ModulatedDeformConv2dPack, 1 BatchNorm2d
  torch::nn::Conv2d depthnet{nullptr}, featnet{nullptr};

 private:
  ViewTransformerConfig cfg_;
  VoxelGrid grid_;
  torch::Tensor bins_;
};
TORCH_MODULE(LSSViewTransformer);

}  // namespace cvtocc
