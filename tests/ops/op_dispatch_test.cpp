// The device dispatch of the custom ops (ops/op_dispatch.h): which path a device selects, and that taking the
// reference is said once per op and device type. The selection logic is tested, not a fake GPU.
#include <algorithm>
#include <sstream>

#include <gtest/gtest.h>
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>
#include <torch/torch.h>

#include "cvtocc/ops/op_dispatch.h"

namespace cvtocc::ops {
namespace {

TEST(OpDispatch, TheCpuTakesTheKernelEverythingElseWithoutOneTheReference) {
  EXPECT_EQ(select_op_path(torch::Device(torch::kCPU)), OpPath::CpuKernel);
  EXPECT_EQ(select_op_path(torch::Device(torch::kCPU), /*has_cuda_kernel=*/true), OpPath::CpuKernel);
  // Constructing a Device needs no GPU: these are the values a CUDA tensor would carry.
  EXPECT_EQ(select_op_path(torch::Device(torch::kCUDA, 0)), OpPath::Reference);
  EXPECT_EQ(select_op_path(torch::Device(torch::kCUDA, 1), /*has_cuda_kernel=*/true), OpPath::CudaKernel);
  EXPECT_EQ(select_op_path(torch::Device(torch::kMeta)), OpPath::Reference);
  EXPECT_EQ(select_op_path(torch::Device(torch::kXPU, 0), /*has_cuda_kernel=*/true), OpPath::Reference);
  EXPECT_STREQ(op_path_name(OpPath::Reference), "reference");
}

TEST(OpDispatch, TheReferenceIsAnnouncedOncePerOpAndDeviceType) {
  std::ostringstream log;
  auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(log);
  auto logger = std::make_shared<spdlog::logger>("dispatch-test", sink);
  const auto previous = spdlog::default_logger();
  spdlog::set_default_logger(logger);
  EXPECT_EQ(dispatch_op("test_op_a", torch::Device(torch::kCUDA, 0)), OpPath::Reference);
  EXPECT_EQ(dispatch_op("test_op_a", torch::Device(torch::kCUDA, 1)), OpPath::Reference);  // same type: silent
  EXPECT_EQ(dispatch_op("test_op_a", torch::Device(torch::kCPU)), OpPath::CpuKernel);     // the kernel: silent
  EXPECT_EQ(dispatch_op("test_op_b", torch::Device(torch::kCUDA, 0)), OpPath::Reference);  // another op: said
  spdlog::set_default_logger(previous);
  const std::string text = log.str();
  EXPECT_NE(text.find("test_op_a: no cuda kernel in this build, running its reference (ATen operators) on cuda:0"),
            std::string::npos) << text;
  EXPECT_NE(text.find("test_op_b: no cuda kernel"), std::string::npos) << text;
  EXPECT_EQ(text.find("cuda:1"), std::string::npos) << text;
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 2) << text;
}

}  // namespace
}  // namespace cvtocc::ops
