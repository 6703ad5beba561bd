// A cooperative stop on the signals a scheduler sends before it kills a job: SIGTERM (Slurm, Kubernetes,
// torchrun), SIGINT (Ctrl-C) and SIGUSR1 (Slurm's `--signal`). While a StopOnSignals is alive, the first of them
// only records that a stop was asked for: long work (training) polls stop_requested() at a safe point (the end of
// a step), writes what it needs to continue, and ends with a `stopped` Error (exit code kExitStopped). A second
// signal, a second or more after the first, ends the process at once, as if no handler were installed (one within
// the second is the same request delivered twice: a scheduler that signals every process of a job while a parent
// passes its own signal on).
#pragma once

#include <string>

namespace cvtocc {

/// The exit code of a command stopped by a signal after saving what it needs to continue (EX_TEMPFAIL of
/// sysexits.h: try again). `cvtocc train --resume` and `cvtocc experiment run` continue such a run exactly.
constexpr int kExitStopped = 75;

/// Installs the handlers for its lifetime (and restores the previous ones after, forgetting a request). Not
/// nestable.
class StopOnSignals {
 public:
  StopOnSignals();
  ~StopOnSignals();
  StopOnSignals(const StopOnSignals&) = delete;
  StopOnSignals& operator=(const StopOnSignals&) = delete;
};

/// The signal that asked for a stop (SIGTERM, SIGINT, SIGUSR1), 0 if none. Async-signal-safe.
int stop_requested();

/// "SIGTERM", "SIGINT", "SIGUSR1", or "signal N".
std::string signal_name(int signal);

/// Forgets a recorded request (tests; a runner that has handled one).
void clear_stop_request();

/// In a forked child before exec: the three signals back to their default action, so that one arriving in that
/// window is not recorded in the child's copy of the request and lost at exec. Async-signal-safe.
void reset_stop_handlers_in_child();

}  // namespace cvtocc
