#include "cvtocc/core/large_tensor.h"

#include <c10/core/Allocator.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <thread>
#include <vector>

namespace cvtocc {
namespace {

TEST(LargeTensor, SmallTensorsAreOrdinaryZeros) {
  const auto t = zeros_large_cpu({3, 5}, torch::kFloat64);
  EXPECT_EQ(t.sizes(), at::IntArrayRef({3, 5}));
  EXPECT_EQ(t.scalar_type(), torch::kFloat64);
  EXPECT_TRUE(t.is_contiguous());
  EXPECT_EQ(t.abs().sum().item<double>(), 0.0);
  EXPECT_FALSE(large_tensor_uses_own_mapping(kLargeTensorBytes - 1));
}

TEST(LargeTensor, LargeTensorsAreZeroWritableAndReleased) {
  // An odd size above the threshold (not a whole number of huge pages), made and released several times.
  const std::vector<int64_t> sizes = {3, 7, (int64_t{1} << 20) + 13};
  for (int round = 0; round < 3; ++round) {
    auto t = zeros_large_cpu(sizes, torch::kFloat32);
    ASSERT_EQ(t.sizes(), at::IntArrayRef(sizes));
    EXPECT_TRUE(t.is_contiguous());
    EXPECT_EQ(t.count_nonzero().item<int64_t>(), 0);
    t.fill_(1.5f);
    t[2][6][sizes[2] - 1] = 4.0f;  // the very last element
    EXPECT_DOUBLE_EQ(t.sum(torch::kFloat64).item<double>(), 1.5 * static_cast<double>(t.numel()) + 2.5);
    // An ordinary tensor made from it outlives it.
    const auto copy = t.narrow(2, 0, 4).clone();
    t = torch::Tensor();
    EXPECT_EQ(copy.sum().item<float>(), 1.5f * 3 * 7 * 4);
  }
#if defined(__linux__)
  EXPECT_TRUE(large_tensor_uses_own_mapping(kLargeTensorBytes));
#endif
}

#if defined(__linux__)
// The large-block allocator, installed once in this test binary (every later tensor of the binary goes through
// it, which the other tests exercise too): 32 MiB and up, a cache of 160 MiB.
constexpr int64_t kMiB = int64_t{1} << 20;

void ensure_allocator() {
  static const bool installed = [] {
    LargeBlockAllocatorOptions o;
    o.min_bytes = 32 * kMiB;
    o.cache_bytes = 160 * kMiB;
    return install_large_block_allocator(o);
  }();
  ASSERT_TRUE(installed);
  ASSERT_TRUE(large_block_allocator_installed());
}

/// A float tensor of `mib` MiB (plus a few elements, so not whole huge pages).
torch::Tensor floats_of(int64_t mib) { return torch::empty({mib * kMiB / 4 + 3}, torch::kFloat32); }

int64_t count_equal(const torch::Tensor& t, float v) {
  const float* p = t.data_ptr<float>();
  int64_t n = 0;
  for (int64_t i = 0; i < t.numel(); ++i) n += p[i] == v ? 1 : 0;
  return n;
}

TEST(LargeBlockAllocator, InstallsOnce) {
  ASSERT_NO_FATAL_FAILURE(ensure_allocator());
  EXPECT_FALSE(install_large_block_allocator());
}

TEST(LargeBlockAllocator, ServesLargeTensorsAndReusesFreedBlocks) {
  ASSERT_NO_FATAL_FAILURE(ensure_allocator());
  release_cached_large_blocks();
  const auto before = large_block_allocator_stats();
  auto t = floats_of(40);
  const void* first = t.data_ptr();
  EXPECT_EQ(reinterpret_cast<uintptr_t>(first) % (2 * kMiB), 0u);  // on a huge-page boundary
  t.fill_(2.5f);
  t[t.numel() - 1] = 7.0f;
  EXPECT_EQ(count_equal(t, 2.5f), t.numel() - 1);  // read in place: no temporary tensor of that size
  EXPECT_EQ(t[t.numel() - 1].item<float>(), 7.0f);
  auto mid = large_block_allocator_stats();
  EXPECT_EQ(mid.maps, before.maps + 1);
  EXPECT_EQ(mid.live_bytes, before.live_bytes + 42 * kMiB);  // 40 MiB + 12 bytes, rounded to 2 MiB
  t = torch::Tensor();
  EXPECT_EQ(large_block_allocator_stats().cached_bytes, 42 * kMiB);
  // The same size again: the cached block, no new mapping.
  auto u = floats_of(40);
  EXPECT_EQ(u.data_ptr(), first);
  const auto after = large_block_allocator_stats();
  EXPECT_EQ(after.maps, before.maps + 1);
  EXPECT_EQ(after.reuses, before.reuses + 1);
  EXPECT_EQ(after.cached_bytes, 0);
  u.fill_(1.0f);
  EXPECT_EQ(count_equal(u, 1.0f), u.numel());
}

// LibTorch's raw interface (raw_allocate / raw_deallocate, used by some kernels) for large and small blocks.
TEST(LargeBlockAllocator, RawAllocateAndDeallocate) {
  ASSERT_NO_FATAL_FAILURE(ensure_allocator());
  release_cached_large_blocks();
  auto* a = c10::GetAllocator(c10::DeviceType::CPU);
  ASSERT_NE(a->raw_deleter(), nullptr);
  const auto before = large_block_allocator_stats();
  void* big = a->raw_allocate(40 * kMiB);
  void* small = a->raw_allocate(1000);
  static_cast<char*>(big)[40 * kMiB - 1] = 1;
  static_cast<char*>(small)[999] = 1;
  EXPECT_EQ(large_block_allocator_stats().live_bytes, before.live_bytes + 40 * kMiB);
  a->raw_deallocate(small);
  a->raw_deallocate(big);
  EXPECT_EQ(large_block_allocator_stats().live_bytes, before.live_bytes);
  EXPECT_EQ(large_block_allocator_stats().cached_bytes, 40 * kMiB);
}

TEST(LargeBlockAllocator, SmallTensorsAreNotItsOwn) {
  ASSERT_NO_FATAL_FAILURE(ensure_allocator());
  const auto before = large_block_allocator_stats();
  auto t = torch::ones({4 * kMiB / 4});
  EXPECT_EQ(t.sum().item<float>(), static_cast<float>(kMiB));
  const auto after = large_block_allocator_stats();
  EXPECT_EQ(after.maps, before.maps);
  EXPECT_EQ(after.live_bytes, before.live_bytes);
}

TEST(LargeBlockAllocator, CacheStaysWithinItsCapOldestOut) {
  ASSERT_NO_FATAL_FAILURE(ensure_allocator());
  release_cached_large_blocks();
  const auto before = large_block_allocator_stats();
  // Five blocks of different sizes (no reuse between them), 40 + 42 + 44 + 46 + 48 MiB freed in turn: the cap of
  // 160 MiB keeps the last three or fewer.
  for (int64_t mib : {39, 41, 43, 45, 47}) {
    auto t = floats_of(mib);
    t.zero_();
  }
  const auto after = large_block_allocator_stats();
  EXPECT_LE(after.cached_bytes, 160 * kMiB);
  EXPECT_EQ(after.cached_bytes, (44 + 46 + 48) * kMiB);
  EXPECT_EQ(after.unmaps, before.unmaps + 2);
  // A block larger than the whole cache is given back at once.
  { auto big = floats_of(200); }
  EXPECT_EQ(large_block_allocator_stats().unmaps, before.unmaps + 3);
  EXPECT_EQ(large_block_allocator_stats().cached_bytes, (44 + 46 + 48) * kMiB);
  release_cached_large_blocks();
  EXPECT_EQ(large_block_allocator_stats().cached_bytes, 0);
}

TEST(LargeBlockAllocator, ManyThreadsAllocateAndFree) {
  ASSERT_NO_FATAL_FAILURE(ensure_allocator());
  const auto before = large_block_allocator_stats();
  std::vector<std::thread> threads;
  std::vector<int> bad(4, 0);
  for (int i = 0; i < 4; ++i) {
    threads.emplace_back([i, &bad] {
      for (int r = 0; r < 10; ++r) {
        auto t = floats_of(33 + 2 * (r % 2));
        t.fill_(static_cast<float>(i));
        if (t[t.numel() - 1].item<float>() != static_cast<float>(i)) ++bad[static_cast<size_t>(i)];
      }
    });
  }
  for (auto& t : threads) t.join();
  for (int b : bad) EXPECT_EQ(b, 0);
  const auto after = large_block_allocator_stats();
  EXPECT_EQ(after.live_bytes, before.live_bytes);
  EXPECT_EQ((after.maps - before.maps) + (after.reuses - before.reuses), 40);  // every request served once
  EXPECT_LE(after.cached_bytes, 160 * kMiB);
}
#endif

}  // namespace
}  // namespace cvtocc
