// The occupancy grid. Occ3D volumes are indexed [x, y, z] = [w, h, z]: i along ego x (forward), j along
// ego y (left), k along z (up), stored C-order so the linear index is (i·Y + j)·Z + k. BEV tensors flatten
// the (y, x) plane as q = h·W + w = j·X + i (spec §0).
#pragma once

#include <array>
#include <cstdint>
#include <optional>

#include <torch/types.h>

#include "cvtocc/core/config.h"
#include "cvtocc/geometry/mat4.h"

namespace cvtocc {

/// Grid geometry as configured. Defaults: the Occ3D grid of both benchmarks (200 x 200 x 16 at 0.4 m).
struct GridConfig {
  std::array<double, 6> point_cloud_range{-40.0, -40.0, -1.0, 40.0, 40.0, 5.4};
  std::array<double, 3> voxel_size{0.4, 0.4, 0.4};

  void visit(ConfigVisitor& v);
};

struct Index3 {
  int64_t i = 0, j = 0, k = 0;  ///< x, y, z indices
  bool operator==(const Index3& o) const { return i == o.i && j == o.j && k == o.k; }
};

class VoxelGrid {
 public:
  /// Throws an input Error if the range is empty or a voxel size does not divide its extent.
  explicit VoxelGrid(const GridConfig& cfg = {});

  int64_t size_x() const { return dims_[0]; }  ///< X = W
  int64_t size_y() const { return dims_[1]; }  ///< Y = H
  int64_t size_z() const { return dims_[2]; }  ///< Z
  std::array<int64_t, 3> dims() const { return dims_; }
  int64_t num_voxels() const { return dims_[0] * dims_[1] * dims_[2]; }
  int64_t num_bev_cells() const { return dims_[0] * dims_[1]; }
  const std::array<double, 6>& range() const { return range_; }
  const std::array<double, 3>& voxel_size() const { return voxel_; }
  Vec3 range_min() const { return {range_[0], range_[1], range_[2]}; }
  Vec3 range_max() const { return {range_[3], range_[4], range_[5]}; }
  /// Centre of the range box, the `bias` of the cost-volume normalisation ([0, 0, 2.2] for Occ3D).
  Vec3 range_centre() const;
  /// Half extents, the `half` of the normalisation ([40, 40, 3.2] for Occ3D).
  Vec3 half_extent() const;

  /// Centre of voxel (i, j, k): min + size·(index + 0.5). No bounds check.
  Vec3 voxel_centre(const Index3& idx) const;
  /// The voxel containing p, using half-open cells [min + size·i, min + size·(i+1)); nothing if p lies
  /// outside [min, max) on any axis.
  std::optional<Index3> index_of(const Vec3& p) const;
  /// Strictly inside the open range box (x_min < x < x_max, ...): the cost volume's in-range test (spec §3.7).
  bool contains_strict(const Vec3& p) const;

  /// C-order linear index of [x, y, z] volumes.
  int64_t linear_index(const Index3& idx) const { return (idx.i * dims_[1] + idx.j) * dims_[2] + idx.k; }
  Index3 from_linear_index(int64_t n) const;
  /// BEV query index q = h·W + w with w = i (x) and h = j (y).
  int64_t bev_query(int64_t i, int64_t j) const { return j * dims_[0] + i; }
  /// Inverse of bev_query: (i, j).
  std::pair<int64_t, int64_t> bev_cell(int64_t q) const { return {q % dims_[0], q / dims_[0]}; }

  /// Voxel-centre coordinates along one axis (0 = x, 1 = y, 2 = z), float64 (size_axis), computed as
  /// linspace(min + size/2, max − size/2) like the official code (voxel_centre may differ in the last bit).
  torch::Tensor axis_centres(int axis) const;
  /// All voxel centres, float64 (X, Y, Z, 3), indexed [i, j, k].
  torch::Tensor centres() const;
  /// grid_sample coordinates of points (..., 3) (align_corners=false): g = (p - centre) / half, per axis.
  /// Voxel i's centre maps to -1 + (2i + 1) / size. Returned in the input dtype.
  torch::Tensor normalize(const torch::Tensor& points) const;

 private:
  std::array<double, 6> range_;
  std::array<double, 3> voxel_;
  std::array<int64_t, 3> dims_;
};

}  // namespace cvtocc
