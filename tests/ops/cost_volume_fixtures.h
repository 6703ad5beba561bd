// Fixtures shared by the cost-volume op tests (sampling and the fused convolution).
#pragma once

#include <torch/torch.h>

#include "cvtocc/geometry/rigid_transform.h"
#include "cvtocc/geometry/voxel_grid.h"

namespace cvtocc::ops::testing {

/// 9 x 7 x 5 voxels (odd sizes): x in [-4.5, 4.5] at 1 m, y in [-3.5, 3.5] at 1 m, z in [-1, 1.5] at 0.5 m.
inline VoxelGrid small_grid() {
  GridConfig g;
  g.point_cloud_range = {-4.5, -3.5, -1.0, 4.5, 3.5, 1.5};
  g.voxel_size = {1.0, 1.0, 0.5};
  return VoxelGrid(g);
}

/// T relative transforms (T, 4, 4) float64: random small yaws and shifts, the identity last (the current frame).
inline torch::Tensor random_poses(int64_t T, uint64_t seed) {
  torch::manual_seed(seed);
  std::vector<torch::Tensor> m;
  for (int64_t t = 0; t + 1 < T; ++t) {
    const auto r = torch::rand({4}, torch::kFloat64);
    m.push_back(RigidTransform::from_yaw((r[0].item<double>() - 0.5) * 0.4,
                                         {(r[1].item<double>() - 0.5) * 2.3, (r[2].item<double>() - 0.5) * 1.7,
                                          (r[3].item<double>() - 0.5) * 0.3})
                    .to_tensor());
  }
  m.push_back(torch::eye(4, torch::kFloat64));
  return torch::stack(m);
}

}  // namespace cvtocc::ops::testing
