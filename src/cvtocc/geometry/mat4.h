// Small fixed-size linear algebra in double: 3-vectors and general 4x4 matrices (projections such as
// ego2img are not rigid). Column-vector convention: y = M x; `a2b` maps a point from frame a to frame b,
// so b2c * a2b = a2c.
#pragma once

#include <array>
#include <ostream>
#include <string>

#include <torch/types.h>

namespace cvtocc {

struct Vec3 {
  double x = 0, y = 0, z = 0;
  Vec3 operator+(const Vec3& o) const { return {x + o.x, y + o.y, z + o.z}; }
  Vec3 operator-(const Vec3& o) const { return {x - o.x, y - o.y, z - o.z}; }
  Vec3 operator*(double s) const { return {x * s, y * s, z * s}; }
  double dot(const Vec3& o) const { return x * o.x + y * o.y + z * o.z; }
  double norm() const;
  bool operator==(const Vec3& o) const { return x == o.x && y == o.y && z == o.z; }
};
std::ostream& operator<<(std::ostream& out, const Vec3& v);

/// Homogeneous result of a 4x4 product: (x, y, z, w).
struct Vec4 {
  double x = 0, y = 0, z = 0, w = 1;
};

class Mat4 {
 public:
  /// Identity.
  Mat4();
  /// From 16 numbers in row-major order (the manifest's layout).
  static Mat4 from_row_major(const std::array<double, 16>& m);
  /// A 3x3 matrix (row-major) embedded top-left in the identity: the "viewpad" of an intrinsic matrix K.
  static Mat4 from_3x3(const std::array<double, 9>& m);
  /// From a (4, 4) or (3, 3) tensor of any floating dtype (3x3 is embedded as in from_3x3).
  static Mat4 from_tensor(const torch::Tensor& t);
  static Mat4 diagonal(double a, double b, double c, double d);

  double operator()(int r, int c) const { return m_[r * 4 + c]; }
  double& operator()(int r, int c) { return m_[r * 4 + c]; }
  const std::array<double, 16>& row_major() const { return m_; }

  Mat4 operator*(const Mat4& o) const;
  /// General inverse by Gauss-Jordan elimination with partial pivoting; throws an input Error if singular.
  Mat4 inverse() const;
  /// M (x, y, z, 1)^T.
  Vec4 apply(const Vec3& p) const;
  /// The affine part applied to a point (w dropped): for rigid and affine matrices.
  Vec3 apply_affine(const Vec3& p) const;

  /// (4, 4) float64 tensor.
  torch::Tensor to_tensor() const;
  /// Largest absolute elementwise difference.
  double max_abs_diff(const Mat4& o) const;
  std::string to_string() const;

 private:
  std::array<double, 16> m_;
};

}  // namespace cvtocc
