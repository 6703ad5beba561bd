#include "cvtocc/core/large_tensor.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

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

}  // namespace
}  // namespace cvtocc
