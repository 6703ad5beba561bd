// `cvtocc synth`: writes a synthetic Occ3D-Waymo-style dataset folder (manifest.json, PNG images in manifest
// camera order, *_04.npz labels with voxel_label / infov / final_voxel_state / origin_voxel_state).
#pragma once

#include <filesystem>
#include <functional>
#include <string>

#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/synth/camera_rig.h"
#include "cvtocc/synth/occupancy_labels.h"

namespace cvtocc::synth {

struct SynthPreset {
  std::string name;
  RigKind rig = RigKind::Waymo5;
  int64_t image_width = 160, image_height = 96;  ///< file size of the tallest cameras
  int render_factor = 1;   ///< images are rendered at 1/factor of the file size and upsampled (bilinear)
  GridConfig grid;
  int scenes = 32, frames = 40;  ///< defaults of --scenes and --frames
  int val_scenes = 0;           ///< default of --val-scenes with the preset's scene count (0 = a third of the scenes)
  double parked_probability = 0.5;  ///< chance of a parked vehicle at each curb slot (denser rows: more occlusion)
  bool floating_world = false;      ///< the parallax world: floating objects only (scene_generator.h)
  double haze = 1.0;                ///< the renderer's distance haze (0: none)
  int camera_stride = 2;        ///< camera-visibility rays: one per stride x stride rendered pixels
  LidarModel lidar;
};

/// "tiny" (the demo's data: 5 cameras at 96x160 / 66x160, 50 x 50 x 8 voxels of 1.6 x 1.6 x 0.8 m, 32 scenes of
/// 40 frames, 8 of them val),
/// "experiment" (the world of docs/results.md: the tiny rig and grid, 32 scenes of 80 frames, 8 of them val
/// (4 fast, 4 slow; the median speed split), denser parked rows),
/// "parallax" (docs/results.md §4: the experiment world's rig, grid, scenes and drives with floating objects of
/// distance-independent angular size and texture, and no haze: depth must come from motion),
/// "waymo" (paper scale: 1280x1920 / 886x1920 files rendered at 640x960, 200 x 200 x 16 at 0.4 m),
/// "nuscenes" (6 cameras at 900x1600 rendered at 450x800, 200 x 200 x 16). Throws a usage Error otherwise.
SynthPreset synth_preset(const std::string& name);

struct SynthOptions {
  SynthPreset preset;
  std::filesystem::path out;
  int scenes = 6;
  int frames = 40;
  int val_scenes = 0;  ///< the last scenes are val; 0 = a third of the scenes (at least 1 when there are 2 or more)
  uint64_t seed = 0;
  bool preview = false;  ///< also write preview/<scene>_<frame>.png (cameras, BEV labels, masks)
  bool overwrite = false;
};

struct SynthStats {
  int64_t frames = 0;
  double seconds = 0;     ///< wall time of rendering, labelling and writing
  double world_seconds = 0;  ///< wall time spent generating worlds
};

/// Generates the dataset into a temporary folder beside `out` and renames it into place when complete.
/// `progress(done, total)` is called after every frame.
SynthStats generate_synthetic_dataset(const SynthOptions& opts,
                                      const std::function<void(int64_t, int64_t)>& progress = {});


}  // namespace cvtocc::synth
