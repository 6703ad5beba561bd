#include "cvtocc/core/atomic_file.h"

#include <sys/wait.h>
#include <unistd.h>

#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "cvtocc/core/error.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

namespace fs = std::filesystem;

size_t count_files(const fs::path& dir) {
  size_t n = 0;
  for ([[maybe_unused]] const auto& e : fs::directory_iterator(dir)) ++n;
  return n;
}

TEST(AtomicFile, WritesAndReplaces) {
  const auto dir = test::temp_dir();
  const fs::path target = dir / "sub" / "report.md";
  write_text_atomically(target, "first\n");
  EXPECT_EQ(read_text_file(target), "first\n");
  write_text_atomically(target, "second\n");
  EXPECT_EQ(read_text_file(target), "second\n");
  EXPECT_EQ(count_files(dir / "sub"), 1u);
}

TEST(AtomicFile, FailedWriterLeavesTheOldFileAndNoTemporary) {
  const auto dir = test::temp_dir();
  const fs::path target = dir / "weights.safetensors";
  write_text_atomically(target, "old");
  EXPECT_THROW(write_atomically(target,
                                [](const fs::path& tmp) {
                                  std::ofstream(tmp) << "half";
                                  throw input_error("disk full");
                                }),
               Error);
  EXPECT_EQ(read_text_file(target), "old");
  EXPECT_EQ(count_files(dir), 1u);
}

// The pid of a process that has exited and been reaped: no process runs under it (until the pid is reused).
pid_t dead_pid() {
  const pid_t child = ::fork();
  if (child == 0) ::_exit(0);
  int status = 0;
  ::waitpid(child, &status, 0);
  return child;
}

// A kill during a write leaves a temporary; the next write of the same file removes it, and leaves the
// temporaries of live writers, other files' and other names alone.
TEST(AtomicFile, TheNextWriteRemovesTheTemporariesOfKilledWriters) {
  const auto dir = test::temp_dir();
  const std::string dead = std::to_string(dead_pid()), live = std::to_string(::getpid());
  const std::vector<std::string> names = {".latest.safetensors.tmp." + dead + ".3",
                                          ".latest.safetensors.tmp." + live + ".999", ".other.json.tmp." + dead + ".0",
                                          ".latest.safetensors.tmp.x1", "notes.txt"};
  for (const auto& name : names) {
    std::ofstream(dir / name) << "half";
  }
  write_text_atomically(dir / "latest.safetensors", "new");
  EXPECT_EQ(read_text_file(dir / "latest.safetensors"), "new");
  EXPECT_FALSE(fs::exists(dir / (".latest.safetensors.tmp." + dead + ".3")));
  EXPECT_TRUE(fs::exists(dir / (".latest.safetensors.tmp." + live + ".999")));
  EXPECT_TRUE(fs::exists(dir / (".other.json.tmp." + dead + ".0")));
  EXPECT_TRUE(fs::exists(dir / ".latest.safetensors.tmp.x1"));
  EXPECT_TRUE(fs::exists(dir / "notes.txt"));
  // Folders too (a killed synth's partial dataset), by an explicit call.
  fs::create_directories(dir / (".data.partial-" + dead) / "images");
  fs::create_directories(dir / (".data.partial-" + live));
  remove_stale_temporaries(dir, ".data.partial-");
  EXPECT_FALSE(fs::exists(dir / (".data.partial-" + dead)));
  EXPECT_TRUE(fs::exists(dir / (".data.partial-" + live)));
}

// Temporaries name their writer's host: a dead pid is only dead on its own machine, so another host's are kept
// (a folder shared between machines), this machine's removed, and a name without a host is this machine's.
TEST(AtomicFile, TheTemporariesOfOtherHostsAreKept) {
  const auto dir = test::temp_dir();
  const std::string dead = std::to_string(dead_pid());
  const std::string tag = writer_tag(), here = tag.substr(tag.find('@'));
  EXPECT_EQ(tag.substr(0, tag.find('@')), std::to_string(::getpid()));
  const std::vector<std::string> names = {".m.json.tmp." + dead + here + ".1", ".m.json.tmp." + dead + "@elsewhere.2",
                                          ".m.json.tmp." + dead + ".3"};
  for (const auto& name : names) std::ofstream(dir / name) << "half";
  write_text_atomically(dir / "m.json", "{}");
  EXPECT_FALSE(fs::exists(dir / names[0]));
  EXPECT_TRUE(fs::exists(dir / names[1]));
  EXPECT_FALSE(fs::exists(dir / names[2]));
}

