// `--nproc N`: this machine's ranks started by cvtocc itself, the way torchrun starts them. Each rank is a child
// running the same command line with RANK, WORLD_SIZE, LOCAL_RANK, LOCAL_WORLD_SIZE, MASTER_ADDR=127.0.0.1 and
// a free MASTER_PORT set (and CVTOCC_LOCAL_LAUNCH=1, so that the child does not launch again). The children
// share the terminal. When one rank fails, the others get `grace` to fail on their own (they do at their next
// collective, saying so), then SIGTERM and SIGKILL; the launcher then throws one line naming each rank that
// failed and how, the first first ("rank 1 (pid 4242): killed by signal 9; then rank 0 (pid 4241): exit 1").
#pragma once

#include <chrono>
#include <string>
#include <vector>

namespace cvtocc {

/// A TCP port on 127.0.0.1 that was free a moment ago (bound and released).
int free_local_port();

/// Whether this process is a rank that a local launch started.
bool launched_locally();

/// Runs this executable (/proc/self/exe) with `argv` (argv[0] kept as given) as `nproc` ranks and waits for all of them. Returns when every
/// rank exited 0; otherwise throws an input Error as above.
/// `command` names the job in that line ("train").
void run_local_ranks(const std::vector<std::string>& argv, int nproc, const std::string& command,
                     std::chrono::milliseconds grace = std::chrono::seconds(20));

}  // namespace cvtocc
