#include "cvtocc/core/large_tensor.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#if defined(__linux__)
#include <sys/mman.h>
#include <unistd.h>
#endif

#include <c10/core/Allocator.h>

#include <cstdint>
#include <cstring>
#include <deque>
#include <iterator>
#include <mutex>
#include <unordered_map>
#include <vector>

namespace cvtocc {

namespace {

constexpr int64_t kHugePage = int64_t{2} << 20;

#if defined(__linux__)
/// `bytes` rounded up to whole huge pages.
size_t huge_page_length(int64_t bytes) {
  return static_cast<size_t>((bytes + kHugePage - 1) / kHugePage * kHugePage);
}

/// An anonymous mapping of `keep` bytes (a multiple of kHugePage) starting on a 2 MiB boundary, advised for huge
/// pages, or nullptr when the system refuses it.
char* map_huge_aligned(size_t keep) {
  // Over-map by one huge page so that the data can start on a 2 MiB boundary; the slack is unmapped.
  const size_t length = keep + static_cast<size_t>(kHugePage);
  void* raw = mmap(nullptr, length, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
  if (raw == MAP_FAILED) return nullptr;
  auto* base = static_cast<char*>(raw);
  const auto addr = reinterpret_cast<uintptr_t>(base);
  const size_t head = static_cast<size_t>((kHugePage - static_cast<int64_t>(addr % kHugePage)) % kHugePage);
  if (head > 0) munmap(base, head);
  char* data = base + head;
  const size_t used = length - head;
  if (used > keep) munmap(data + keep, used - keep);
  // Advice only: where the kernel has huge pages off, the mapping is ordinary memory.
  madvise(data, keep, MADV_HUGEPAGE);
  return data;
}

/// The large-block allocator (see the header). One mutex guards the cache, the live blocks and the counters;
/// mapping, unmapping and the fallback allocator run outside it.
class LargeBlockAllocator final : public c10::Allocator {
 public:
  LargeBlockAllocator(c10::Allocator* fallback, LargeBlockAllocatorOptions options)
      : fallback_(fallback), options_(options) {}

  // LibTorch 1.x declares allocate const, 2.x (from 2.3) non-const: both are defined, so that either build
  // overrides its own and the other is a plain overload. No `override` for that reason (nor on copy_data, pure
  // virtual only in 2.x).
  c10::DataPtr allocate(size_t n) const { return const_cast<LargeBlockAllocator*>(this)->allocate_block(n); }
  c10::DataPtr allocate(size_t n) { return allocate_block(n); }
  void copy_data(void* dest, const void* src, std::size_t count) const { std::memcpy(dest, src, count); }
  c10::DeleterFnPtr raw_deleter() const { return &LargeBlockAllocator::raw_free; }

  c10::Allocator* fallback() const { return fallback_; }

  LargeBlockAllocatorStats stats() {
    std::lock_guard<std::mutex> lock(mutex_);
    return stats_;
  }

  void release_cache() {
    std::deque<Block> out;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      out.swap(cache_);
      stats_.cached_bytes = 0;
      stats_.unmaps += static_cast<int64_t>(out.size());
    }
    for (const Block& b : out) munmap(b.data, b.length);
  }

  /// Gives `ptr` back when it is one of this allocator's blocks; false otherwise.
  bool release_if_own(void* ptr) {
    size_t length = 0;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = live_.find(static_cast<char*>(ptr));
      if (it == live_.end()) return false;
      length = it->second;
      live_.erase(it);
    }
    give_back({static_cast<char*>(ptr), length});
    return true;
  }

 private:
  struct Block {
    char* data;
    size_t length;
  };

  /// The one deleter of every pointer this allocator hands out, its own blocks and the fallback's (raw_allocate
  /// may return either): a block it does not know is the fallback's.
  static void raw_free(void* ptr);

  c10::DataPtr allocate_block(size_t n) {
    if (static_cast<int64_t>(n) < options_.min_bytes) return fallback_->allocate(n);
    const size_t length = huge_page_length(static_cast<int64_t>(n));
    char* data = take_cached(length);
    const bool mapped = data == nullptr;
    if (mapped) {
      data = map_huge_aligned(length);
      if (data == nullptr) {  // the system refuses: give the cache's blocks of other sizes back and try once more
        release_cache();
        data = map_huge_aligned(length);
      }
      TORCH_CHECK(data != nullptr, "cvtocc large-block allocator: cannot map ", n, " bytes (out of memory?)");
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (mapped) ++stats_.maps;
      live_[data] = length;
      stats_.live_bytes += static_cast<int64_t>(length);
    }
    // The context is the data itself, so that LibTorch's raw_allocate / raw_deallocate work (some kernels use them).
    return {data, data, &LargeBlockAllocator::raw_free, c10::Device(c10::DeviceType::CPU)};
  }

