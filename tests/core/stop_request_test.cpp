#include "cvtocc/core/stop_request.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <thread>

#include <gtest/gtest.h>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/subprocess.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

// The handler of `sig` now.
void (*handler_of(int sig))(int) {
  struct sigaction sa {};
  ::sigaction(sig, nullptr, &sa);
  return sa.sa_handler;
}

TEST(StopOnSignals, TheFirstSignalIsRecordedAndTheProcessGoesOn) {
  const auto before = handler_of(SIGTERM);
  {
    const StopOnSignals scope;
    EXPECT_EQ(stop_requested(), 0);
    ::raise(SIGTERM);
    EXPECT_EQ(stop_requested(), SIGTERM);
    ::raise(SIGINT);  // within the second: the same request delivered twice, not a second one
    EXPECT_EQ(stop_requested(), SIGTERM);
    clear_stop_request();
    EXPECT_EQ(stop_requested(), 0);
    ::raise(SIGUSR1);
    EXPECT_EQ(stop_requested(), SIGUSR1);
  }
  EXPECT_EQ(handler_of(SIGTERM), before);  // the previous handlers are back
  EXPECT_EQ(signal_name(SIGTERM), "SIGTERM");
  EXPECT_EQ(signal_name(SIGUSR1), "SIGUSR1");
}

// A second signal a second or more after the first ends the process as the signal's default action would.
TEST(StopOnSignals, ASecondSignalEndsTheProcessAtOnce) {
  const pid_t child = ::fork();
  if (child == 0) {
    const StopOnSignals scope;
    ::raise(SIGTERM);
    if (stop_requested() != SIGTERM) ::_exit(3);
    std::this_thread::sleep_for(std::chrono::milliseconds(1100));
    ::raise(SIGTERM);
    ::_exit(4);  // not reached
  }
  int status = 0;
  ASSERT_EQ(::waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFSIGNALED(status)) << "exit " << (WIFEXITED(status) ? WEXITSTATUS(status) : -1);
  EXPECT_EQ(WTERMSIG(status), SIGTERM);
}

// A stop asked of a parent that waits for a child reaches the child as the same signal: a child that saves its
// state on SIGTERM and exits with 75 is reported as stopped.
TEST(StopOnSignals, RunProcessPassesTheStopOnToTheChild) {
  const auto dir = test::temp_dir();
  const StopOnSignals scope;
  std::thread asker([] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    ::kill(::getpid(), SIGTERM);
  });
  const auto res = run_process({"/bin/sh", "-c", "trap 'echo saved; exit 75' TERM; while :; do sleep 0.05; done"},
                               dir / "child.log");
  asker.join();
  EXPECT_EQ(stop_requested(), SIGTERM);
  EXPECT_TRUE(res.stopped()) << res.describe();
  EXPECT_NE(read_text_file(dir / "child.log").find("saved"), std::string::npos);
}

}  // namespace
}  // namespace cvtocc
