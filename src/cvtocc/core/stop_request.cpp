#include "cvtocc/core/stop_request.h"

#include <signal.h>
#include <time.h>

#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstring>

#include "cvtocc/core/error.h"

namespace cvtocc {

namespace {

// Lock-free atomics: async-signal-safe, and visible across threads (a process-directed signal may run the
// handler on any thread, two at once on two threads).
std::atomic<int> g_signal{0};
std::atomic<long long> g_first_ms{0};  // CLOCK_MONOTONIC milliseconds of the first signal
static_assert(std::atomic<int>::is_always_lock_free && std::atomic<long long>::is_always_lock_free,
              "the stop request needs lock-free atomics to be async-signal-safe");
std::atomic<bool> g_installed{false};
constexpr int kSignals[] = {SIGTERM, SIGINT, SIGUSR1};
struct sigaction g_previous[3];

long long monotonic_ms() {
  struct timespec ts {};
  ::clock_gettime(CLOCK_MONOTONIC, &ts);  // async-signal-safe
  return static_cast<long long>(ts.tv_sec) * 1000 + ts.tv_nsec / 1000000;
}

extern "C" void on_stop_signal(int sig) {
  const int saved_errno = errno;
  int none = 0;
  if (g_signal.compare_exchange_strong(none, sig)) {
    g_first_ms.store(monotonic_ms());
    errno = saved_errno;
    return;
  }
  // A signal in the second after the first is the same request delivered twice (a scheduler that signals every
  // process of a job while the parent passes its own on), not a second request.
  const long long first = g_first_ms.load();
  if (first != 0 && monotonic_ms() - first >= 1000) {
    // The second signal: the default action now (terminate), so the process ends as if never handled.
    struct sigaction dfl {};
    dfl.sa_handler = SIG_DFL;
    sigemptyset(&dfl.sa_mask);
    ::sigaction(sig, &dfl, nullptr);
    ::raise(sig);
  }
  errno = saved_errno;
}

}  // namespace

StopOnSignals::StopOnSignals() {
  CVTOCC_INTERNAL_CHECK(!g_installed.exchange(true), "StopOnSignals is not nestable");
  g_signal = 0;
  g_first_ms = 0;
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  for (int s : kSignals) sigaddset(&sa.sa_mask, s);  // one handler at a time per thread
  // SA_RESTART: reads and writes in flight (a checkpoint, the loader's files) carry on; a parent that waits for a
  // child polls stop_requested() to pass the signal on.
  sa.sa_flags = SA_RESTART;
  for (size_t i = 0; i < 3; ++i) ::sigaction(kSignals[i], &sa, &g_previous[i]);
}

StopOnSignals::~StopOnSignals() {
  for (size_t i = 0; i < 3; ++i) ::sigaction(kSignals[i], &g_previous[i], nullptr);
  g_signal = 0;  // a request belongs to the scope that took it
  g_first_ms = 0;
  g_installed = false;
}

int stop_requested() { return g_signal.load(); }

void clear_stop_request() {
  g_signal = 0;
  g_first_ms = 0;
}

void reset_stop_handlers_in_child() {
  // Between fork and exec only async-signal-safe calls: sigaction is one.
  struct sigaction dfl {};
  dfl.sa_handler = SIG_DFL;
  sigemptyset(&dfl.sa_mask);
  for (int s : kSignals) ::sigaction(s, &dfl, nullptr);
}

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
