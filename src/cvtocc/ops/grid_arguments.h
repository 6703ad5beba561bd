// A VoxelGrid through an autograd::Function's arguments and saved data, which take vectors of doubles: its
// point-cloud range and voxel size out, and the grid back. Internal to the ops that save a grid.
#pragma once

#include <algorithm>
#include <vector>

#include "cvtocc/geometry/voxel_grid.h"

namespace cvtocc::ops::detail {

struct GridArguments {
  std::vector<double> range, voxel;
};

inline GridArguments grid_arguments(const VoxelGrid& grid) {
  return {std::vector<double>(grid.range().begin(), grid.range().end()),
          std::vector<double>(grid.voxel_size().begin(), grid.voxel_size().end())};
}

inline VoxelGrid grid_from_arguments(const std::vector<double>& range, const std::vector<double>& voxel) {
  GridConfig gc;
  std::copy(range.begin(), range.end(), gc.point_cloud_range.begin());
  std::copy(voxel.begin(), voxel.end(), gc.voxel_size.begin());
  return VoxelGrid(gc);
}

}  // namespace cvtocc::ops::detail
