#include "cvtocc/core/random.h"

#include <algorithm>

#include <gtest/gtest.h>

#include "cvtocc/core/prefetch.h"
#include "cvtocc/core/error.h"

namespace cvtocc {
namespace {

TEST(Rng, SameSeedSameStreamAndPortableValues) {
  Rng a(42), b(42), c(43);
  for (int i = 0; i < 100; ++i) {
    const uint64_t x = a.next_u64();
    EXPECT_EQ(x, b.next_u64());
    EXPECT_NE(x, c.next_u64());
  }
  // Literal first draws pin the algorithm (xoshiro256** seeded by SplitMix64) across platforms.
  Rng d(0);
  EXPECT_EQ(d.next_u64(), 11091344671253066420ULL);
  EXPECT_EQ(Rng::derive(1, 2, 3).next_u64(), Rng::derive(1, 2, 3).next_u64());
  EXPECT_NE(Rng::derive(1, 2, 3).next_u64(), Rng::derive(1, 2, 4).next_u64());
}

TEST(Rng, DistributionsAreUniformAndInRange) {
  Rng r(7);
  std::vector<int> counts(5, 0);
  double sum = 0, sq = 0;
  const int n = 50000;
  for (int i = 0; i < n; ++i) {
    const int64_t v = r.uniform_int(0, 4);
    ASSERT_GE(v, 0);
    ASSERT_LE(v, 4);
    ++counts[static_cast<size_t>(v)];
    const double u = r.uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    const double g = r.normal();
    sum += g;
    sq += g * g;
  }
  for (int c : counts) EXPECT_NEAR(c / static_cast<double>(n), 0.2, 0.01);
  EXPECT_NEAR(sum / n, 0.0, 0.02);
  EXPECT_NEAR(sq / n, 1.0, 0.03);
  std::vector<int> v{0, 1, 2, 3, 4, 5};
  r.shuffle(v);
  std::sort(v.begin(), v.end());
  EXPECT_EQ(v, (std::vector<int>{0, 1, 2, 3, 4, 5}));
}

TEST(Rng, StateRoundTrip) {
  Rng a(5);
  a.next_u64();
  Rng b(0);
  b.set_state(a.state());
  EXPECT_EQ(a.next_u64(), b.next_u64());
  EXPECT_THROW(b.set_state({1, 2}), Error);
}

TEST(OrderedPrefetcher, DeliversInOrderWithAnyWorkerCount) {
  for (int workers : {0, 1, 3}) {
    OrderedPrefetcher<int64_t> p(50, [](int64_t i) { return i * i; }, workers, 4);
    for (int64_t i = 0; i < 50; ++i) {
      auto v = p.next();
      ASSERT_TRUE(v.has_value());
      EXPECT_EQ(*v, i * i);
    }
    EXPECT_FALSE(p.next().has_value());
  }
}

TEST(OrderedPrefetcher, RethrowsTheItemsException) {
  OrderedPrefetcher<int> p(5, [](int64_t i) -> int {
    if (i == 2) throw input_error("frame 2 is broken");
    return static_cast<int>(i);
  }, 2, 2);
  EXPECT_EQ(*p.next(), 0);
  EXPECT_EQ(*p.next(), 1);
  EXPECT_THROW(p.next(), Error);
  EXPECT_EQ(*p.next(), 3);
}

TEST(OrderedPrefetcher, StopsEarlyWithoutHanging) {
  OrderedPrefetcher<int> p(1000, [](int64_t i) { return static_cast<int>(i); }, 2, 3);
  EXPECT_EQ(*p.next(), 0);
  // The destructor joins the workers although 999 items were never consumed.
}

}  // namespace
}  // namespace cvtocc
