#include "cvtocc/core/device.h"

#include <cctype>

#include <torch/cuda.h>
#include <torch/version.h>

#include "cvtocc/core/build_config.h"
#include "cvtocc/core/error.h"

namespace cvtocc {

DeviceAvailability device_availability() {
  DeviceAvailability a;
  a.cuda_build = std::string(CVTOCC_CUDA_BUILD_FLAG) == "ON";
  a.cuda_devices = a.cuda_build && torch::cuda::is_available() ? static_cast<int>(torch::cuda::device_count()) : 0;
  a.torch_version = TORCH_VERSION;
  return a;
}

namespace {

bool all_digits(const std::string& s) {
  if (s.empty() || s.size() > 4) return false;
  for (char c : s) {
    if (!std::isdigit(static_cast<unsigned char>(c))) return false;
  }
  return true;
}

}  // namespace

c10::Device resolve_device(const std::string& spec, const DeviceAvailability& available) {
  if (spec == "cpu") return c10::Device(c10::kCPU);
  if (spec == "auto") {
    return available.cuda_build && available.cuda_devices > 0 ? c10::Device(c10::kCUDA, 0) : c10::Device(c10::kCPU);
  }
  int index = 0;
  if (spec.rfind("cuda", 0) != 0 || (spec.size() > 4 && (spec[4] != ':' || !all_digits(spec.substr(5))))) {
    throw usage_error("--device ", spec, ": expected cpu, cuda, cuda:N or auto");
  }
  if (spec.size() > 4) index = std::stoi(spec.substr(5));
  if (!available.cuda_build) {
    throw usage_error("--device ", spec, ": this cvtocc is built against LibTorch ", available.torch_version,
                      " for the CPU only; build it against a LibTorch with CUDA (cmake -DCMAKE_PREFIX_PATH=<its "
                      "share/cmake>) or use --device cpu");
  }
  if (available.cuda_devices == 0) {
    throw usage_error("--device ", spec, ": this cvtocc has CUDA but sees no CUDA device (driver, "
                      "CUDA_VISIBLE_DEVICES?); use --device cpu");
  }
  if (index >= available.cuda_devices) {
    throw usage_error("--device ", spec, ": there ", available.cuda_devices == 1 ? "is" : "are", " only ",
                      available.cuda_devices, " CUDA device", available.cuda_devices == 1 ? "" : "s",
                      " (cuda:0", available.cuda_devices > 1 ? " .. cuda:" + std::to_string(available.cuda_devices - 1) : "",
                      ")");
  }
  return c10::Device(c10::kCUDA, static_cast<c10::DeviceIndex>(index));
}

c10::Device resolve_device(const std::string& spec) { return resolve_device(spec, device_availability()); }

std::string device_name(const c10::Device& device) {
  if (device.is_cuda()) return "cuda:" + std::to_string(device.has_index() ? device.index() : 0);
  return device.str();
}

void synchronize(const c10::Device& device) {
  if (device.is_cuda()) torch::cuda::synchronize(device.has_index() ? device.index() : -1);
}

}  // namespace cvtocc
