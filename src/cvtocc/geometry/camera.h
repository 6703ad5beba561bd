// Pinhole cameras on the ego vehicle. `intrinsics` maps the camera sensor frame to the image (it may include
// the sensor-axes -> optical-axes permutation, as Occ3D-Waymo's "sensor2img" does); `sensor2ego` places the
// camera on the vehicle. The projection the network uses is ego2img = intrinsics · inv(sensor2ego) (what
// the official code calls "lidar2img"), with the image resize folded in as diag(s, s, 1, 1) · ego2img.
#pragma once

#include <string>
#include <vector>

#include <torch/types.h>

#include "cvtocc/geometry/mat4.h"
#include "cvtocc/geometry/rigid_transform.h"

namespace cvtocc {

/// Depth below which a point counts as behind the camera (spec §3.5).
inline constexpr double kMinProjectionDepth = 1e-5;

struct Camera {
  std::string name;
  Mat4 intrinsics;           ///< sensor -> image (4x4; a 3x3 K is embedded top-left)
  RigidTransform sensor2ego;  ///< sensor -> ego
  int64_t width = 0;          ///< image width in pixels
  int64_t height = 0;         ///< image height in pixels

  /// intrinsics · inv(sensor2ego).
  Mat4 ego2img() const;
  /// The optical centre in the ego frame (the translation of sensor2ego).
  Vec3 centre() const { return sensor2ego.translation(); }
  /// The camera after resizing its image by `scale` (intrinsics scaled by diag(s, s, 1, 1), sizes rounded).
  Camera resized(double scale) const;
};

/// diag(s, s, 1, 1): the change of an image-space projection when the image is resized by s (no half-pixel
/// correction, as mmcv's RandomScaleImageMultiViewImage does).
Mat4 image_scale_matrix(double scale);

/// Projection of one point.
struct PixelProjection {
  double u = 0, v = 0;    ///< pixel coordinates (x right, y down), p[0:2] / max(depth, 1e-5)
  double depth = 0;       ///< p[2] of ego2img · (x, y, z, 1)
  bool in_image = false;  ///< depth > 1e-5 and 0 < u/W < 1 and 0 < v/H < 1 (strict)
};
PixelProjection project_point(const Mat4& ego2img, const Vec3& p, double image_width, double image_height);

/// Batched projection, computed in the dtype of `points` (the encoder uses float32, as the official code).
struct Projections {
  torch::Tensor uv;     ///< (N, P, 2) normalised image coordinates u/W, v/H
  torch::Tensor depth;  ///< (N, P)
  torch::Tensor mask;   ///< (N, P) bool, as PixelProjection::in_image
};
/// ego2img (4, 4) or (N, 4, 4); points (P, 3). A single matrix gives N = 1.
Projections project_points(const torch::Tensor& ego2img, const torch::Tensor& points, double image_width,
                           double image_height);

/// The rig's ego2img matrices stacked as (N, 4, 4) float64.
torch::Tensor stack_ego2img(const std::vector<Camera>& cameras);

}  // namespace cvtocc
