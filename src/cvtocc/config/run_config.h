// The options of the jobs that consume a whole experiment: training (spec §4) and evaluation (spec §5). They
// live here, below the train/ and eval/ layers that implement them, so that one configs/*.yaml file describes
// an experiment end to end.
#pragma once

#include <string>
#include <vector>

#include "cvtocc/core/config.h"

namespace cvtocc {

/// AdamW with parameter groups (spec §4).
struct OptimizerConfig {
  double lr = 4e-4;                 ///< base learning rate
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double weight_decay = 0.01;       ///< decoupled, on every parameter (no norm or bias exemption)
  double backbone_lr_mult = 0.1;    ///< parameters under img_backbone. use lr × this
  double grad_clip = 35.0;          ///< L2 max norm of all gradients; 0 = no clipping
  void visit(ConfigVisitor& v);
};

enum class ScheduleUnit { Epoch, Iteration };
const std::vector<std::pair<const char*, ScheduleUnit>>& schedule_unit_names();

/// Linear warmup then cosine annealing to a floor (mmcv CosineAnnealing with warmup, spec §4).
struct ScheduleConfig {
  ScheduleUnit by = ScheduleUnit::Epoch;  ///< epoch: the LR is set per epoch (official); iteration: per step
  int64_t warmup_iters = 100;             ///< linear warmup over the first iterations (0 = none)
  double warmup_ratio = 1.0 / 3.0;        ///< the warmup starts at this fraction of the regular LR
  double min_lr_ratio = 1e-3;             ///< the cosine floor as a fraction of the base LR
  void visit(ConfigVisitor& v);
};

struct TrainConfig {
  OptimizerConfig optimizer;
  ScheduleConfig schedule;
  int64_t epochs = 8;                ///< passes over the train split
  int64_t max_iters = 0;             ///< stop after this many steps in total (0 = all epochs); the schedule keeps its epoch length
  /// Steps per epoch: 0 = one per frame of the split (official); N = the first N positions of each epoch's
  /// shuffled order, so that epochs × N steps make a fixed budget over which the whole schedule runs.
  int64_t epoch_length = 0;
  int64_t checkpoint_interval = 0;   ///< also checkpoint every N steps (0 = only at epoch ends)
  int64_t max_nonfinite_steps = 10;  ///< skipped non-finite steps tolerated before the run stops
  std::string split = "train";       ///< the manifest split trained on
  void visit(ConfigVisitor& v);
};

/// How scenes are split into fast and slow (the paper's Table 3).
enum class SpeedSplit {
  Threshold,  ///< fast above eval.fast_speed_threshold (the official script: 1.0 m per frame)
  Median,     ///< fast above the median speed of the split's scenes ("two roughly equal parts", the paper)
};
const std::vector<std::pair<const char*, SpeedSplit>>& speed_split_names();

/// Evaluation (spec §5): the paper's Table 3 splits on top of the Occ3D confusion matrix.
struct EvalConfig {
  std::string split = "val";              ///< the manifest split evaluated
  SpeedSplit speed_split = SpeedSplit::Threshold;  ///< the rule that makes a scene "fast"
  double fast_speed_threshold = 1.0;      ///< m per frame (net start-to-end displacement / frames); > is "fast"
  double range_split = 0.5;               ///< near/far boundary as a fraction of the grid's max |x| (Occ3D: 20 of 40 m)
  /// The decision of eval and infer: argmax over c of logit_c − τ · log w_c, w the loss's class weights (fitted
  /// ones as the trainer fits them). 0: the plain argmax (the official code); 1: the argmax of the posterior
  /// that the class weighting of the loss skews (logit adjustment, Menon et al., ICLR 2021).
  double logit_adjustment = 0.0;
  void visit(ConfigVisitor& v);
};

}  // namespace cvtocc
