// Which implementation of a custom op runs for tensors on a device (issue 16): the direct kernel on the CPU, a
// CUDA kernel where the op has one (none in this build yet), otherwise the op's reference, built from ATen
// operators, which runs on any device. Taking the reference is said once per op and device type in the log
// (warn level): never a silent fallback, and never a copy to the host.
#pragma once

#include <torch/types.h>

namespace cvtocc::ops {

enum class OpPath { CpuKernel, CudaKernel, Reference };
const char* op_path_name(OpPath p);

/// The path for tensors on `device`: CpuKernel on the CPU, CudaKernel on CUDA when `has_cuda_kernel`,
/// Reference for anything else (CUDA without a kernel, MPS, XPU, meta, ...).
OpPath select_op_path(const torch::Device& device, bool has_cuda_kernel = false);

/// select_op_path, logging "<op>: no <device type> kernel, running its reference (ATen operators)" the first
/// time `op` takes the reference on a device type.
OpPath dispatch_op(const char* op, const torch::Device& device, bool has_cuda_kernel = false);

}  // namespace cvtocc::ops