  /// The most recently freed cached block of exactly `length` bytes, taken out of the cache, or nullptr.
  char* take_cached(size_t length) {
    std::lock_guard<std::mutex> lock(mutex_);
    for (auto b = cache_.rbegin(); b != cache_.rend(); ++b) {
      if (b->length != length) continue;
      char* data = b->data;
      cache_.erase(std::next(b).base());
      ++stats_.reuses;
      stats_.cached_bytes -= static_cast<int64_t>(length);
      return data;
    }
    return nullptr;
  }

  void give_back(Block block) {
    std::vector<Block> out;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      const auto length = static_cast<int64_t>(block.length);
      stats_.live_bytes -= length;
      if (length > options_.cache_bytes) {
        out.push_back(block);
      } else {
        while (stats_.cached_bytes + length > options_.cache_bytes) {  // oldest out first until the block fits
          out.push_back(cache_.front());
          stats_.cached_bytes -= static_cast<int64_t>(cache_.front().length);
          cache_.pop_front();
        }
        cache_.push_back(block);
        stats_.cached_bytes += length;
      }
      stats_.unmaps += static_cast<int64_t>(out.size());
    }
    for (const Block& b : out) munmap(b.data, b.length);
  }

  c10::Allocator* fallback_;
  const LargeBlockAllocatorOptions options_;
  std::mutex mutex_;
  std::unordered_map<char*, size_t> live_;  // blocks held by tensors, with their lengths
  std::deque<Block> cache_;                 // freed blocks kept for reuse, oldest first
  LargeBlockAllocatorStats stats_;
};

LargeBlockAllocator* g_large_block_allocator = nullptr;
std::mutex g_install_mutex;

void LargeBlockAllocator::raw_free(void* ptr) {
  if (ptr == nullptr) return;
  LargeBlockAllocator* self = g_large_block_allocator;
  if (self->release_if_own(ptr)) return;
  const auto fallback_free = self->fallback()->raw_deleter();
  TORCH_CHECK(fallback_free != nullptr, "cvtocc large-block allocator: the replaced CPU allocator has no raw deleter");
  fallback_free(ptr);
}
#endif

}  // namespace

bool install_large_block_allocator(const LargeBlockAllocatorOptions& options) {
#if defined(__linux__)
  TORCH_CHECK(options.min_bytes >= kHugePage && options.cache_bytes >= 0,
              "install_large_block_allocator: min_bytes must be at least 2 MiB and cache_bytes non-negative");
  std::lock_guard<std::mutex> lock(g_install_mutex);
  if (g_large_block_allocator != nullptr) return false;
  c10::Allocator* current = c10::GetAllocator(c10::DeviceType::CPU);
  // Pointers raw_allocate handed out may be the replaced allocator's: its raw deleter must exist to free them.
  if (current == nullptr || current->raw_deleter() == nullptr) return false;
  // Static lifetime, as LibTorch requires of an allocator: never deleted.
  auto* allocator = new LargeBlockAllocator(current, options);
  g_large_block_allocator = allocator;
  c10::SetAllocator(c10::DeviceType::CPU, allocator, /*priority=*/1);
  if (c10::GetAllocator(c10::DeviceType::CPU) != allocator) {  // an allocator of higher priority stays
    g_large_block_allocator = nullptr;
    return false;
  }
  return true;
#else
  (void)options;
  return false;
#endif
}

bool large_block_allocator_installed() {
#if defined(__linux__)
  std::lock_guard<std::mutex> lock(g_install_mutex);
  return g_large_block_allocator != nullptr;
#else
  return false;
#endif
}

LargeBlockAllocatorStats large_block_allocator_stats() {
#if defined(__linux__)
  LargeBlockAllocator* a = nullptr;
  {
    std::lock_guard<std::mutex> lock(g_install_mutex);
    a = g_large_block_allocator;
  }
  if (a != nullptr) return a->stats();
#endif
  return {};
}

void release_cached_large_blocks() {
#if defined(__linux__)
  LargeBlockAllocator* a = nullptr;
  {
    std::lock_guard<std::mutex> lock(g_install_mutex);
    a = g_large_block_allocator;
  }
  if (a != nullptr) a->release_cache();
#endif
}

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
  const size_t keep = huge_page_length(bytes);
  char* data = map_huge_aligned(keep);
  TORCH_CHECK(data != nullptr, "zeros_large_cpu: cannot map ", bytes, " bytes");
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
