// Running a child process (the experiment runner runs `cvtocc train` and `cvtocc eval` as children, so that
// each run's peak memory is its own and a crash loses one run, not the grid).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace cvtocc {

struct ProcessResult {
  int exit_code = -1;        ///< the child's exit status; -1 when it was killed by a signal
  int signal = 0;            ///< the signal that killed it (0 if it exited)
  double wall_seconds = 0.0;
  double peak_rss_mib = 0.0; ///< the child's maximum resident set size
  bool ok() const { return exit_code == 0; }
  /// It stopped on a signal after saving its state (exit code kExitStopped, core/stop_request.h).
  bool stopped() const { return exit_code == 75; }  // kExitStopped
  /// "exit 1", "killed by signal 9", ...
  std::string describe() const;
};

/// Runs argv[0] (a path, not searched in PATH) with its arguments, stdout and stderr appended to `log` (created),
/// stdin from /dev/null, and waits for it. The child gets SIGTERM when the calling process dies (even by SIGKILL),
/// so a killed runner leaves no training behind; a stop asked of the calling process while it waits
/// (stop_requested(), under a StopOnSignals) is passed on to the child as the same signal, once. Throws an input
/// Error if it cannot be started.
ProcessResult run_process(const std::vector<std::string>& argv, const std::filesystem::path& log);

/// The path of the running executable (/proc/self/exe).
std::filesystem::path current_executable();

}  // namespace cvtocc
