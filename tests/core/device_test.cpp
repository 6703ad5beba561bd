// --device resolved against a build and a machine (core/device.h): every case of both, without a GPU.
#include <gtest/gtest.h>

#include "cvtocc/core/device.h"
#include "cvtocc/core/error.h"

namespace cvtocc {
namespace {

DeviceAvailability cpu_build() { return {false, 0, "1.13.1"}; }
DeviceAvailability cuda_build(int devices) { return {true, devices, "2.11.0"}; }

std::string error_of(const std::string& spec, const DeviceAvailability& a) {
  try {
    resolve_device(spec, a);
  } catch (const Error& e) {
    EXPECT_EQ(e.exit_code(), 2) << spec;  // a usage error
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << e.what();
    return e.what();
  }
  ADD_FAILURE() << spec << " resolved";
  return "";
}

TEST(Device, CpuAndAutoOnACpuBuild) {
  EXPECT_EQ(resolve_device("cpu", cpu_build()), c10::Device(c10::kCPU));
  EXPECT_EQ(resolve_device("auto", cpu_build()), c10::Device(c10::kCPU));
  EXPECT_EQ(resolve_device("auto", cuda_build(0)), c10::Device(c10::kCPU));
  EXPECT_EQ(resolve_device("cpu", cuda_build(2)), c10::Device(c10::kCPU));
}

TEST(Device, CudaOnACudaBuildWithDevices) {
  EXPECT_EQ(resolve_device("cuda", cuda_build(1)), c10::Device(c10::kCUDA, 0));
  EXPECT_EQ(resolve_device("auto", cuda_build(2)), c10::Device(c10::kCUDA, 0));
  EXPECT_EQ(resolve_device("cuda:1", cuda_build(2)), c10::Device(c10::kCUDA, 1));
  EXPECT_EQ(device_name(resolve_device("cuda", cuda_build(1))), "cuda:0");
  EXPECT_EQ(device_name(c10::Device(c10::kCPU)), "cpu");
}

TEST(Device, CudaOnACpuBuildIsOneClearError) {
  for (const char* spec : {"cuda", "cuda:0", "cuda:3"}) {
    const auto msg = error_of(spec, cpu_build());
    EXPECT_EQ(msg.rfind(std::string("--device ") + spec + ": this cvtocc is built against LibTorch 1.13.1 for the CPU only", 0), 0u)
        << msg;
    EXPECT_NE(msg.find("--device cpu"), std::string::npos) << msg;
  }
}

TEST(Device, MissingOrOutOfRangeDevicesAndBadSpellings) {
  EXPECT_NE(error_of("cuda", cuda_build(0)).find("sees no CUDA device"), std::string::npos);
  EXPECT_NE(error_of("cuda:2", cuda_build(2)).find("there are only 2 CUDA devices (cuda:0 .. cuda:1)"), std::string::npos);
  EXPECT_NE(error_of("cuda:1", cuda_build(1)).find("there is only 1 CUDA device (cuda:0)"), std::string::npos);
  for (const char* spec : {"", "gpu", "CUDA", "cuda:", "cuda:-1", "cuda:x", "cuda0", "cpu:0", "cuda:99999"}) {
    EXPECT_NE(error_of(spec, cuda_build(1)).find("expected cpu, cuda, cuda:N or auto"), std::string::npos) << spec;
  }
}

TEST(Device, ThisBuildAndMachine) {
  const auto a = device_availability();
  EXPECT_FALSE(a.torch_version.empty());
  if (!a.cuda_build) EXPECT_EQ(a.cuda_devices, 0);
  EXPECT_EQ(resolve_device("auto"), a.cuda_devices > 0 ? c10::Device(c10::kCUDA, 0) : c10::Device(c10::kCPU));
  synchronize(c10::Device(c10::kCPU));  // a no-op on the CPU
}

}  // namespace
}  // namespace cvtocc
