// The Occ3D evaluation with the paper's analysis (spec §5, paper Table 3): one global confusion matrix over the
// valid voxels of every frame, and beside it the same matrix restricted to
//   range: voxels whose centre has |x| below / above eval.range_split of the grid's reach (Occ3D: 20 of 40 m);
//   speed: frames of "fast" / "slow" scenes, speed = ‖t_last − t_first‖ / frames (net displacement per frame,
//          spec §5.3), fast when above eval.fast_speed_threshold (default 1.0 m per frame at 10 Hz);
// and the binary occupied/free scores of the whole matrix. report() gives report.json's content; the Markdown
// table follows the column order of the paper's Table 1 (headline classes) and Table 3 (splits).
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <torch/types.h>

#include "cvtocc/config/run_config.h"
#include "cvtocc/data/manifest.h"
#include "cvtocc/data/occ_labels.h"
#include "cvtocc/eval/confusion_matrix.h"
#include "cvtocc/eval/ray_iou.h"

namespace cvtocc {

struct SceneSpeed {
  std::string scene;
  double metres_per_frame = 0.0;
  bool fast = false;
};
/// The speed above which a scene of cfg.split is "fast": cfg.fast_speed_threshold, or the median scene speed
/// of the split (an even count: the mean of the middle two, so the halves are equal when speeds differ).
double fast_speed_threshold(const Manifest& manifest, const EvalConfig& cfg);

/// Speeds of the split's scenes from the manifest poses (data/dataset_stats.h scene_speed, spec §5.3).
std::vector<SceneSpeed> scene_speeds(const Manifest& manifest, const std::string& split, double threshold);

/// Where the numbers came from; all of it goes into the report.
struct EvalProvenance {
  std::string method;      ///< "model" or "prediction files"
  std::string config;      ///< config file ("" = defaults)
  std::string checkpoint;  ///< weights or checkpoint file
  std::string pred_dir;    ///< prediction folder
  std::string dataset;     ///< dataset folder
};

class OccupancyEvaluator {
 public:
  OccupancyEvaluator(const Manifest& manifest, const EvalConfig& cfg, const MaskPolicy& masks);

  /// Frame `frame_index` of `scene`: gt and pred integer [X, Y, Z], valid bool [X, Y, Z] (the mIoU's voxels);
  /// fov bool [X, Y, Z], the cameras' field of view that RayIoU keeps its rays in (undefined: every voxel).
  void add(const std::string& scene, int64_t frame_index, const torch::Tensor& gt, const torch::Tensor& valid,
           const torch::Tensor& pred, const torch::Tensor& fov = {});
  int64_t frames() const { return frames_; }
  const ConfusionMatrix& overall() const { return overall_; }
  /// RayIoU's counts (nothing when eval.ray_iou.enabled is false).
  const std::optional<RayIouEvaluator>& rays() const { return rays_; }

  /// Every count the report is made of, as one vector of integers (the confusion matrices, RayIoU's counts, the
  /// frames), and the same put back: an evaluation sharded by scene over ranks sums the ranks' vectors and
  /// restores the sum, which gives the report of one evaluation over every scene (the counts are exact).
  std::vector<int64_t> counts_state() const;
  void restore_counts_state(const std::vector<int64_t>& state);

  /// The report (see the file comment); `extra` is merged in (latency, memory, ...).
  nlohmann::json report(const EvalProvenance& from, const nlohmann::json& extra = {}) const;

 private:
  const Manifest& manifest_;
  EvalConfig cfg_;
  MaskPolicy masks_;
  std::map<std::string, SceneSpeed> speeds_;
  double speed_threshold_ = 1.0;
  torch::Tensor near_;  ///< bool [X, 1, 1]
  double range_boundary_ = 0.0, range_reach_ = 0.0;
  ConfusionMatrix overall_, near_m_, far_m_, fast_m_, slow_m_;
  std::optional<RayIouEvaluator> rays_;
  int64_t frames_ = 0;
};

/// The Markdown version of a report: provenance, the Table 1 row, the Table 3 row, and all per-class IoUs
/// (RayIoU beside mIoU in each when the report has it).
std::string report_markdown(const nlohmann::json& report);
/// Writes out_dir/report.json and out_dir/report.md atomically.
void write_report(const std::filesystem::path& out_dir, const nlohmann::json& report);

}  // namespace cvtocc
