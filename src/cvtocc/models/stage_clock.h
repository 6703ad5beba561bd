// The per-stage wall clock of a forward pass (NetworkOutput::stage_seconds): reads the clock only when on, and
// waits for the device first so that a stage's time is its own.
#pragma once

#include <chrono>

#include "cvtocc/core/device.h"
#include "cvtocc/models/network_output.h"

namespace cvtocc {

class StageClock {
 public:
  StageClock(bool on, const c10::Device& device)
      : on_(on), device_(device), last_(on ? now() : std::chrono::steady_clock::time_point()) {}
  /// Seconds since the last lap (0 when off).
  double lap() {
    if (!on_) return 0.0;
    const auto t = now();
    const double s = std::chrono::duration<double>(t - last_).count();
    last_ = t;
    return s;
  }
  /// Records the stage `name` in `out`.
  void lap(NetworkOutput& out, const char* name) {
    if (on_) out.stage_seconds.emplace_back(name, lap());
  }

 private:
  std::chrono::steady_clock::time_point now() const {
    synchronize(device_);
    return std::chrono::steady_clock::now();
  }
  bool on_;
  c10::Device device_;
  std::chrono::steady_clock::time_point last_;
};

}  // namespace cvtocc
