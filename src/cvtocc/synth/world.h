// The synthetic world: a street layout, static and moving objects as simple solids, and the ground map.
// Everything is in the scene's global frame (z up, ground at z = 0); objects carry an Occ3D-Waymo class.
#pragma once

#include <cstdint>
#include <vector>

#include "cvtocc/geometry/mat4.h"
#include "cvtocc/geometry/rigid_transform.h"

namespace cvtocc::synth {

/// Occ3D-Waymo training classes (spec §1.5).
enum WaymoClass : uint8_t {
  kGeneralObject = 0, kVehicle = 1, kPedestrian = 2, kSign = 3, kBicyclist = 4, kTrafficLight = 5, kPole = 6,
  kConstructionCone = 7, kBicycle = 8, kMotorcycle = 9, kBuilding = 10, kVegetation = 11, kTreeTrunk = 12,
  kRoad = 13, kWalkable = 14, kFree = 15,
};
inline constexpr int kNumClasses = 16;

enum class Material : uint8_t {
  Asphalt, Sidewalk, Grass, Facade, CarPaint, Bark, Foliage, Metal, SignFace, TrafficLight, Cone, Clothing, Plain,
};

enum class Shape : uint8_t {
  Box,        ///< oriented box: centre, half extents (local x, y, z), yaw about z
  Cylinder,   ///< vertical: centre = (x, y, z_bottom), half = (radius, radius, height)
  Ellipsoid,  ///< axis-aligned: centre, half = radii
};

struct Primitive {
  Shape shape = Shape::Box;
  uint8_t cls = kGeneralObject;
  Material material = Material::Plain;
  Vec3 centre;
  Vec3 half;
  double yaw = 0;
  Vec3 color{0.5, 0.5, 0.5};  ///< base albedo, linear RGB in [0, 1]
  uint32_t seed = 0;          ///< texture variation
  double texture_scale = 1.0;  ///< metres of the texture's pattern per metre of its default size (1: as designed)

  /// Radius of the footprint's bounding circle and the z range (for the acceleration grid and culling).
  double footprint_radius() const;
  double z_min() const;
  double z_max() const;
};

/// Ray-primitive intersection: the nearest t in (t_min, t_max) or a negative value; `normal` (world) and
/// `local` (object frame, for texturing) of the hit.
double intersect(const Primitive& p, const Vec3& origin, const Vec3& dir, double t_min, double t_max, Vec3& normal,
                 Vec3& local);
/// The same with cos(yaw), sin(yaw) and footprint_radius() precomputed (the renderer's hot path).
double intersect(const Primitive& p, double cos_yaw, double sin_yaw, double radius, const Vec3& origin,
                 const Vec3& dir, double t_min, double t_max, Vec3& normal, Vec3& local);

/// Whether a primitive overlaps the axis-aligned box [lo, hi] (exact for boxes, cylinders and spheres;
/// ellipsoids are tested in their normalised frame, conservative by at most the aspect ratio).
bool overlaps_aabb(const Primitive& p, const Vec3& lo, const Vec3& hi);
/// Whether a point lies inside a primitive.
bool contains(const Primitive& p, const Vec3& q);

/// A street centreline sampled every metre: position and heading by arc length.
struct Street {
  std::vector<double> x, y, heading;  ///< per sample; sample i is at arc length i (metres)
  double half_width = 7.0;            ///< carriageway half width (m)
  double sidewalk = 3.0;              ///< sidewalk width beyond the carriageway (m)
  double lane_width = 3.5;

  double length() const { return static_cast<double>(x.size() - 1); }
  /// Point at arc length s and lateral offset d (positive = left of the driving direction).
  Vec3 at(double s, double d) const;
  double heading_at(double s) const;
};

/// Ground classes and road markings, rasterised over the scene's extent.
class GroundMap {
 public:
  GroundMap() = default;
  /// Rasterises the streets over [x0, x1] x [y0, y1] at `cell` metres.
  GroundMap(const std::vector<Street>& streets, double x0, double y0, double x1, double y1, double cell,
            uint32_t seed);
  /// The ground class at (x, y): ROAD, WALKABLE or VEGETATION.
  uint8_t cls(double x, double y) const;
  /// Albedo of the ground at (x, y) (asphalt with lane markings, paving, grass).
  Vec3 albedo(double x, double y) const;

 private:
  struct Cell {
    float d = 1e9f;  ///< signed lateral offset to the nearest street (m)
    float s = 0;     ///< arc length on that street
    uint8_t street = 255;
  };
  const Cell* cell_at(double x, double y) const;
  std::vector<Cell> cells_;
  std::vector<double> half_width_, sidewalk_, lane_width_;
  double x0_ = 0, y0_ = 0, cell_ = 1;
  int64_t nx_ = 0, ny_ = 0;
  uint32_t seed_ = 0;
};

/// An object that moves along a street: parts in its own frame (x forward), a lateral offset and a speed.
struct Agent {
  std::vector<Primitive> parts;  ///< in the agent frame; centre.z measured from the ground
  int street = 0;
  double s0 = 0;        ///< arc length at t = 0
  double d = 0;         ///< lateral offset
  double speed = 0;     ///< m/s along the street (negative = against the arc length)
  bool reverse = false; ///< faces against the arc length
  /// The agent's pose at time t (seconds).
  RigidTransform pose(const std::vector<Street>& streets, double t) const;
};

/// The world of one scene.
struct World {
  std::vector<Street> streets;
  GroundMap ground;
  std::vector<Primitive> statics;
  std::vector<Agent> agents;
  Vec3 sun{0.4, 0.3, 0.87};   ///< unit vector towards the sun
  Vec3 sky_top{0.35, 0.55, 0.9}, sky_horizon{0.8, 0.85, 0.92};

  /// Every primitive at time t (statics, then the agents' parts placed by their poses).
  std::vector<Primitive> primitives_at(double t) const;
};

}  // namespace cvtocc::synth
