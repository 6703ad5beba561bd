// A progress bar for long loops (data generation, training, evaluation): count, rate and ETA on stderr.
// On a terminal it redraws one line; otherwise (CI logs, pipes) it prints a line about every 10 % or every
// 30 s, so logs stay short.
#pragma once

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <string>

namespace cvtocc {

/// "1:02:05" for 3725 s, "02:05" for 125 s; "--:--" for a negative or non-finite value.
std::string format_duration(double seconds);

/// "12.3 it/s", or "4.1 s/it" when a step takes longer than a second; `unit` replaces "it".
std::string format_rate(double items_per_second, const std::string& unit = "it");

class ProgressBar {
 public:
  /// Off: no bar of this process draws anything (the ranks other than 0 of a data-parallel job). Default on.
  static void set_enabled(bool on);
  /// total <= 0 means unknown (no percentage, no ETA). `stream` defaults to stderr.
  ProgressBar(std::string label, int64_t total, std::string unit = "it", std::FILE* stream = nullptr);
  ~ProgressBar();
  ProgressBar(const ProgressBar&) = delete;
  ProgressBar& operator=(const ProgressBar&) = delete;

  /// Advances by n items and redraws if due.
  void advance(int64_t n = 1);
  /// Text shown after the counters ("loss 0.731"); drawn with the next advance().
  void set_postfix(std::string text) { postfix_ = std::move(text); }
  /// Draws the final state and ends the line (also done by the destructor).
  void finish();

  int64_t done() const { return done_; }
  double elapsed_seconds() const;
  /// The one-line status text, without terminal control characters.
  std::string status_line() const;

 private:
  void draw(bool final);
  std::string label_;
  int64_t total_;
  std::string unit_;
  std::FILE* stream_;
  bool tty_;
  bool finished_ = false;
  int64_t done_ = 0;
  int last_decile_ = -1;
  std::string postfix_;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_;
};

}  // namespace cvtocc
