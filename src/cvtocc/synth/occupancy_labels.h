// Voxel labels and visibility masks of a world snapshot, made the way Occ3D makes them: semantic occupancy in
// the current ego frame, camera visibility by casting camera rays through the grid (3-D DDA) up to and
// including the first occupied voxel, `infov` for voxels inside some camera's frustum, and a LiDAR mask from a
// simulated roof LiDAR.
#pragma once

#include <torch/types.h>

#include "cvtocc/geometry/camera.h"
#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/synth/world.h"

namespace cvtocc::synth {

struct LidarModel {
  Vec3 origin{0.0, 0.0, 2.0};  ///< ego frame
  int beams = 64;
  double elevation_min_deg = -25.0, elevation_max_deg = 3.0;
  int azimuths = 1024;
  void visit(ConfigVisitor& v);
};

struct SnapshotLabels {
  torch::Tensor semantics;  ///< uint8 [X, Y, Z], training label space (free = 15)
  torch::Tensor camera;     ///< bool: seen by some camera ray (final_voxel_state)
  torch::Tensor infov;      ///< bool: voxel centre inside some camera frustum
  torch::Tensor lidar;      ///< bool: seen by some LiDAR ray (origin_voxel_state)
};

/// Semantic occupancy of `primitives` (world frame) in the ego frame given by ego2world (a yaw-and-translation
/// pose on the ground): a voxel takes the class of the highest-priority primitive overlapping it; free voxels of
/// the layer holding the ground surface take the ground class.
torch::Tensor voxelize(const std::vector<Primitive>& primitives, const GroundMap& ground,
                       const RigidTransform& ego2world, const VoxelGrid& grid);

/// Voxels a ray from `origin` (ego frame) reaches through free voxels, the first occupied one included.
/// `visible` is a flat [X, Y, Z] byte mask; `occupied` tells occupancy by linear index.
void cast_visibility_ray(const VoxelGrid& grid, const uint8_t* semantics, const Vec3& origin, const Vec3& dir,
                         uint8_t* visible);

/// Camera visibility: rays through every `stride`-th pixel of each camera (ego-frame cameras).
torch::Tensor camera_visibility(const VoxelGrid& grid, const torch::Tensor& semantics,
                                const std::vector<Camera>& cameras, int stride);
/// Voxel centres that project into some camera image.
torch::Tensor in_field_of_view(const VoxelGrid& grid, const std::vector<Camera>& cameras);
torch::Tensor lidar_visibility(const VoxelGrid& grid, const torch::Tensor& semantics, const LidarModel& lidar);

SnapshotLabels label_snapshot(const std::vector<Primitive>& primitives, const GroundMap& ground,
                              const RigidTransform& ego2world, const VoxelGrid& grid,
                              const std::vector<Camera>& cameras, int camera_stride, const LidarModel& lidar);

}  // namespace cvtocc::synth
