#include "cvtocc/core/folder_lock.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <string>

#include <gtest/gtest.h>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

namespace fs = std::filesystem;

std::string error_of(const fs::path& folder, const std::string& command) {
  try {
    FolderLock lock(folder, command);
  } catch (const Error& e) {
    return e.what();
  }
  return {};
}

TEST(FolderLock, OneWriterAtATimeNamedByHostAndPid) {
  const auto dir = test::temp_dir();
  const fs::path out = dir / "run";
  {
    const FolderLock lock(out, "train");
    EXPECT_EQ(lock.path(), dir / ".run.cvtocc-lock");  // beside the folder, which need not exist
    const std::string holder = read_text_file(lock.path());
    EXPECT_NE(holder.find("host " + host_name()), std::string::npos) << holder;
    EXPECT_NE(holder.find("pid " + std::to_string(::getpid())), std::string::npos) << holder;
    EXPECT_NE(holder.find("train"), std::string::npos) << holder;
    // A second writer (here another open file of the same process) is refused in one line naming the holder.
    const std::string err = error_of(out, "eval");
    EXPECT_NE(err.find(out.string() + ": another process is writing this folder (host "), std::string::npos) << err;
    EXPECT_NE(err.find("pid " + std::to_string(::getpid())), std::string::npos) << err;
    EXPECT_EQ(err.find('\n'), std::string::npos);
    // Another spelling of the same folder is the same lock.
    EXPECT_EQ(FolderLock::lock_path(dir / "run" / ""), lock.path());
    EXPECT_EQ(FolderLock::lock_path(dir / "x" / ".." / "run"), lock.path());
    EXPECT_FALSE(error_of(out, "eval").empty());
  }
  EXPECT_FALSE(fs::exists(dir / ".run.cvtocc-lock"));  // released and removed
  EXPECT_TRUE(error_of(out, "eval").empty());
  EXPECT_FALSE(fs::exists(out));  // a lock creates nothing but itself
}

// A writer killed with its lock held leaves the file; the kernel has released the lock, so the next writer takes
// it over (with a warning naming the dead holder) and names itself.
TEST(FolderLock, TheLockOfAKilledWriterIsTakenOver) {
  const auto dir = test::temp_dir();
  const fs::path out = dir / "data";
  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t child = ::fork();
  if (child == 0) {
    ::close(ready[0]);
    try {
      FolderLock lock(out, "synth");
      (void)!::write(ready[1], "1", 1);
      for (;;) ::pause();
    } catch (...) {
      ::_exit(3);
    }
  }
  ::close(ready[1]);
  char c = 0;
  ASSERT_EQ(::read(ready[0], &c, 1), 1);
  ::close(ready[0]);
  const std::string refused = error_of(out, "synth");
  EXPECT_NE(refused.find("pid " + std::to_string(child) + ", synth"), std::string::npos) << refused;
  ::kill(child, SIGKILL);
  ::waitpid(child, nullptr, 0);
  ASSERT_TRUE(fs::exists(dir / ".data.cvtocc-lock"));  // left behind by the killed writer
  {
    const FolderLock lock(out, "synth");
    const std::string holder = read_text_file(lock.path());
    EXPECT_NE(holder.find("pid " + std::to_string(::getpid())), std::string::npos) << holder;
    EXPECT_EQ(holder.find("pid " + std::to_string(child)), std::string::npos) << holder;
  }
}

TEST(FolderLock, AnUnwritableParentIsOneLineNamingIt) {
  const auto dir = test::temp_dir();
  std::ofstream(dir / "file") << "x";
  const std::string err = error_of(dir / "file" / "out", "infer");
  EXPECT_NE(err.find((dir / "file").string()), std::string::npos) << err;
}

}  // namespace
}  // namespace cvtocc
