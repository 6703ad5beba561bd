#include "cvtocc/distributed/local_launcher.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <csignal>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <utility>
#include <thread>

#include "cvtocc/core/error.h"
#include "cvtocc/core/stop_request.h"

extern char** environ;

namespace cvtocc {

int free_local_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  if (fd < 0) throw input_error("--nproc: cannot open a socket (", std::strerror(errno), ")");
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof addr;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) != 0 ||
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
    const int err = errno;
    ::close(fd);
    throw input_error("--nproc: cannot find a free port on 127.0.0.1 (", std::strerror(err), ")");
  }
  ::close(fd);
  return ntohs(addr.sin_port);
}

bool launched_locally() {
  const char* v = std::getenv("CVTOCC_LOCAL_LAUNCH");
  return v && std::string(v) == "1";
}

namespace {

std::string describe(int status) {
  if (WIFSIGNALED(status)) return "killed by signal " + std::to_string(WTERMSIG(status));
  return "exit " + std::to_string(WEXITSTATUS(status));
}

}  // namespace

void run_local_ranks(const std::vector<std::string>& argv, int nproc, const std::string& command,
                     std::chrono::milliseconds grace) {
  CVTOCC_INTERNAL_CHECK(!argv.empty() && nproc >= 1, "run_local_ranks: bad arguments");
  const int port = free_local_port();
  // The running executable itself: argv[0] may be a bare name found through PATH, which execve does not search.
  const std::string exe = std::filesystem::read_symlink("/proc/self/exe").string();
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  // Each child's environment: ours with the rank's variables replaced.
  const std::vector<std::string> names = {"RANK", "WORLD_SIZE", "LOCAL_RANK", "LOCAL_WORLD_SIZE", "MASTER_ADDR",
                                          "MASTER_PORT", "CVTOCC_LOCAL_LAUNCH"};
  std::vector<std::vector<std::string>> envs(nproc);
  std::vector<std::vector<char*>> envps(nproc);
  for (int r = 0; r < nproc; ++r) {
    for (char** e = environ; *e; ++e) {
      const std::string kv = *e;
      const auto eq = kv.find('=');
      const std::string key = kv.substr(0, eq);
      bool ours = false;
      for (const auto& n : names) ours = ours || key == n;
      if (!ours) envs[r].push_back(kv);
    }
    envs[r].push_back("RANK=" + std::to_string(r));
    envs[r].push_back("WORLD_SIZE=" + std::to_string(nproc));
    envs[r].push_back("LOCAL_RANK=" + std::to_string(r));
    envs[r].push_back("LOCAL_WORLD_SIZE=" + std::to_string(nproc));
    envs[r].push_back("MASTER_ADDR=127.0.0.1");
    envs[r].push_back("MASTER_PORT=" + std::to_string(port));
    envs[r].push_back("CVTOCC_LOCAL_LAUNCH=1");
    for (auto& s : envs[r]) envps[r].push_back(s.data());
    envps[r].push_back(nullptr);
  }
  if (const int stop = stop_requested()) {
    throw stopped_error(command, " --nproc ", nproc, ": stopped by ", signal_name(stop), " before the ranks started");
  }
  const pid_t parent = ::getpid();
  std::map<pid_t, int> rank_of;
  for (int r = 0; r < nproc; ++r) {
    const pid_t pid = ::fork();
    if (pid == 0) {
      ::prctl(PR_SET_PDEATHSIG, SIGTERM);  // a killed launcher leaves no rank behind
      reset_stop_handlers_in_child();      // a signal before exec is the launcher's to pass on
      if (::getppid() != parent) ::_exit(127);
      ::execve(exe.c_str(), args.data(), envps[r].data());
      ::_exit(127);
    }
    if (pid < 0) {
      const int err = errno;
      for (const auto& [p, rr] : rank_of) ::kill(p, SIGKILL);
      for (const auto& [p, rr] : rank_of) ::waitpid(p, nullptr, 0);
      throw input_error("--nproc: cannot start rank ", r, " (", std::strerror(err), ")");
    }
    rank_of[pid] = r;
  }
  // Wait for all. After the first failure the others get `grace` to fail on their own (a collective with the
  // dead rank fails at once, and they say why), then SIGTERM, then SIGKILL 5 s later.
  // A stop asked of the launcher (SIGTERM, SIGINT, SIGUSR1: core/stop_request.h) is passed on to every rank once;
  // the ranks agree on the step to stop after, rank 0 saves the checkpoint, and each exits with kExitStopped.
  std::vector<std::pair<int, std::string>> order;
  bool stopping = false, terminated = false, killed = false;
  int passed_on = 0, stopped_ranks = 0;
  auto stop_deadline = std::chrono::steady_clock::now();
  while (!rank_of.empty()) {
    int status = 0;
    const pid_t pid = ::waitpid(-1, &status, WNOHANG);
    if (pid < 0) {
      if (errno == EINTR) continue;
      break;
    }
    if (const int stop = stop_requested(); stop != 0 && passed_on == 0) {
      for (const auto& [p, r] : rank_of) ::kill(p, stop);
      passed_on = stop;
    }
    if (pid == 0 && !stopping) {  // nobody exited yet
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      continue;
    }
    if (pid == 0) {  // stopping, nobody exited yet
      const auto now = std::chrono::steady_clock::now();
      if (!terminated && now > stop_deadline) {
        for (const auto& [p, r] : rank_of) ::kill(p, SIGTERM);
        terminated = true;
      } else if (!killed && now > stop_deadline + std::chrono::seconds(5)) {
        for (const auto& [p, r] : rank_of) ::kill(p, SIGKILL);
        killed = true;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      continue;
    }
    const auto it = rank_of.find(pid);
    if (it == rank_of.end()) continue;
    const int r = it->second;
    rank_of.erase(it);
    const bool ok = WIFEXITED(status) && WEXITSTATUS(status) == 0;
    if (WIFEXITED(status) && WEXITSTATUS(status) == kExitStopped) {  // stopped on a signal, state saved
      ++stopped_ranks;
      continue;
    }
    if (!ok) {
      order.emplace_back(r, "rank " + std::to_string(r) + " (pid " + std::to_string(pid) + "): " + describe(status));
      if (!stopping) {
        stopping = true;
        stop_deadline = std::chrono::steady_clock::now() + grace;
      }
    }
  }
  if (order.empty() && stopped_ranks > 0) {
    throw stopped_error(command, " --nproc ", nproc, ": stopped by ", passed_on ? signal_name(passed_on) : "a signal",
                        " (", stopped_ranks, " of ", nproc, " ranks stopped after the same step; rank 0 saved the "
                        "checkpoint)");
  }
  if (!order.empty()) {
    std::string msg = command + " --nproc " + std::to_string(nproc) + ": " + order.front().second;
    for (size_t i = 1; i < order.size(); ++i) msg += "; then " + order[i].second;
    throw input_error(msg, terminated ? "; the other ranks were stopped" : "");
  }
}

}  // namespace cvtocc
