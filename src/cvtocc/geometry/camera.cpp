#include "cvtocc/geometry/camera.h"

#include <cmath>

namespace cvtocc {

Mat4 Camera::ego2img() const { return intrinsics * sensor2ego.inverse().matrix(); }

Camera Camera::resized(double scale) const {
  Camera out = *this;
  out.intrinsics = image_scale_matrix(scale) * intrinsics;
  out.width = static_cast<int64_t>(std::llround(static_cast<double>(width) * scale));
  out.height = static_cast<int64_t>(std::llround(static_cast<double>(height) * scale));
  return out;
}

Mat4 image_scale_matrix(double scale) { return Mat4::diagonal(scale, scale, 1.0, 1.0); }

PixelProjection project_point(const Mat4& ego2img, const Vec3& p, double image_width, double image_height) {
  const Vec4 h = ego2img.apply(p);
  PixelProjection out;
  out.depth = h.z;
  const double d = std::max(h.z, kMinProjectionDepth);
  out.u = h.x / d;
  out.v = h.y / d;
  const double un = out.u / image_width, vn = out.v / image_height;
  out.in_image = h.z > kMinProjectionDepth && un > 0.0 && un < 1.0 && vn > 0.0 && vn < 1.0;
  return out;
}

Projections project_points(const torch::Tensor& ego2img, const torch::Tensor& points, double image_width,
                           double image_height) {
  TORCH_CHECK(points.dim() == 2 && points.size(1) == 3, "project_points: expected points (P, 3), got ",
              points.sizes());
  TORCH_CHECK(points.is_floating_point(), "project_points: expected floating points, got ", points.scalar_type());
  TORCH_CHECK((ego2img.dim() == 2 || ego2img.dim() == 3) && ego2img.size(-1) == 4 && ego2img.size(-2) == 4,
              "project_points: expected ego2img (4, 4) or (N, 4, 4), got ", ego2img.sizes());
  const auto dtype = points.scalar_type();
  auto m = ego2img.to(points.device(), dtype);
  if (m.dim() == 2) m = m.unsqueeze(0);
  const auto ones = torch::ones({points.size(0), 1}, points.options());
  const auto homo = torch::cat({points, ones}, 1);  // (P, 4)
  // (N, 4, 4) x (4, P) -> (N, 4, P) -> (N, P, 4)
  const auto cam = torch::matmul(m, homo.t()).transpose(1, 2);
  Projections out;
  out.depth = cam.select(2, 2);
  const auto d = torch::clamp_min(out.depth, kMinProjectionDepth).unsqueeze(-1);
  auto uv = cam.slice(2, 0, 2) / d;
  const auto size = torch::tensor({image_width, image_height}, points.options());
  out.uv = uv / size;
  const auto u = out.uv.select(2, 0), v = out.uv.select(2, 1);
  out.mask = (out.depth > kMinProjectionDepth) & (u > 0.0) & (u < 1.0) & (v > 0.0) & (v < 1.0);
  return out;
}

torch::Tensor stack_ego2img(const std::vector<Camera>& cameras) {
  std::vector<torch::Tensor> mats;
  mats.reserve(cameras.size());
  for (const auto& c : cameras) mats.push_back(c.ego2img().to_tensor());
  return mats.empty() ? torch::empty({0, 4, 4}, torch::kFloat64) : torch::stack(mats);
}

}  // namespace cvtocc
