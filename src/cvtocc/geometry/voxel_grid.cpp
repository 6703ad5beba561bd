#include "cvtocc/geometry/voxel_grid.h"

#include <cmath>

#include "cvtocc/core/error.h"

namespace cvtocc {

void GridConfig::visit(ConfigVisitor& v) {
  field(v, "point_cloud_range", point_cloud_range,
        "[x_min, y_min, z_min, x_max, y_max, z_max] in metres, ego frame (x forward, y left, z up)");
  field(v, "voxel_size", voxel_size,
        "voxel edge per axis [x, y, z] in metres; each must divide its extent of the range");
  for (int a = 0; a < 3; ++a) {
    v.check(point_cloud_range[a + 3] > point_cloud_range[a], "point_cloud_range",
            "each max must exceed its min");
    v.check(voxel_size[a] > 0, "voxel_size", "must be positive");
    const double extent = point_cloud_range[a + 3] - point_cloud_range[a];
    const double n = std::round(extent / voxel_size[a]);
    v.check(n >= 1 && std::abs(n * voxel_size[a] - extent) <= 1e-6 * extent, "voxel_size",
            "each voxel size must divide its extent of point_cloud_range");
  }
}

VoxelGrid::VoxelGrid(const GridConfig& cfg) : range_(cfg.point_cloud_range), voxel_(cfg.voxel_size) {
  static const char* names[] = {"x", "y", "z"};
  for (int a = 0; a < 3; ++a) {
    const double extent = range_[a + 3] - range_[a];
    CVTOCC_CHECK(extent > 0 && std::isfinite(extent), "grid: empty or invalid ", names[a], " range [", range_[a],
                 ", ", range_[a + 3], "]");
    CVTOCC_CHECK(voxel_[a] > 0, "grid: voxel size along ", names[a], " must be positive, got ", voxel_[a]);
    const double n = std::round(extent / voxel_[a]);
    CVTOCC_CHECK(n >= 1 && std::abs(n * voxel_[a] - extent) <= 1e-6 * extent, "grid: voxel size ", voxel_[a],
                 " does not divide the ", names[a], " extent ", extent);
    dims_[a] = static_cast<int64_t>(n);
  }
}

Vec3 VoxelGrid::range_centre() const {
  return {(range_[0] + range_[3]) / 2, (range_[1] + range_[4]) / 2, (range_[2] + range_[5]) / 2};
}

Vec3 VoxelGrid::half_extent() const {
  return {(range_[3] - range_[0]) / 2, (range_[4] - range_[1]) / 2, (range_[5] - range_[2]) / 2};
}

Vec3 VoxelGrid::voxel_centre(const Index3& idx) const {
  return {range_[0] + voxel_[0] * (static_cast<double>(idx.i) + 0.5),
          range_[1] + voxel_[1] * (static_cast<double>(idx.j) + 0.5),
          range_[2] + voxel_[2] * (static_cast<double>(idx.k) + 0.5)};
}

std::optional<Index3> VoxelGrid::index_of(const Vec3& p) const {
  const double c[3] = {p.x, p.y, p.z};
  int64_t out[3];
  for (int a = 0; a < 3; ++a) {
    if (!(c[a] >= range_[a] && c[a] < range_[a + 3])) return std::nullopt;
    out[a] = static_cast<int64_t>(std::floor((c[a] - range_[a]) / voxel_[a]));
    // Rounding at the upper edge of a cell can give dims; the point is still inside the range.
    out[a] = std::min<int64_t>(std::max<int64_t>(out[a], 0), dims_[a] - 1);
  }
  return Index3{out[0], out[1], out[2]};
}

bool VoxelGrid::contains_strict(const Vec3& p) const {
  return range_[0] < p.x && p.x < range_[3] && range_[1] < p.y && p.y < range_[4] && range_[2] < p.z &&
         p.z < range_[5];
}

Index3 VoxelGrid::from_linear_index(int64_t n) const {
  const int64_t k = n % dims_[2];
  const int64_t j = (n / dims_[2]) % dims_[1];
  const int64_t i = n / (dims_[2] * dims_[1]);
  return {i, j, k};
}

torch::Tensor VoxelGrid::axis_centres(int axis) const {
  TORCH_CHECK(axis >= 0 && axis < 3, "VoxelGrid::axis_centres: axis must be 0, 1 or 2, got ", axis);
  // torch.linspace of the first and last centres, exactly as the official code builds its reference grid, so
  // that sampled voxel centres reproduce its bits (scale 1 in the current frame returns the volume exactly).
  const double half = voxel_[axis] / 2;
  return torch::linspace(range_[axis] + half, range_[axis + 3] - half, dims_[axis], torch::kFloat64);
}

torch::Tensor VoxelGrid::centres() const {
  auto grids = torch::meshgrid({axis_centres(0), axis_centres(1), axis_centres(2)}, "ij");
  return torch::stack(grids, -1);
}

torch::Tensor VoxelGrid::normalize(const torch::Tensor& points) const {
  TORCH_CHECK(points.dim() >= 1 && points.size(-1) == 3, "VoxelGrid::normalize: expected points (..., 3), got ",
              points.sizes());
  const Vec3 c = range_centre(), h = half_extent();
  const auto opts = torch::TensorOptions().dtype(points.scalar_type()).device(points.device());
  return (points - torch::tensor({c.x, c.y, c.z}, opts)) / torch::tensor({h.x, h.y, h.z}, opts);
}

}  // namespace cvtocc
