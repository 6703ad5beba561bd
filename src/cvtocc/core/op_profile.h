// Per-op time of a stretch of LibTorch work: every ATen op and autograd node the calling thread runs between
// start() and stop(), with its calls, total time (children included) and self time (children excluded).
// Built on LibTorch's RecordFunction profiler (CPU mode, no shapes); ops on intra-op worker threads are
// counted inside the op that launched them.
#pragma once

#include <string>
#include <vector>

namespace cvtocc {

struct OpTime {
  std::string name;
  int64_t calls = 0;
  double total_seconds = 0;  ///< wall time inside the op, nested ops included
  double self_seconds = 0;   ///< without the ops it called
};

class OpProfiler {
 public:
  OpProfiler() = default;
  OpProfiler(const OpProfiler&) = delete;
  OpProfiler& operator=(const OpProfiler&) = delete;
  ~OpProfiler();

  /// `by_shape`: ops are told apart by their input shapes too ("aten::mm [64, 128] [128, 32]").
  void start(bool by_shape = false);
  /// Stops recording and returns the ops, largest self time first.
  std::vector<OpTime> stop();

 private:
  bool running_ = false;
  bool by_shape_ = false;
};

}  // namespace cvtocc
