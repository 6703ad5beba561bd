// The learning-rate schedule (spec §4): mmcv's CosineAnnealing with a linear warmup.
//   regular(e) = base · [r + (1 − r) · ½ (1 + cos(π · p))],  p = e / E (by epoch, official) or i / (E · n) (by iteration)
//   warmup:      lr(i) = regular · (1 − (1 − i / W)(1 − ratio))  for i < W
// with r = min_lr_ratio, E epochs of n iterations, i the 0-based global iteration.
#pragma once

#include <cstdint>

#include "cvtocc/config/run_config.h"

namespace cvtocc {

class LrSchedule {
 public:
  LrSchedule(const ScheduleConfig& cfg, double base_lr, int64_t epochs, int64_t iters_per_epoch);
  /// The learning rate of global iteration `iter` (0-based).
  double lr(int64_t iter) const;
  /// The regular (post-warmup) rate of `iter`.
  double regular_lr(int64_t iter) const;

 private:
  ScheduleConfig cfg_;
  double base_;
  int64_t epochs_, iters_per_epoch_;
};

}  // namespace cvtocc
