#include "cvtocc/geometry/rigid_transform.h"

#include <cmath>

#include "cvtocc/core/error.h"

namespace cvtocc {

namespace {

void check_rotation(const std::array<double, 9>& r, double tol) {
  // R R^T = I and det R = +1.
  double worst = 0;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      double s = 0;
      for (int k = 0; k < 3; ++k) s += r[i * 3 + k] * r[j * 3 + k];
      worst = std::max(worst, std::abs(s - (i == j ? 1.0 : 0.0)));
    }
  }
  const double det = r[0] * (r[4] * r[8] - r[5] * r[7]) - r[1] * (r[3] * r[8] - r[5] * r[6]) +
                     r[2] * (r[3] * r[7] - r[4] * r[6]);
  if (worst > tol || std::abs(det - 1.0) > tol) {
    throw input_error("not a rotation matrix (|R R^T - I| = ", worst, ", det = ", det, ")");
  }
}

}  // namespace

RigidTransform::RigidTransform() : r_{1, 0, 0, 0, 1, 0, 0, 0, 1}, t_{} {}

RigidTransform::RigidTransform(const std::array<double, 9>& rotation, const Vec3& translation)
    : r_(rotation), t_(translation) {
  check_rotation(r_, 1e-6);
}

RigidTransform RigidTransform::from_translation_quaternion(const Vec3& t, const Quaternion& q) {
  const double n = std::sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
  if (!(n > 1e-12) || !std::isfinite(n)) throw input_error("quaternion (w, x, y, z) has zero or non-finite norm");
  const double w = q.w / n, x = q.x / n, y = q.y / n, z = q.z / n;
  const std::array<double, 9> r{1 - 2 * (y * y + z * z), 2 * (x * y - z * w),     2 * (x * z + y * w),
                                2 * (x * y + z * w),     1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                                2 * (x * z - y * w),     2 * (y * z + x * w),     1 - 2 * (x * x + y * y)};
  return RigidTransform(r, t);
}

RigidTransform RigidTransform::from_matrix(const Mat4& m, double tolerance) {
  for (int c = 0; c < 4; ++c) {
    const double expected = c == 3 ? 1.0 : 0.0;
    if (std::abs(m(3, c) - expected) > tolerance) {
      throw input_error("not a rigid transform: last row must be (0, 0, 0, 1), got ", m.to_string());
    }
  }
  std::array<double, 9> r{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r[i * 3 + j] = m(i, j);
  check_rotation(r, tolerance);
  RigidTransform out;
  out.r_ = r;
  out.t_ = {m(0, 3), m(1, 3), m(2, 3)};
  return out;
}

RigidTransform RigidTransform::from_row_major(const std::array<double, 16>& m, double tolerance) {
  return from_matrix(Mat4::from_row_major(m), tolerance);
}

RigidTransform RigidTransform::translation(const Vec3& t) {
  RigidTransform out;
  out.t_ = t;
  return out;
}

RigidTransform RigidTransform::from_yaw(double angle, const Vec3& t) {
  const double c = std::cos(angle), s = std::sin(angle);
  RigidTransform out;
  out.r_ = {c, -s, 0, s, c, 0, 0, 0, 1};
  out.t_ = t;
  return out;
}

RigidTransform RigidTransform::operator*(const RigidTransform& o) const {
  RigidTransform out;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      double s = 0;
      for (int k = 0; k < 3; ++k) s += r_[i * 3 + k] * o.r_[k * 3 + j];
      out.r_[i * 3 + j] = s;
    }
  }
  out.t_ = apply(o.t_);
  return out;
}

RigidTransform RigidTransform::inverse() const {
  RigidTransform out;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out.r_[i * 3 + j] = r_[j * 3 + i];
  const Vec3 rt = out.apply(t_);  // R^T t (out.t_ is still zero here)
  out.t_ = {-rt.x, -rt.y, -rt.z};
  return out;
}

Vec3 RigidTransform::apply(const Vec3& p) const {
  return {r_[0] * p.x + r_[1] * p.y + r_[2] * p.z + t_.x, r_[3] * p.x + r_[4] * p.y + r_[5] * p.z + t_.y,
          r_[6] * p.x + r_[7] * p.y + r_[8] * p.z + t_.z};
}

torch::Tensor RigidTransform::apply(const torch::Tensor& points) const {
  TORCH_CHECK(points.dim() >= 1 && points.size(-1) == 3, "RigidTransform::apply: expected points (..., 3), got ",
              points.sizes());
  TORCH_CHECK(points.is_floating_point(), "RigidTransform::apply: expected a floating tensor, got ",
              points.scalar_type());
  const auto opts = torch::TensorOptions().dtype(torch::kFloat64).device(points.device());
  const auto r = torch::from_blob(const_cast<double*>(r_.data()), {3, 3}, torch::kFloat64).to(opts);
  const auto t = torch::tensor({t_.x, t_.y, t_.z}, opts);
  // (..., 3) @ R^T + t
  return (torch::matmul(points.to(torch::kFloat64), r.t()) + t).to(points.scalar_type());
}

Mat4 RigidTransform::matrix() const {
  return Mat4::from_row_major({r_[0], r_[1], r_[2], t_.x, r_[3], r_[4], r_[5], t_.y, r_[6], r_[7], r_[8], t_.z, 0,
                               0, 0, 1});
}

double RigidTransform::yaw() const { return std::atan2(r_[3], r_[0]); }

}  // namespace cvtocc
