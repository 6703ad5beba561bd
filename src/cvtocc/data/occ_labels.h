// Occ3D label files -> training labels and the valid-voxel mask (spec §1.5, §1.8).
#pragma once

#include <filesystem>

#include <torch/types.h>

#include "cvtocc/core/config.h"
#include "cvtocc/data/manifest.h"

namespace cvtocc {

/// Free in Occ3D-Waymo's voxel_label; it becomes the last training class (15).
inline constexpr int64_t kWaymoFileFreeLabel = 23;

/// Which visibility masks make a voxel valid for the loss and the metrics. Recorded in every report.
struct MaskPolicy {
  bool use_camera_mask = true;
  bool use_lidar_mask = false;
  bool use_infov_mask = true;

  void visit(ConfigVisitor& v);
  /// "infov & camera" style description for reports.
  std::string describe(LabelFormat format) const;
};

struct OccupancyLabels {
  torch::Tensor semantics;  ///< uint8 [X, Y, Z], training label space (free = classes - 1)
  torch::Tensor valid;      ///< bool [X, Y, Z], the AND of the policy's masks
  torch::Tensor camera;     ///< bool [X, Y, Z] camera visibility
  torch::Tensor lidar;      ///< bool [X, Y, Z] LiDAR visibility
  torch::Tensor infov;      ///< bool [X, Y, Z] (all true for nuScenes)
};

/// Reads one label file of `format` for a grid of `dims` ([X, Y, Z]); `num_classes` includes free.
/// Any deviation (missing key, wrong shape, out-of-range label) is an input Error naming the file.
OccupancyLabels read_occ_labels(const std::filesystem::path& file, LabelFormat format,
                                const std::array<int64_t, 3>& dims, int64_t num_classes, const MaskPolicy& policy);

/// Writes Occ3D-Waymo style labels (voxel_label with free stored as 23, masks as uint8) to `file`.
void write_occ3d_waymo_labels(const std::filesystem::path& file, const torch::Tensor& semantics_train_space,
                              int64_t free_label, const torch::Tensor& infov, const torch::Tensor& camera,
                              const torch::Tensor& lidar);

}  // namespace cvtocc
