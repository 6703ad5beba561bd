#include "cvtocc/geometry/mat4.h"

#include <gtest/gtest.h>

#include "cvtocc/core/error.h"

namespace cvtocc {
namespace {

TEST(Mat4, ProductAndInverseLiterals) {
  const Mat4 a = Mat4::from_row_major({2, 0, 0, 1, 0, 4, 0, 2, 0, 0, 8, 3, 0, 0, 0, 1});
  const Mat4 inv = a.inverse();
  const Mat4 expected = Mat4::from_row_major({0.5, 0, 0, -0.5, 0, 0.25, 0, -0.5, 0, 0, 0.125, -0.375, 0, 0, 0, 1});
  EXPECT_LT(inv.max_abs_diff(expected), 1e-15);
  EXPECT_LT((a * inv).max_abs_diff(Mat4()), 1e-15);
  const Vec4 p = a.apply({1, 1, 1});
  EXPECT_DOUBLE_EQ(p.x, 3);
  EXPECT_DOUBLE_EQ(p.y, 6);
  EXPECT_DOUBLE_EQ(p.z, 11);
  EXPECT_DOUBLE_EQ(p.w, 1);
}

TEST(Mat4, GeneralInverseNeedsPivoting) {
  // A zero on the first diagonal entry forces a row swap.
  const Mat4 a = Mat4::from_row_major({0, 1, 0, 0, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1});
  EXPECT_LT(a.inverse().max_abs_diff(a), 1e-15);
}

TEST(Mat4, SingularMatrixIsAnError) {
  const Mat4 s = Mat4::from_row_major({1, 2, 3, 4, 2, 4, 6, 8, 0, 0, 1, 0, 0, 0, 0, 1});
  EXPECT_THROW(s.inverse(), Error);
}

TEST(Mat4, From3x3AndTensor) {
  const Mat4 k = Mat4::from_3x3({100, 0, 50, 0, 110, 40, 0, 0, 1});
  EXPECT_DOUBLE_EQ(k(0, 0), 100);
  EXPECT_DOUBLE_EQ(k(1, 2), 40);
  EXPECT_DOUBLE_EQ(k(3, 3), 1);
  EXPECT_DOUBLE_EQ(k(0, 3), 0);
  const auto t = k.to_tensor();
  EXPECT_EQ(t.scalar_type(), torch::kFloat64);
  EXPECT_DOUBLE_EQ(t[1][1].item<double>(), 110);
  EXPECT_EQ(Mat4::from_tensor(t).max_abs_diff(k), 0.0);
  const auto k3 = torch::tensor({100.0, 0.0, 50.0, 0.0, 110.0, 40.0, 0.0, 0.0, 1.0}).view({3, 3});
  EXPECT_EQ(Mat4::from_tensor(k3).max_abs_diff(k), 0.0);
}

}  // namespace
}  // namespace cvtocc
