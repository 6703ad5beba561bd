#include "cvtocc/geometry/rigid_transform.h"

#include <cmath>

#include <gtest/gtest.h>

#include "cvtocc/core/error.h"

namespace cvtocc {
namespace {

void expect_near(const Vec3& a, const Vec3& b, double tol = 1e-12) {
  EXPECT_NEAR(a.x, b.x, tol);
  EXPECT_NEAR(a.y, b.y, tol);
  EXPECT_NEAR(a.z, b.z, tol);
}

TEST(RigidTransform, QuaternionYaw90) {
  // 90 degrees about z: (w, x, y, z) = (cos 45°, 0, 0, sin 45°) maps x to y.
  const double h = std::sqrt(0.5);
  const auto t = RigidTransform::from_translation_quaternion({1, 2, 3}, {h, 0, 0, h});
  expect_near(t.apply({1, 0, 0}), {1, 3, 3});
  expect_near(t.apply({0, 1, 0}), {0, 2, 3});
  EXPECT_NEAR(t.yaw(), M_PI / 2, 1e-12);
  // Unnormalised quaternions are normalised.
  const auto t2 = RigidTransform::from_translation_quaternion({1, 2, 3}, {2 * h, 0, 0, 2 * h});
  expect_near(t2.apply({5, -1, 2}), t.apply({5, -1, 2}));
  EXPECT_THROW(RigidTransform::from_translation_quaternion({}, {0, 0, 0, 0}), Error);
}

TEST(RigidTransform, ComposeAndInverse) {
  const auto a = RigidTransform::from_yaw(0.3, {10, -2, 0.5});
  const auto b = RigidTransform::from_translation_quaternion({-1, 4, 2}, {0.9, 0.1, -0.2, 0.3});
  const Vec3 p{3, -7, 1.25};
  expect_near((a * b).apply(p), a.apply(b.apply(p)));
  const auto id = a * a.inverse();
  EXPECT_LT(id.matrix().max_abs_diff(Mat4()), 1e-14);
  EXPECT_LT((b.inverse() * b).matrix().max_abs_diff(Mat4()), 1e-14);
  // The rigid inverse equals the general 4x4 inverse.
  EXPECT_LT(b.inverse().matrix().max_abs_diff(b.matrix().inverse()), 1e-14);
}

TEST(RigidTransform, TranslationLiteral) {
  const auto t = RigidTransform::from_yaw(M_PI, {1, 0, 0});
  expect_near(t.apply({2, 1, 5}), {-1, -1, 5});
  expect_near(t.inverse().apply({-1, -1, 5}), {2, 1, 5});
}

TEST(RigidTransform, TensorApplyMatchesPointApply) {
  const auto t = RigidTransform::from_translation_quaternion({0.5, -3, 1}, {0.7, 0.2, 0.1, -0.4});
  const auto pts = torch::tensor({1.0, 2.0, 3.0, -4.0, 0.5, 9.0}, torch::kFloat64).view({2, 3});
  const auto out = t.apply(pts);
  ASSERT_EQ(out.sizes(), pts.sizes());
  for (int n = 0; n < 2; ++n) {
    const Vec3 q = t.apply(Vec3{pts[n][0].item<double>(), pts[n][1].item<double>(), pts[n][2].item<double>()});
    EXPECT_NEAR(out[n][0].item<double>(), q.x, 1e-12);
    EXPECT_NEAR(out[n][1].item<double>(), q.y, 1e-12);
    EXPECT_NEAR(out[n][2].item<double>(), q.z, 1e-12);
  }
  // Batched leading dimensions and float32 in, float32 out.
  const auto f = t.apply(torch::zeros({4, 5, 3}, torch::kFloat32));
  EXPECT_EQ(f.scalar_type(), torch::kFloat32);
  EXPECT_EQ(f.sizes(), (std::vector<int64_t>{4, 5, 3}));
  EXPECT_FLOAT_EQ(f[3][4][1].item<float>(), -3.0f);
}

TEST(RigidTransform, FromMatrixChecksRigidity) {
  const auto ok = RigidTransform::from_row_major({0, -1, 0, 1, 1, 0, 0, 2, 0, 0, 1, 3, 0, 0, 0, 1});
  expect_near(ok.apply({1, 0, 0}), {1, 3, 3});
  EXPECT_THROW(RigidTransform::from_row_major({2, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}), Error);
  EXPECT_THROW(RigidTransform::from_row_major({1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 1, 1}), Error);
  // A reflection (det -1) is not a rotation.
  EXPECT_THROW(RigidTransform::from_row_major({1, 0, 0, 0, 0, 1, 0, 0, 0, 0, -1, 0, 0, 0, 0, 1}), Error);
}

}  // namespace
}  // namespace cvtocc
