#include "cvtocc/geometry/line_of_sight.h"

#include <limits>

namespace cvtocc {

std::vector<double> default_line_of_sight_scales() {
  return {0.8, 0.85, 0.9, 0.95, 1.0, 1.05, 1.1, 1.15, 1.2};
}

std::vector<double> round_scales_to_float32(const std::vector<double>& scales) {
  std::vector<double> out;
  out.reserve(scales.size());
  for (const double s : scales) out.push_back(static_cast<double>(static_cast<float>(s)));
  return out;
}

namespace {

torch::Tensor scales_tensor(const std::vector<double>& scales, const torch::Tensor& like, int64_t point_dims) {
  TORCH_CHECK(!scales.empty(), "line of sight: expected at least one scale");
  std::vector<int64_t> shape(static_cast<size_t>(point_dims) + 1, 1);
  shape[0] = static_cast<int64_t>(scales.size());
  return torch::tensor(scales, torch::TensorOptions().dtype(torch::kFloat64).device(like.device())).view(shape);
}

}  // namespace

torch::Tensor line_of_sight_points_about_origin(const torch::Tensor& points, const std::vector<double>& scales) {
  TORCH_CHECK(points.dim() >= 1 && points.size(-1) == 3, "line of sight: expected points (..., 3), got ",
              points.sizes());
  const auto p = points.to(torch::kFloat64);
  return scales_tensor(scales, p, p.dim()) * p.unsqueeze(0);
}

torch::Tensor line_of_sight_points_from(const torch::Tensor& points, const torch::Tensor& origins,
                                        const std::vector<double>& scales) {
  TORCH_CHECK(points.dim() >= 1 && points.size(-1) == 3, "line of sight: expected points (..., 3), got ",
              points.sizes());
  TORCH_CHECK(origins.dim() >= 1 && origins.size(-1) == 3, "line of sight: expected origins (..., 3), got ",
              origins.sizes());
  const auto p = points.to(torch::kFloat64);
  const auto c = origins.to(p.device(), torch::kFloat64);
  return c.unsqueeze(0) + scales_tensor(scales, p, p.dim()) * (p - c).unsqueeze(0);
}

torch::Tensor viewing_camera(const std::vector<Camera>& cameras, const torch::Tensor& points) {
  TORCH_CHECK(points.dim() == 2 && points.size(1) == 3, "viewing_camera: expected points (P, 3), got ",
              points.sizes());
  const auto p = points.to(torch::kFloat64);
  auto best = torch::full({p.size(0)}, -1, torch::kInt64);
  auto best_dist = torch::full({p.size(0)}, std::numeric_limits<double>::infinity(), torch::kFloat64);
  for (size_t n = 0; n < cameras.size(); ++n) {
    const auto& cam = cameras[n];
    const auto proj = project_points(cam.ego2img().to_tensor(), p, static_cast<double>(cam.width),
                                     static_cast<double>(cam.height));
    const auto uv = proj.uv[0] - 0.5;  // (P, 2), offset from the image centre
    const auto dist = (uv * uv).sum(1);
    const auto better = proj.mask[0] & (dist < best_dist);
    best = torch::where(better, torch::full_like(best, static_cast<int64_t>(n)), best);
    best_dist = torch::where(better, dist, best_dist);
  }
  return best;
}

torch::Tensor viewing_camera_centres(const std::vector<Camera>& cameras, const torch::Tensor& points,
                                     const Vec3& fallback) {
  const auto which = viewing_camera(cameras, points);
  std::vector<double> table;
  for (const auto& cam : cameras) {
    const Vec3 c = cam.centre();
    table.insert(table.end(), {c.x, c.y, c.z});
  }
  table.insert(table.end(), {fallback.x, fallback.y, fallback.z});
  const auto centres = torch::tensor(table, torch::kFloat64).view({-1, 3});
  const auto row = torch::where(which >= 0, which, torch::full_like(which, static_cast<int64_t>(cameras.size())));
  return centres.index_select(0, row);
}

torch::Tensor viewing_camera_centres(const torch::Tensor& ego2img, double width, double height,
                                     const torch::Tensor& points, const Vec3& fallback) {
  TORCH_CHECK(ego2img.dim() == 3 && ego2img.size(1) == 4 && ego2img.size(2) == 4,
              "viewing_camera_centres: expected ego2img (N, 4, 4), got ", ego2img.sizes());
  TORCH_CHECK(points.dim() == 2 && points.size(1) == 3, "viewing_camera_centres: expected points (P, 3), got ",
              points.sizes());
  const auto p = points.to(torch::kFloat64);
  const auto P = ego2img.to(p.device(), torch::kFloat64);  // on the points' device, whichever that is
  const auto proj = project_points(P, p, width, height);  // uv (N, P, 2) normalised, mask (N, P)
  const auto dist = ((proj.uv - 0.5) * (proj.uv - 0.5)).sum(-1).masked_fill(~proj.mask, std::numeric_limits<double>::infinity());
  const auto best = std::get<1>(dist.min(0));               // (P)
  const auto seen = proj.mask.any(0);                       // (P)
  const auto M = P.narrow(1, 0, 3).narrow(2, 0, 3), m = P.narrow(1, 0, 3).narrow(2, 3, 1);
  const auto centres = -at::linalg_solve(M, m).squeeze(-1);  // (N, 3)
  const auto chosen = centres.index_select(0, best);
  const auto fb = torch::tensor({fallback.x, fallback.y, fallback.z}, chosen.options()).expand_as(chosen);
  return torch::where(seen.unsqueeze(1), chosen, fb);
}

}  // namespace cvtocc
