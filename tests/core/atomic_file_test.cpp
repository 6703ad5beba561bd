#include "cvtocc/core/atomic_file.h"

#include <fstream>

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

TEST(AtomicFile, ReadingAMissingFileNamesIt) {
  const auto dir = test::temp_dir();
  const std::string msg = test::error_message([&] { read_text_file(dir / "nope.json"); });
  EXPECT_NE(msg.find("nope.json: cannot open"), std::string::npos) << msg;
}

}  // namespace
}  // namespace cvtocc
