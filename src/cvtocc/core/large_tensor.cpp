#include "cvtocc/core/large_tensor.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#if defined(__linux__)
#include <sys/mman.h>
#include <unistd.h>
#endif

#include <cstdint>

namespace cvtocc {

namespace {

constexpr int64_t kHugePage = int64_t{2} << 20;

}  // namespace

bool large_tensor_uses_own_mapping(int64_t bytes) {
#if defined(__linux__)
  return bytes >= kLargeTensorBytes;
#else
  (void)bytes;
  return false;
#endif
}

torch::Tensor zeros_large_cpu(at::IntArrayRef sizes, torch::ScalarType dtype) {
  int64_t numel = 1;
  for (const int64_t s : sizes) {
    TORCH_CHECK(s >= 0, "zeros_large_cpu: negative size in ", sizes);
    numel *= s;
  }
  const int64_t bytes = numel * static_cast<int64_t>(c10::elementSize(dtype));
  const auto options = torch::TensorOptions().dtype(dtype).device(torch::kCPU);
  if (!large_tensor_uses_own_mapping(bytes)) return torch::zeros(sizes, options);
#if defined(__linux__)
  // Over-map by one huge page so that the data can start on a 2 MiB boundary; the slack is unmapped.
  const size_t keep = static_cast<size_t>((bytes + kHugePage - 1) / kHugePage * kHugePage);
  const size_t length = keep + static_cast<size_t>(kHugePage);
  void* raw = mmap(nullptr, length, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  TORCH_CHECK(raw != MAP_FAILED, "zeros_large_cpu: cannot map ", bytes, " bytes");
  auto* base = static_cast<char*>(raw);
  const auto addr = reinterpret_cast<uintptr_t>(base);
  const size_t head = static_cast<size_t>((kHugePage - static_cast<int64_t>(addr % kHugePage)) % kHugePage);
  if (head > 0) munmap(base, head);
  char* data = base + head;
  const size_t used = length - head;
  if (used > keep) munmap(data + keep, used - keep);
  // Advice only: where the kernel has huge pages off, the mapping is ordinary memory.
  madvise(data, keep, MADV_HUGEPAGE);
  // Fresh anonymous memory reads as zero; writing a zero to each page faults it in now, in address order.
  const int64_t page = static_cast<int64_t>(sysconf(_SC_PAGESIZE));
  at::parallel_for(0, static_cast<int64_t>(keep) / page, 512, [&](int64_t a, int64_t b) {
    for (int64_t i = a; i < b; ++i) data[i * page] = 0;
  });
  return torch::from_blob(data, sizes, [keep](void* p) { munmap(p, keep); }, options);
#else
  return torch::zeros(sizes, options);
#endif
}

}  // namespace cvtocc
