#include "cvtocc/core/progress.h"

#include <atomic>

#include <unistd.h>

#include <cmath>

namespace cvtocc {

std::string format_duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "--:--";
  const auto total = static_cast<long long>(std::llround(seconds));
  const long long h = total / 3600, m = (total / 60) % 60, s = total % 60;
  char buf[32];
  if (h > 0) {
    std::snprintf(buf, sizeof buf, "%lld:%02lld:%02lld", h, m, s);
  } else {
    std::snprintf(buf, sizeof buf, "%02lld:%02lld", m, s);
  }
  return buf;
}

std::string format_rate(double items_per_second, const std::string& unit) {
  char buf[64];
  if (!std::isfinite(items_per_second) || items_per_second <= 0) {
    std::snprintf(buf, sizeof buf, "? %s/s", unit.c_str());
  } else if (items_per_second >= 1.0) {
    std::snprintf(buf, sizeof buf, "%.1f %s/s", items_per_second, unit.c_str());
  } else {
    std::snprintf(buf, sizeof buf, "%.1f s/%s", 1.0 / items_per_second, unit.c_str());
  }
  return buf;
}

ProgressBar::ProgressBar(std::string label, int64_t total, std::string unit, std::FILE* stream)
    : label_(std::move(label)),
      total_(total),
      unit_(std::move(unit)),
      stream_(stream ? stream : stderr),
      tty_(isatty(fileno(stream_)) != 0),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_) {}

ProgressBar::~ProgressBar() { finish(); }

namespace {
std::atomic<bool> g_bars_enabled{true};
}  // namespace

void ProgressBar::set_enabled(bool on) { g_bars_enabled = on; }

double ProgressBar::elapsed_seconds() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

std::string ProgressBar::status_line() const {
  const double elapsed = elapsed_seconds();
  const double rate = elapsed > 0 ? static_cast<double>(done_) / elapsed : 0.0;
  std::string line = label_ + " ";
  char buf[96];
  if (total_ > 0) {
    const double frac = std::min(1.0, static_cast<double>(done_) / static_cast<double>(total_));
    constexpr int kWidth = 24;
    const int filled = static_cast<int>(frac * kWidth);
    line += "[" + std::string(filled, '#') + std::string(kWidth - filled, '.') + "] ";
    std::snprintf(buf, sizeof buf, "%lld/%lld %3.0f%% ", static_cast<long long>(done_),
                  static_cast<long long>(total_), 100.0 * frac);
    line += buf;
    const double eta = rate > 0 ? static_cast<double>(total_ - done_) / rate : -1.0;
    line += format_rate(rate, unit_) + " elapsed " + format_duration(elapsed) + " ETA " + format_duration(eta);
  } else {
    std::snprintf(buf, sizeof buf, "%lld ", static_cast<long long>(done_));
    line += buf + format_rate(rate, unit_) + " elapsed " + format_duration(elapsed);
  }
  if (!postfix_.empty()) line += "  " + postfix_;
  return line;
}

void ProgressBar::advance(int64_t n) {
  done_ += n;
  draw(false);
}

void ProgressBar::draw(bool final) {
  if (!g_bars_enabled) return;
  const auto now = std::chrono::steady_clock::now();
  const double since_last = std::chrono::duration<double>(now - last_draw_).count();
  if (tty_) {
    if (!final && since_last < 0.1 && done_ != total_) return;
    std::fprintf(stream_, "\r\033[K%s", status_line().c_str());
    if (final) std::fputc('\n', stream_);
  } else {
    const int decile = total_ > 0 ? static_cast<int>(10 * done_ / total_) : -1;
    // Short loops print only their final line; long ones about every 10 % (at most one line a second).
    const bool due = final || since_last >= 30.0 || (total_ > 0 && decile > last_decile_ && since_last >= 1.0);
    if (!due) return;
    last_decile_ = decile;
    std::fprintf(stream_, "%s\n", status_line().c_str());
  }
  std::fflush(stream_);
  last_draw_ = now;
}

void ProgressBar::finish() {
  if (finished_) return;
  finished_ = true;
  // A non-tty log already shows the last decile line when the loop completed.
  if (tty_ || total_ <= 0 || done_ < total_ || last_decile_ < 10) draw(true);
}

}  // namespace cvtocc