TEST(StagedFolder, CommitMovesEveryFileIntoPlaceAndKeepsOthers) {
  const auto dir = test::temp_dir();
  const fs::path out = dir / "pred";
  fs::create_directories(out / "a");
  std::ofstream(out / "a" / "000.npz") << "old";
  std::ofstream(out / "keep.txt") << "keep";
  {
    StagedFolder staged(out);
    EXPECT_EQ(staged.path().parent_path(), out);  // inside the destination: the same file system
    EXPECT_EQ(staged.path().filename().string().rfind(".cvtocc-partial-", 0), 0u) << staged.path();
    fs::create_directories(staged.path() / "a");
    fs::create_directories(staged.path() / "b");
    write_text_atomically(staged.path() / "a" / "000.npz", "new");
    write_text_atomically(staged.path() / "b" / "001.npz", "b1");
    // Nothing is visible before the commit.
    EXPECT_EQ(read_text_file(out / "a" / "000.npz"), "old");
    EXPECT_FALSE(fs::exists(out / "b"));
    staged.commit();
    EXPECT_FALSE(fs::exists(staged.path()));
  }
  EXPECT_EQ(read_text_file(out / "a" / "000.npz"), "new");
  EXPECT_EQ(read_text_file(out / "b" / "001.npz"), "b1");
  EXPECT_EQ(read_text_file(out / "keep.txt"), "keep");
  EXPECT_EQ(count_files(out), 3u);  // a, b, keep.txt: no partial folder left
  // A trailing slash names the same folder.
  {
    StagedFolder staged(dir / "pred" / "");
    write_text_atomically(staged.path() / "c.txt", "c");
    staged.commit();
  }
  EXPECT_EQ(read_text_file(out / "c.txt"), "c");
  EXPECT_EQ(count_files(out), 4u);
}

TEST(StagedFolder, CommitReplacingKeepsOnlyTheStagedFiles) {
  const auto dir = test::temp_dir();
  const fs::path out = dir / "viewer";
  fs::create_directories(out / "images");
  std::ofstream(out / "images" / "old.png") << "old";
  std::ofstream(out / "data.js") << "old";
  StagedFolder staged(out);
  write_text_atomically(staged.path() / "data.js", "new");
  staged.commit(/*replace_existing=*/true);
  EXPECT_FALSE(fs::exists(out / "images"));
  EXPECT_EQ(read_text_file(out / "data.js"), "new");
  EXPECT_EQ(count_files(out), 1u);
}

TEST(StagedFolder, AFailureBeforeTheCommitLeavesNothingAndAKilledOneIsCleanedUp) {
  const auto dir = test::temp_dir();
  const fs::path out = dir / "pred";
  try {
    StagedFolder staged(out);
    write_text_atomically(staged.path() / "s" / "000.npz", "half");
    throw input_error("frame 1: broken image");
  } catch (const Error&) {
  }
  EXPECT_TRUE(fs::is_directory(out));
  EXPECT_EQ(count_files(out), 0u);  // created, and empty: nothing half-written
  // A killed writer's partial folder goes when the next writer of the same destination starts.
  const std::string dead = std::to_string(dead_pid());
  fs::create_directories(out / (".cvtocc-partial-" + dead) / "s");
  std::ofstream(out / (".cvtocc-partial-" + dead) / "s" / "000.npz") << "half";
  StagedFolder next(out);
  EXPECT_FALSE(fs::exists(out / (".cvtocc-partial-" + dead)));
  next.commit();
  EXPECT_EQ(count_files(out), 0u);
}

TEST(AtomicFile, ReadingAMissingFileNamesIt) {
  const auto dir = test::temp_dir();
  const std::string msg = test::error_message([&] { read_text_file(dir / "nope.json"); });
  EXPECT_NE(msg.find("nope.json: cannot open"), std::string::npos) << msg;
}

}  // namespace
}  // namespace cvtocc
