// Large zero-filled CPU tensors on transparent huge pages, faulted in up front.
//
// A multi-GiB output (the cost volume at paper scale is 2.4 GiB) costs one page fault per 4 KiB page the first
// time it is written; on a virtual machine that is ~10 us each, seconds in all, and far more when the faults
// come in a kernel's scattered write order. Memory mapped on a 2 MiB boundary and marked MADV_HUGEPAGE faults
// once per 2 MiB where the kernel allows it (Linux transparent_hugepage "madvise" or "always"), and touching the
// pages in address order on all threads before the kernel runs takes the faults at their cheapest. Elsewhere, or
// below the size threshold, this is torch::zeros.
#pragma once

#include <torch/types.h>

namespace cvtocc {

/// Bytes from which zeros_large_cpu maps its own huge-page memory.
constexpr int64_t kLargeTensorBytes = int64_t{64} << 20;

/// A zero-filled contiguous CPU tensor like torch::zeros(sizes, dtype); tensors of kLargeTensorBytes or more
/// live in their own 2 MiB-aligned mapping advised for huge pages, released when the tensor's storage is.
torch::Tensor zeros_large_cpu(at::IntArrayRef sizes, torch::ScalarType dtype);

/// True when zeros_large_cpu of that many bytes gets its own mapping on this build.
bool large_tensor_uses_own_mapping(int64_t bytes);

}  // namespace cvtocc
