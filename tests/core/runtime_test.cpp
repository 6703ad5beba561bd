#include "cvtocc/core/runtime.h"

#include <gtest/gtest.h>
#include <torch/version.h>

namespace cvtocc {
namespace {

TEST(Runtime, ThreadCount) {
  EXPECT_EQ(set_num_threads(1), 1);
  EXPECT_EQ(set_num_threads(0), hardware_threads());
}

// ATen's parallel_for is a header template that runs serially in code compiled without OpenMP (LibTorch's
// OpenMP backend): the custom kernels must really get the threads they are given.
TEST(Runtime, ParallelForRunsOnTheThreadsItIsGiven) {
  set_num_threads(2);
  EXPECT_EQ(parallel_for_threads(), 2);
  set_num_threads(1);
  EXPECT_EQ(parallel_for_threads(), 1);
  set_num_threads(0);
}

TEST(Runtime, BuildReportNamesWhatABugReportNeeds) {
  set_num_threads(1);
  const BuildInfo info = build_info();
  EXPECT_FALSE(info.version.empty());
  EXPECT_FALSE(info.commit.empty());
  EXPECT_EQ(info.torch_version, TORCH_VERSION);
  EXPECT_EQ(info.threads, 1);
  EXPECT_FALSE(info.blas.empty());
  const std::string report = build_report();
  for (const char* key : {"cvtocc ", "LibTorch: ", "CUDA available: ", "threads: 1 of", "BLAS: "}) {
    EXPECT_NE(report.find(key), std::string::npos) << key << "\n" << report;
  }
  set_num_threads(0);
}

}  // namespace
}  // namespace cvtocc
