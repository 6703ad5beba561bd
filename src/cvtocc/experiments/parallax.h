// The parallax budget of a temporal configuration (docs/results.md): how far, in image feature cells, the
// cost volume's line-of-sight sweep (scales 0.8 … 1.2 about the ego origin, spec §3.7) moves across the image
// of the OLDEST history frame. A sweep that stays inside one feature cell gives the history no depth
// information; one that crosses many cells lets the network tell the depth hypotheses apart.
//
// Set-up: a voxel at range r abeam of the ego (x = 0, y = r, z = 1 m, the SIDE_LEFT camera's view), the ego
// driving straight at speed v; the oldest history frame is max(test_offsets) / fps seconds back, so the voxel sits
// at x = v · span in that frame's ego coordinates. Each of 41 points of the sweep s · p is projected into the
// history frame's cameras (the rig of the synthetic preset, resized by data.images.scale); the camera that
// images the voxel itself (s = 1) nearest its image centre is used, and the pixel length of the projected
// polyline inside its image, divided by the stride of the finest feature level, is the budget.
#pragma once

#include <string>
#include <vector>

#include "cvtocc/config/experiment_config.h"

namespace cvtocc::experiments {

struct ParallaxRow {
  double range_m = 0, speed_mps = 0, span_s = 0;
  std::string camera;         ///< the history camera that sees the voxel ("" = none)
  double pixels = 0;          ///< length of the projected sweep inside that image, network-input pixels
  double feature_cells = 0;   ///< pixels / the finest feature stride
  double voxels_swept = 0;    ///< the sweep's length in the current grid: 0.4 · r / voxel size (y)
  double cells_per_voxel = 0; ///< feature_cells / voxels_swept: image evidence per depth step of the grid
};

/// One row per (range, speed). `preset` names the synthetic rig (tiny / experiment / waymo) at its file size.
std::vector<ParallaxRow> parallax_budget(const ExperimentConfig& cfg, const std::string& preset,
                                         const std::vector<double>& ranges, const std::vector<double>& speeds,
                                         double fps = 10.0);

/// The finest feature stride of the config's backbone outputs (4 · 2^out_indices[0]).
int finest_feature_stride(const ExperimentConfig& cfg);

}  // namespace cvtocc::experiments
