// Ray casting against a world snapshot: a uniform bird's-eye grid of primitive lists (2-D DDA along the ray)
// plus the ground plane z = 0 and the sky.
#pragma once

#include <array>
#include <vector>

#include "cvtocc/synth/world.h"

namespace cvtocc::synth {

struct RayHit {
  double t = -1;        ///< distance along the (unit) direction; -1 = sky
  int primitive = -1;   ///< index into the snapshot, -1 for ground or sky
  bool ground = false;
  Vec3 normal;          ///< world normal
  Vec3 local;           ///< object-frame hit point (primitives) or world point (ground)
};

class SceneIndex {
 public:
  /// `cell`: edge of a grid cell in metres.
  SceneIndex(std::vector<Primitive> primitives, double cell = 4.0);
  /// The nearest hit along o + t·d (d unit length) with t < t_max.
  RayHit trace(const Vec3& o, const Vec3& d, double t_max) const;
  const std::vector<Primitive>& primitives() const { return prims_; }

 private:
  void test_cell(int64_t cx, int64_t cy, const Vec3& o, const Vec3& d, double t_end, RayHit& best) const;
  std::vector<Primitive> prims_;
  std::vector<std::array<double, 3>> trig_;  ///< cos and sin of each primitive's yaw, its footprint radius
  std::vector<uint32_t> offsets_, items_;  // CSR: cell -> primitive indices
  double x0_ = 0, y0_ = 0, cell_ = 2.0;
  double z_top_ = 0;  ///< highest point of any primitive: rays above it can only meet the sky
  int64_t nx_ = 0, ny_ = 0;
};

}  // namespace cvtocc::synth
