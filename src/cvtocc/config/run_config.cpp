#include "cvtocc/config/run_config.h"

#include <cmath>

namespace cvtocc {

void OptimizerConfig::visit(ConfigVisitor& v) {
  field(v, "lr", lr, "AdamW base learning rate");
  field(v, "beta1", beta1, "AdamW beta1");
  field(v, "beta2", beta2, "AdamW beta2");
  field(v, "eps", eps, "AdamW epsilon");
  field(v, "weight_decay", weight_decay, "decoupled weight decay on every parameter (no norm or bias exemption)");
  field(v, "backbone_lr_mult", backbone_lr_mult,
        "learning-rate multiplier of the img_backbone parameters (they use lr x this)");
  field(v, "grad_clip", grad_clip, "L2 max norm of all gradients together (0 = no clipping)");
  v.check(lr > 0, "lr", "must be positive");
  v.check(beta1 >= 0 && beta1 < 1, "beta1", "must be in [0, 1)");
  v.check(beta2 >= 0 && beta2 < 1, "beta2", "must be in [0, 1)");
  v.check(eps > 0, "eps", "must be positive");
  v.check(weight_decay >= 0, "weight_decay", "must be non-negative");
  v.check(backbone_lr_mult >= 0, "backbone_lr_mult", "must be non-negative");
  v.check(grad_clip >= 0, "grad_clip", "must be non-negative");
}

const std::vector<std::pair<const char*, ScheduleUnit>>& schedule_unit_names() {
  static const std::vector<std::pair<const char*, ScheduleUnit>> names{{"epoch", ScheduleUnit::Epoch},
                                                                       {"iteration", ScheduleUnit::Iteration}};
  return names;
}

void ScheduleConfig::visit(ConfigVisitor& v) {
  enum_field(v, "by", by, schedule_unit_names(), "cosine steps per epoch (official) or per iteration");
  field(v, "warmup_iters", warmup_iters, "linear warmup iterations (0 = none)");
  field(v, "warmup_ratio", warmup_ratio, "warmup start as a fraction of the regular LR");
  field(v, "min_lr_ratio", min_lr_ratio, "cosine floor as a fraction of the base LR");
  v.check(warmup_iters >= 0, "warmup_iters", "must be non-negative");
  v.check(warmup_ratio > 0 && warmup_ratio <= 1, "warmup_ratio", "must be in (0, 1]");
  v.check(min_lr_ratio >= 0 && min_lr_ratio <= 1, "min_lr_ratio", "must be in [0, 1]");
}

void TrainConfig::visit(ConfigVisitor& v) {
  field(v, "optimizer", optimizer, "AdamW and gradient clipping");
  field(v, "schedule", schedule, "warmup and cosine annealing");
  field(v, "epochs", epochs, "passes over the train split");
  field(v, "max_iters", max_iters,
        "stop after this many steps in total (0 = all epochs); the schedule keeps its epoch length");
  field(v, "epoch_length", epoch_length,
        "steps per epoch (0 = one per frame of the split, official; N = the first N positions of each epoch's "
        "shuffled order, so that epochs x N steps make a fixed budget over which the whole schedule runs)");
  field(v, "samples_per_step", samples_per_step,
        "samples per optimizer step on each rank, their gradients summed (gradient accumulation); a step's batch "
        "is samples_per_step x the ranks (train --nproc), taken in order from the epoch's shuffled positions, and "
        "an epoch of N positions makes N / batch steps");
  field(v, "checkpoint_interval", checkpoint_interval, "also checkpoint every N steps (0 = epoch ends only)");
  field(v, "max_nonfinite_steps", max_nonfinite_steps, "non-finite steps skipped (tolerated) before the run stops");
  field(v, "split", split, "manifest split to train on");
  enum_field(v, "precision", precision, training_precision_names(),
             "the forward passes' arithmetic: float32 (default), or bfloat16 (matrix products and convolutions under "
             "autocast, float32 islands for the losses, norms, softmax and sampling; parameters, gradients and the "
             "optimizer stay float32; fast only where the CPU has AVX512-BF16 or AMX; "
             "docs/performance.md §6)");
  v.check(epochs >= 1, "epochs", "must be at least 1");
  v.check(max_iters >= 0, "max_iters", "must be non-negative");
  v.check(epoch_length >= 0, "epoch_length", "must be non-negative");
  v.check(samples_per_step >= 1, "samples_per_step", "must be at least 1");
  v.check(checkpoint_interval >= 0, "checkpoint_interval", "must be non-negative");
  v.check(max_nonfinite_steps >= 0, "max_nonfinite_steps", "must be non-negative");
}

const std::vector<std::pair<const char*, SpeedSplit>>& speed_split_names() {
  static const std::vector<std::pair<const char*, SpeedSplit>> names = {{"threshold", SpeedSplit::Threshold},
                                                                        {"median", SpeedSplit::Median}};
  return names;
}

const std::vector<std::pair<const char*, RaySensor>>& ray_sensor_names() {
  static const std::vector<std::pair<const char*, RaySensor>> names = {
      {"auto", RaySensor::Auto}, {"waymo", RaySensor::Waymo}, {"nuscenes", RaySensor::Nuscenes},
      {"custom", RaySensor::Custom}};
  return names;
}

void RayIouConfig::visit(ConfigVisitor& v) {
  field(v, "enabled", enabled, "also score RayIoU@1/@2/@4 m (SparseOcc's protocol, docs/metrics.md); false = mIoU only");
  enum_field(v, "sensor", sensor, ray_sensor_names(),
             "where the query rays start and how high they reach: auto (by the label format) | waymo (top LiDAR at "
             "(1.43, 0, 2.184) m, pitches up to +2.4 deg) | nuscenes (LIDAR_TOP at (0.944, 0, 1.840) m, pitches up "
             "to 0.21 rad, SparseOcc's) | custom (sensor_offset, pitch_max_deg)");
  field(v, "sensor_offset", sensor_offset,
        "sensor 'custom': the ray origin in each frame's ego frame, metres (x forward, y left, z up)");
  field(v, "pitch_max_deg", pitch_max_deg,
        "sensor 'custom': SparseOcc's pitch series (-45 deg, then ever finer steps) is extended until it passes "
        "this many degrees above the horizon");
  field(v, "thresholds", thresholds,
        "a ray is a true positive when the classes of its first hits agree and their depths differ by less than "
        "this many metres; one RayIoU per threshold");
  field(v, "max_origins", max_origins,
        "at most this many ray origins per frame, evenly spaced over the scene's frames (SparseOcc: 8)");
  field(v, "origin_margin", origin_margin,
        "origins (the sensor at every frame of the scene, in the current ego frame) are kept when their |x| and "
        "|y| lie this many metres inside the grid (SparseOcc: 39 of 40 m)");
  field(v, "field_of_view_only", field_of_view_only,
        "keep only rays whose ground-truth hit lies in some camera's field of view (the labels' infov; every "
        "voxel for nuScenes): Waymo's five cameras do not see behind the car");
  v.check(pitch_max_deg > -45 && pitch_max_deg < 89, "pitch_max_deg", "must be in (-45, 89) degrees");
  v.check(!thresholds.empty(), "thresholds", "must list at least one depth threshold");
  for (size_t i = 0; i < thresholds.size(); ++i) {
    v.check(std::isfinite(thresholds[i]) && thresholds[i] > 0, "thresholds", "each must be a positive number of metres");
    v.check(i == 0 || thresholds[i] > thresholds[i - 1], "thresholds", "must increase (each names a column)");
  }
  for (double x : sensor_offset) v.check(std::isfinite(x), "sensor_offset", "must be three finite numbers of metres");
  v.check(max_origins >= 1, "max_origins", "must be at least 1");
  v.check(std::isfinite(origin_margin) && origin_margin >= 0, "origin_margin", "must be non-negative");
}

void EvalConfig::visit(ConfigVisitor& v) {
  field(v, "split", split, "manifest split to evaluate");
  enum_field(v, "speed_split", speed_split, speed_split_names(),
             "speed split: threshold (fast above fast_speed_threshold, the official script) | median (fast above "
             "the median scene speed of the split: two equal halves, as the paper describes)");
  field(v, "fast_speed_threshold", fast_speed_threshold,
        "speed split 'threshold': scenes faster than this many metres per frame (net start-to-end displacement "
        "/ frames) are 'fast' (spec 5.3)");
  field(v, "range_split", range_split,
        "range split: near/far boundary as a fraction of the grid's max |x| (Occ3D: 20 of 40 m)");
  field(v, "logit_adjustment", logit_adjustment,
        "decision of eval and infer: argmax over c of logit_c - tau * log(w_c), w the loss's class weights "
        "(fitted ones as the trainer fits them); 0 = plain argmax (the official code), 1 = undo the class "
        "weighting of the loss: the argmax of the posterior it skews (logit adjustment, Menon et al., ICLR 2021)");
  enum_field(v, "history", history, history_ablation_names(),
             "the history a temporal model sees in eval and infer: frames (the test-time protocol) | copies (every "
             "slot the current frame's BEV and pose: zero parallax) | shuffled (another scene's BEVs at the same "
             "frame positions, this scene's poses: right motion, wrong content) | none (each frame its method's "
             "first-frame rule); the ablations run on the same weights (docs/results.md, history reliance)");
  field(v, "ray_iou", ray_iou, "RayIoU: first-hit depth and class along LiDAR-like query rays");
  v.check(std::isfinite(logit_adjustment) && logit_adjustment >= 0 && logit_adjustment <= 10, "logit_adjustment",
          "must be in [0, 10]");
  v.check(fast_speed_threshold >= 0, "fast_speed_threshold", "must be non-negative");
  v.check(range_split > 0 && range_split < 1, "range_split", "must be in (0, 1)");
}

}  // namespace cvtocc
