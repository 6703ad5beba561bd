// Large CPU tensors on transparent huge pages: zero-filled ones faulted in up front, and an allocator that gives
// every large CPU tensor such memory and keeps freed blocks for reuse.
//
// A multi-GiB output (the cost volume at paper scale is 2.4 GiB) costs one page fault per 4 KiB page the first
// time it is written; on a virtual machine that is ~10 us each, seconds in all, and far more when the faults
// come in a kernel's scattered write order. Memory mapped on a 2 MiB boundary and marked MADV_HUGEPAGE faults
// once per 2 MiB where the kernel allows it (Linux transparent_hugepage "madvise" or "always"), and touching the
// pages in address order on all threads before the kernel runs takes the faults at their cheapest. Elsewhere, or
// below the size threshold, this is torch::zeros.
//
// The allocator (install_large_block_allocator) replaces LibTorch's CPU allocator for blocks of at least
// `min_bytes` (default 32 MiB: glibc's largest mmap threshold, above which every malloc is a fresh mapping whose
// pages the kernel faults in and zeroes one by one, each time; at paper scale TemporalNet's 328 MB activations
// paid that on every layer). Such blocks are mapped 2 MiB-aligned with MADV_HUGEPAGE and, when freed, kept in a
// cache of at most `cache_bytes` (default 256 MiB; oldest out first) from which a request of the same rounded
// size is served without any fault. Smaller blocks go to the allocator it replaced. Memory contents are not
// touched: the same bits as before, only the cost of getting memory changes.
#pragma once

#include <cstdint>

#include <torch/types.h>

namespace cvtocc {

/// Bytes from which zeros_large_cpu maps its own huge-page memory.
constexpr int64_t kLargeTensorBytes = int64_t{64} << 20;

/// A zero-filled contiguous CPU tensor like torch::zeros(sizes, dtype); tensors of kLargeTensorBytes or more
/// live in their own 2 MiB-aligned mapping advised for huge pages, released when the tensor's storage is.
torch::Tensor zeros_large_cpu(at::IntArrayRef sizes, torch::ScalarType dtype);

/// True when zeros_large_cpu of that many bytes gets its own mapping on this build.
bool large_tensor_uses_own_mapping(int64_t bytes);

struct LargeBlockAllocatorOptions {
  int64_t min_bytes = int64_t{32} << 20;   ///< requests from this size on are the allocator's own
  int64_t cache_bytes = int64_t{256} << 20;  ///< freed blocks kept for reuse, at most this many bytes
};

/// Counters of the allocator since it was installed.
struct LargeBlockAllocatorStats {
  int64_t maps = 0;          ///< blocks mapped from the system
  int64_t reuses = 0;        ///< requests served from the cache
  int64_t unmaps = 0;        ///< blocks given back (evicted from the cache or too large for it)
  int64_t live_bytes = 0;    ///< bytes in blocks held by tensors now
  int64_t cached_bytes = 0;  ///< bytes in freed blocks kept for reuse
};

/// Makes the large-block allocator LibTorch's CPU allocator and returns true (Linux; elsewhere, when called
/// again, or when LibTorch keeps another allocator of higher priority, it does nothing and returns false). Call it before any large tensor exists; tensors allocated before keep their own
/// allocator's deleter. The options cannot change once installed.
bool install_large_block_allocator(const LargeBlockAllocatorOptions& options = {});

/// Whether the allocator is installed, its counters (all zero when not), and a way to give its cache back.
bool large_block_allocator_installed();
LargeBlockAllocatorStats large_block_allocator_stats();
void release_cached_large_blocks();

}  // namespace cvtocc
