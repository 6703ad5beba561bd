#include "cvtocc/core/subprocess.h"

#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <csignal>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>

#include "cvtocc/core/atomic_file.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

namespace fs = std::filesystem;

TEST(RunProcess, ExitCodeOutputAndSignal) {
  const auto dir = test::temp_dir();
  const auto ok = run_process({"/bin/sh", "-c", "echo out; echo err 1>&2"}, dir / "logs" / "a.log");
  EXPECT_TRUE(ok.ok());
  EXPECT_EQ(read_text_file(dir / "logs" / "a.log"), "out\nerr\n");
  const auto failed = run_process({"/bin/sh", "-c", "exit 3"}, dir / "b.log");
  EXPECT_FALSE(failed.ok());
  EXPECT_EQ(failed.exit_code, 3);
  EXPECT_EQ(failed.describe(), "exit 3");
  const auto killed = run_process({"/bin/sh", "-c", "kill -9 $$"}, dir / "c.log");
  EXPECT_EQ(killed.signal, SIGKILL);
  EXPECT_EQ(killed.describe(), "killed by signal 9");
}

TEST(RunProcess, MissingProgramIsOneLineError) {
  const auto dir = test::temp_dir();
  const auto msg = test::error_message([&] { run_process({(dir / "no-such-program").string()}, dir / "x.log"); });
  EXPECT_NE(msg.find("no-such-program: cannot start (No such file or directory)"), std::string::npos) << msg;
  EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
}

bool process_alive(pid_t pid) { return ::kill(pid, 0) == 0; }

// A runner killed by SIGKILL (no handler can run) must not leave its child running.
TEST(RunProcess, ChildDiesWithItsParent) {
  const auto dir = test::temp_dir();
  const fs::path pid_file = dir / "child.pid";
  const pid_t runner = ::fork();
  ASSERT_GE(runner, 0);
  if (runner == 0) {
    run_process({"/bin/sh", "-c", "echo $$ > " + pid_file.string() + ".tmp && mv " + pid_file.string() +
                                      ".tmp " + pid_file.string() + " && exec sleep 60"},
                dir / "child.log");
    ::_exit(0);
  }
  pid_t child = 0;
  for (int i = 0; i < 500 && child == 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    std::ifstream in(pid_file);
    if (in) in >> child;
  }
  ASSERT_GT(child, 0) << "the child never started";
  ASSERT_TRUE(process_alive(child));
  ::kill(runner, SIGKILL);
  int status = 0;
  ::waitpid(runner, &status, 0);
  bool gone = false;  // the orphan is reparented and reaped by init once SIGTERM ends it
  for (int i = 0; i < 500 && !gone; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    std::ifstream stat("/proc/" + std::to_string(child) + "/stat");
    std::string line;
    gone = !stat || !std::getline(stat, line) || line.find(") Z ") != std::string::npos;
  }
  EXPECT_TRUE(gone) << "child " << child << " outlived its killed parent";
  if (!gone) ::kill(child, SIGKILL);
}

}  // namespace
}  // namespace cvtocc
