#include "cvtocc/ops/op_dispatch.h"

#include <mutex>
#include <set>
#include <string>
#include <utility>

#include <spdlog/spdlog.h>

namespace cvtocc::ops {

const char* op_path_name(OpPath p) {
  switch (p) {
    case OpPath::CpuKernel: return "CPU kernel";
    case OpPath::CudaKernel: return "CUDA kernel";
    default: return "reference";
  }
}

OpPath select_op_path(const torch::Device& device, bool has_cuda_kernel) {
  if (device.is_cpu()) return OpPath::CpuKernel;
  if (device.is_cuda() && has_cuda_kernel) return OpPath::CudaKernel;
  return OpPath::Reference;
}

OpPath dispatch_op(const char* op, const torch::Device& device, bool has_cuda_kernel) {
  const OpPath path = select_op_path(device, has_cuda_kernel);
  if (path == OpPath::Reference) {
    static std::mutex mutex;
    static std::set<std::pair<std::string, int>> said;
    const std::lock_guard<std::mutex> lock(mutex);
    if (said.emplace(op, static_cast<int>(device.type())).second) {
      spdlog::warn("{}: no {} kernel in this build, running its reference (ATen operators) on {}", op,
                   c10::DeviceTypeName(device.type(), /*lower_case=*/true), device.str());
    }
  }
  return path;
}

}  // namespace cvtocc::ops
