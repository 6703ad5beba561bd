#include "cvtocc/train/lr_schedule.h"

#include <cmath>

#include "cvtocc/core/error.h"

namespace cvtocc {

LrSchedule::LrSchedule(const ScheduleConfig& cfg, double base_lr, int64_t epochs, int64_t iters_per_epoch)
    : cfg_(cfg), base_(base_lr), epochs_(epochs), iters_per_epoch_(iters_per_epoch) {
  CVTOCC_CHECK(epochs >= 1 && iters_per_epoch >= 1, "LrSchedule: expected at least one epoch of one iteration, got ",
               epochs, " x ", iters_per_epoch);
}

double LrSchedule::regular_lr(int64_t iter) const {
  const double progress = cfg_.by == ScheduleUnit::Epoch
                              ? static_cast<double>(iter / iters_per_epoch_) / static_cast<double>(epochs_)
                              : static_cast<double>(iter) / static_cast<double>(epochs_ * iters_per_epoch_);
  const double r = cfg_.min_lr_ratio;
  return base_ * (r + (1 - r) * 0.5 * (1 + std::cos(M_PI * progress)));
}

double LrSchedule::lr(int64_t iter) const {
  const double regular = regular_lr(iter);
  if (iter >= cfg_.warmup_iters) return regular;
  const double k = (1 - static_cast<double>(iter) / static_cast<double>(cfg_.warmup_iters)) * (1 - cfg_.warmup_ratio);
  return regular * (1 - k);
}

}  // namespace cvtocc
