#include "cvtocc/core/stop_request.h"

#include <signal.h>
#include <time.h>

#include <atomic>
#include <csignal>
#include <cstring>

#include "cvtocc/core/error.h"

namespace cvtocc {

namespace {

volatile std::sig_atomic_t g_signal = 0;
volatile std::sig_atomic_t g_first_second = 0;  // CLOCK_MONOTONIC seconds of the first signal
std::atomic<bool> g_installed{false};
constexpr int kSignals[] = {SIGTERM, SIGINT, SIGUSR1};
struct sigaction g_previous[3];

long monotonic_seconds() {
  struct timespec ts {};
  ::clock_gettime(CLOCK_MONOTONIC, &ts);  // async-signal-safe
  return static_cast<long>(ts.tv_sec);
}

extern "C" void on_stop_signal(int sig) {
  // A signal in the second after the first is the same request delivered twice (a scheduler that signals every
  // process of a job while the parent passes its own on), not a second request.
  if (g_signal != 0 && monotonic_seconds() - g_first_second >= 1) {
    // The second signal: the default action now (terminate), so the process ends as if never handled.
    struct sigaction dfl {};
    dfl.sa_handler = SIG_DFL;
    sigemptyset(&dfl.sa_mask);
    ::sigaction(sig, &dfl, nullptr);
    ::raise(sig);
    return;
  }
  if (g_signal != 0) return;
  g_first_second = static_cast<std::sig_atomic_t>(monotonic_seconds());
  g_signal = sig;
}

}  // namespace

StopOnSignals::StopOnSignals() {
  CVTOCC_INTERNAL_CHECK(!g_installed.exchange(true), "StopOnSignals is not nestable");
  g_signal = 0;
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  // SA_RESTART: reads and writes in flight (a checkpoint, the loader's files) carry on; a parent that waits for a
  // child polls stop_requested() to pass the signal on.
  sa.sa_flags = SA_RESTART;
  for (size_t i = 0; i < 3; ++i) ::sigaction(kSignals[i], &sa, &g_previous[i]);
}

StopOnSignals::~StopOnSignals() {
  for (size_t i = 0; i < 3; ++i) ::sigaction(kSignals[i], &g_previous[i], nullptr);
  g_signal = 0;  // a request belongs to the scope that took it
  g_installed = false;
}

int stop_requested() { return static_cast<int>(g_signal); }

void clear_stop_request() { g_signal = 0; }

std::string signal_name(int signal) {
  switch (signal) {
    case SIGTERM: return "SIGTERM";
    case SIGINT: return "SIGINT";
    case SIGUSR1: return "SIGUSR1";
    case SIGKILL: return "SIGKILL";
    case SIGHUP: return "SIGHUP";
    default: return "signal " + std::to_string(signal);
  }
}

}  // namespace cvtocc
