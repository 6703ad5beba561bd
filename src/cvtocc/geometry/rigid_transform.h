// Rigid transforms (rotation + translation) in double. `a2b` maps points of frame a into frame b:
// p_b = R p_a + t. Poses in datasets are `ego2global` (the ego origin's place in the world) and
// `sensor2ego` (a camera's place on the vehicle).
#pragma once

#include <array>

#include <torch/types.h>

#include "cvtocc/geometry/mat4.h"

namespace cvtocc {

/// Unit quaternion in nuScenes' (w, x, y, z) order.
struct Quaternion {
  double w = 1, x = 0, y = 0, z = 0;
};

class RigidTransform {
 public:
  /// Identity.
  RigidTransform();
  /// R is row-major 3x3 and must be a rotation (checked with tolerance 1e-6).
  RigidTransform(const std::array<double, 9>& rotation, const Vec3& translation);

  /// nuScenes style: translation and a (w, x, y, z) quaternion (normalised here; a zero quaternion is an error).
  static RigidTransform from_translation_quaternion(const Vec3& translation, const Quaternion& q);
  /// From a 4x4 matrix; throws an input Error if it is not rigid within `tolerance` (the last row must be
  /// (0, 0, 0, 1) and the rotation orthonormal with determinant +1). The rotation is kept as given.
  static RigidTransform from_matrix(const Mat4& m, double tolerance = 1e-5);
  /// From 16 row-major numbers (the manifest's ego2global / sensor2ego).
  static RigidTransform from_row_major(const std::array<double, 16>& m, double tolerance = 1e-5);
  static RigidTransform translation(const Vec3& t);
  /// Rotation by `angle` radians about the z axis (yaw), then the translation.
  static RigidTransform from_yaw(double angle, const Vec3& t = {});

  /// (this ∘ other): first other, then this. b2c * a2b = a2c.
  RigidTransform operator*(const RigidTransform& other) const;
  /// Exact rigid inverse: (R^T, -R^T t).
  RigidTransform inverse() const;

  Vec3 apply(const Vec3& p) const;
  /// Points (..., 3) of any floating dtype; computed in float64 and returned in the input's dtype.
  torch::Tensor apply(const torch::Tensor& points) const;

  Mat4 matrix() const;
  torch::Tensor to_tensor() const { return matrix().to_tensor(); }
  const std::array<double, 9>& rotation() const { return r_; }
  const Vec3& translation() const { return t_; }
  /// Rotation angle about z of the x axis (atan2(R10, R00)).
  double yaw() const;

 private:
  std::array<double, 9> r_;
  Vec3 t_;
};

}  // namespace cvtocc
