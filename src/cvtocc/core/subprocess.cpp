#include "cvtocc/core/subprocess.h"

#include <fcntl.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <csignal>
#include <chrono>
#include <cstring>
#include <thread>

#include "cvtocc/core/error.h"
#include "cvtocc/core/stop_request.h"

extern char** environ;

namespace cvtocc {

std::string ProcessResult::describe() const {
  return signal != 0 ? "killed by signal " + std::to_string(signal) : "exit " + std::to_string(exit_code);
}

ProcessResult run_process(const std::vector<std::string>& argv, const std::filesystem::path& log) {
  CVTOCC_INTERNAL_CHECK(!argv.empty(), "run_process: empty argv");
  if (log.has_parent_path()) std::filesystem::create_directories(log.parent_path());
  // Everything the child needs is prepared before fork: between fork and exec only async-signal-safe calls.
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const int log_fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (log_fd < 0) throw input_error(log.string(), ": cannot open for writing (", std::strerror(errno), ")");
  const int null_fd = ::open("/dev/null", O_RDONLY | O_CLOEXEC);
  int exec_pipe[2] = {-1, -1};  // the child reports a failed exec through it; closed by a successful exec
  if (null_fd < 0 || ::pipe2(exec_pipe, O_CLOEXEC) != 0) {
    const int err = errno;
    ::close(log_fd);
    if (null_fd >= 0) ::close(null_fd);
    throw input_error(argv[0], ": cannot start (", std::strerror(err), ")");
  }
  const pid_t parent = ::getpid();
  const auto start = std::chrono::steady_clock::now();
  const pid_t pid = ::fork();
  if (pid == 0) {
    // The child dies with the runner, even when the runner is killed by SIGKILL (no orphaned trainings).
    ::prctl(PR_SET_PDEATHSIG, SIGTERM);
    reset_stop_handlers_in_child();
    if (::getppid() != parent) ::_exit(127);
    ::dup2(null_fd, STDIN_FILENO);
    ::dup2(log_fd, STDOUT_FILENO);
    ::dup2(log_fd, STDERR_FILENO);
    ::execve(args[0], args.data(), environ);
    const int err = errno;
    (void)!::write(exec_pipe[1], &err, sizeof err);
    ::_exit(127);
  }
  const int fork_errno = errno;
  ::close(log_fd);
  ::close(null_fd);
  ::close(exec_pipe[1]);
  if (pid < 0) {
    ::close(exec_pipe[0]);
    throw input_error(argv[0], ": cannot start (", std::strerror(fork_errno), ")");
  }
  int exec_errno = 0;
  ssize_t got = 0;
  while ((got = ::read(exec_pipe[0], &exec_errno, sizeof exec_errno)) < 0 && errno == EINTR) {
  }
  ::close(exec_pipe[0]);
  int status = 0;
  struct rusage usage {};
  // Polled, so that a stop asked of this process (core/stop_request.h) reaches the child as its own signal: the
  // child saves its state and ends; a second signal here ends this process, and the child with it.
  int passed_on = 0;
  for (;;) {
    const pid_t w = wait4(pid, &status, WNOHANG, &usage);
    if (w == pid) break;
    if (w < 0 && errno != EINTR) throw input_error(argv[0], ": wait failed (", std::strerror(errno), ")");
    const int stop = stop_requested();
    if (stop != 0 && passed_on == 0) {
      ::kill(pid, stop);
      passed_on = stop;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (got == static_cast<ssize_t>(sizeof exec_errno)) {
    throw input_error(argv[0], ": cannot start (", std::strerror(exec_errno), ")");
  }
  ProcessResult r;
  r.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  r.peak_rss_mib = static_cast<double>(usage.ru_maxrss) / 1024.0;  // KiB on Linux
  if (WIFEXITED(status)) {
    r.exit_code = WEXITSTATUS(status);
  } else if (WIFSIGNALED(status)) {
    r.signal = WTERMSIG(status);
  }
  return r;
}

std::filesystem::path current_executable() { return std::filesystem::read_symlink("/proc/self/exe"); }

}  // namespace cvtocc
