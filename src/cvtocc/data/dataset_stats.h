// What `cvtocc inspect-data` reports about a dataset folder, and its --check pass.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "cvtocc/data/manifest.h"
#include "cvtocc/data/occ_labels.h"

namespace cvtocc {

/// The scene's frames in time order (timestamp, then frame index), whatever order the manifest lists them in.
std::vector<const Frame*> frames_in_time_order(const Scene& scene);

/// Net start-to-end displacement of a scene divided by its frame count, in metres per frame: the speed of
/// the official condition benchmark (spec §5.3). 0 for an empty scene.
double scene_speed(const Scene& scene);

struct DatasetStats {
  std::map<std::string, std::pair<int64_t, int64_t>> splits;  ///< split -> (scenes, frames)
  std::map<std::string, std::map<std::string, int64_t>> image_sizes;  ///< camera -> "WxH" -> frames
  int64_t labelled_frames = 0;
  std::vector<int64_t> class_counts;  ///< over valid voxels, training label space
  int64_t voxels = 0, valid = 0, camera = 0, lidar = 0, infov = 0;
  double step_min = 0, step_mean = 0, step_max = 0;  ///< ego displacement between consecutive frames (m)
  std::vector<std::pair<std::string, double>> scene_speeds;  ///< scene -> m/frame (spec §5.3)
  double speed_threshold = 1.0;
  int64_t fast_scenes = 0, slow_scenes = 0;
};

/// Statistics over `split` ("" = all). Reads every label file when `read_labels` (the class histogram and the
/// mask coverage need them). With `problems`, it is also the --check pass, in the same single read: every image
/// is opened and compared with the manifest, labels are read, and each problem is recorded (one line each)
/// instead of thrown; frames whose label cannot be read are left out of the histogram.
DatasetStats compute_dataset_stats(const Manifest& m, const std::string& split, const MaskPolicy& masks,
                                   bool read_labels, double speed_threshold = 1.0,
                                   std::vector<std::string>* problems = nullptr);
std::string format_dataset_stats(const Manifest& m, const DatasetStats& s, const MaskPolicy& masks);

/// Opens every image and label file referenced by `split` and lists every problem found (one line each):
/// compute_dataset_stats with `problems`, statistics discarded.
std::vector<std::string> check_dataset_files(const Manifest& m, const std::string& split, const MaskPolicy& masks);

}  // namespace cvtocc
