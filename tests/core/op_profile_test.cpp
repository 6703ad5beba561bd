#include "cvtocc/core/op_profile.h"

#include <algorithm>

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace cvtocc {
namespace {

const OpTime* find_op(const std::vector<OpTime>& ops, const std::string& prefix) {
  const auto it = std::find_if(ops.begin(), ops.end(), [&](const OpTime& o) { return o.name.rfind(prefix, 0) == 0; });
  return it == ops.end() ? nullptr : &*it;
}

TEST(OpProfiler, CountsCallsAndSplitsSelfFromNestedTime) {
  const auto a = torch::randn({64, 64}), b = torch::randn({64, 64});
  OpProfiler profiler;
  profiler.start();
  for (int i = 0; i < 3; ++i) (void)torch::matmul(a, b);
  const auto ops = profiler.stop();
  const OpTime* matmul = find_op(ops, "aten::matmul");
  const OpTime* mm = find_op(ops, "aten::mm");
  ASSERT_NE(matmul, nullptr);
  ASSERT_NE(mm, nullptr);
  EXPECT_EQ(matmul->calls, 3);
  EXPECT_EQ(mm->calls, 3);
  // matmul calls mm: its total holds mm's, its self time excludes it.
  EXPECT_GE(matmul->total_seconds, mm->total_seconds);
  EXPECT_LE(matmul->self_seconds, matmul->total_seconds - mm->total_seconds + 1e-9);
  for (const auto& o : ops) {
    EXPECT_GE(o.self_seconds, -1e-9) << o.name;
    EXPECT_LE(o.self_seconds, o.total_seconds + 1e-9) << o.name;
  }
  EXPECT_TRUE(std::is_sorted(ops.begin(), ops.end(),
                             [](const OpTime& x, const OpTime& y) { return x.self_seconds > y.self_seconds; }));
}

TEST(OpProfiler, ByShapeTellsCallsApartAndRecordsNothingOutsideStartStop) {
  (void)torch::mm(torch::randn({8, 8}), torch::randn({8, 8}));  // before start: not recorded
  OpProfiler profiler;
  profiler.start(/*by_shape=*/true);
  const auto x = torch::randn({4, 6}), y = torch::randn({6, 5}), z = torch::randn({5, 3});
  (void)torch::mm(x, y);
  (void)torch::mm(y, z);
  const auto ops = profiler.stop();
  EXPECT_NE(find_op(ops, "aten::mm [4, 6] [6, 5]"), nullptr);
  EXPECT_NE(find_op(ops, "aten::mm [6, 5] [5, 3]"), nullptr);
  EXPECT_EQ(find_op(ops, "aten::mm [8, 8] [8, 8]"), nullptr);
}

}  // namespace
}  // namespace cvtocc
