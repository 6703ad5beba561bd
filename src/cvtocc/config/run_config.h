// The options of the jobs that consume a whole experiment: training (spec §4) and evaluation (spec §5). They
// live here, below the train/ and eval/ layers that implement them, so that one configs/*.yaml file describes
// an experiment end to end.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "cvtocc/core/config.h"
#include "cvtocc/core/precision.h"
#include "cvtocc/models/history_ablation.h"

namespace cvtocc {

/// AdamW with parameter groups (spec §4).
struct OptimizerConfig {
  double lr = 4e-4;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 0.01;
  double backbone_lr_mult = 0.1;
  double grad_clip = 35.0;
  void visit(ConfigVisitor& v);
};

enum class ScheduleUnit { Epoch, Iteration };
const std::vector<std::pair<const char*, ScheduleUnit>>& schedule_unit_names();

/// Linear warmup then cosine annealing to a floor (mmcv CosineAnnealing with warmup, spec §4).
struct ScheduleConfig {
  ScheduleUnit by = ScheduleUnit::Epoch;
  int64_t warmup_iters = 100;
  double warmup_ratio = 1.0 / 3.0;
  double min_lr_ratio = 1e-3;
  void visit(ConfigVisitor& v);
};

struct TrainConfig {
  OptimizerConfig optimizer;
  ScheduleConfig schedule;
  int64_t epochs = 8;
  int64_t max_iters = 0;
  int64_t epoch_length = 0;
  int64_t samples_per_step = 1;
  int64_t checkpoint_interval = 0;
  int64_t max_nonfinite_steps = 10;
  std::string split = "train";
  /// The forward passes' arithmetic (core/precision.h): float32, or bfloat16 under autocast as an option.
  TrainingPrecision precision = TrainingPrecision::Float32;
  void visit(ConfigVisitor& v);
};

/// How scenes are split into fast and slow (the paper's Table 3).
enum class SpeedSplit {
  Threshold,  ///< fast above eval.fast_speed_threshold (the official script: 1.0 m per frame)
  Median,     ///< fast above the median speed of the split's scenes ("two roughly equal parts", the paper)
};
const std::vector<std::pair<const char*, SpeedSplit>>& speed_split_names();

/// Which sensor the query rays of RayIoU start from (docs/metrics.md).
enum class RaySensor {
  Auto,      ///< by the dataset's label format: Occ3D-Waymo -> waymo, Occ3D-nuScenes -> nuscenes
  Waymo,     ///< the top LiDAR of the Waymo vehicle: (1.43, 0, 2.184) m, vertical field of view up to +2.4°
  Nuscenes,  ///< nuScenes' LIDAR_TOP: (0.944, 0, 1.840) m, pitches up to 0.21 rad (SparseOcc's constants)
  Custom,    ///< ray_iou.sensor_offset and ray_iou.pitch_max_deg
};
const std::vector<std::pair<const char*, RaySensor>>& ray_sensor_names();

/// RayIoU beside the voxel mIoU: SparseOcc's protocol (docs/metrics.md).
struct RayIouConfig {
  bool enabled = true;
  RaySensor sensor = RaySensor::Auto;
  std::array<double, 3> sensor_offset{1.43, 0.0, 2.184};
  double pitch_max_deg = 2.4;
  std::vector<double> thresholds{1.0, 2.0, 4.0};
  int64_t max_origins = 8;
  double origin_margin = 1.0;
  bool field_of_view_only = true;
  void visit(ConfigVisitor& v);
};

/// Evaluation (spec §5): the paper's Table 3 splits on top of the Occ3D confusion matrix.
struct EvalConfig {
  std::string split = "val";
  SpeedSplit speed_split = SpeedSplit::Threshold;
  double fast_speed_threshold = 1.0;
  double range_split = 0.5;
  double logit_adjustment = 0.0;
  HistoryAblation history = HistoryAblation::Frames;
  RayIouConfig ray_iou;
  void visit(ConfigVisitor& v);
};

}  // namespace cvtocc
