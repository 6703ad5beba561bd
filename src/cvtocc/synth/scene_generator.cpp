#include "cvtocc/synth/scene_generator.h"

#include <algorithm>
#include <cmath>

#include "cvtocc/core/random.h"

namespace cvtocc::synth {

namespace {

const Vec3 kPaint[] = {{0.7, 0.05, 0.05}, {0.05, 0.1, 0.45}, {0.85, 0.85, 0.85}, {0.08, 0.08, 0.08},
                       {0.5, 0.5, 0.52},  {0.1, 0.35, 0.15}, {0.75, 0.6, 0.1},  {0.35, 0.2, 0.1}};
const Vec3 kFacade[] = {{0.6, 0.35, 0.25}, {0.75, 0.7, 0.6}, {0.5, 0.5, 0.5}, {0.8, 0.75, 0.55},
                        {0.45, 0.3, 0.25}, {0.65, 0.65, 0.7}};

Primitive box(uint8_t cls, Material m, const Vec3& c, const Vec3& half, double yaw, const Vec3& color, uint32_t seed) {
  Primitive p;
  p.shape = Shape::Box;
  p.cls = cls;
  p.material = m;
  p.centre = c;
  p.half = half;
  p.yaw = yaw;
  p.color = color;
  p.seed = seed;
  return p;
}

Primitive cylinder(uint8_t cls, Material m, const Vec3& foot, double radius, double height, const Vec3& color,
                   uint32_t seed) {
  Primitive p;
  p.shape = Shape::Cylinder;
  p.cls = cls;
  p.material = m;
  p.centre = foot;
  p.half = {radius, radius, height};
  p.color = color;
  p.seed = seed;
  return p;
}

Primitive ellipsoid(uint8_t cls, Material m, const Vec3& c, const Vec3& radii, const Vec3& color, uint32_t seed) {
  Primitive p;
  p.shape = Shape::Ellipsoid;
  p.cls = cls;
  p.material = m;
  p.centre = c;
  p.half = radii;
  p.color = color;
  p.seed = seed;
  return p;
}

Street make_main_street(Rng& rng, double length) {
  Street st;
  double x = 0, y = 0, h = 0, s = 0;
  st.x.push_back(x);
  st.y.push_back(y);
  st.heading.push_back(h);
  while (s < length) {
    // Straight stretch, then (usually) a curve.
    const bool curve = s > 40 && rng.bernoulli(0.6);
    const double seg = curve ? rng.uniform(30, 70) : rng.uniform(40, 90);
    const double kappa = curve ? (rng.bernoulli(0.5) ? 1 : -1) / rng.uniform(70, 200) : 0.0;
    for (double u = 0; u < seg && s < length; u += 1.0, s += 1.0) {
      x += std::cos(h + 0.5 * kappa);
      y += std::sin(h + 0.5 * kappa);
      h += kappa;
      st.x.push_back(x);
      st.y.push_back(y);
      st.heading.push_back(h);
    }
  }
  return st;
}

Street make_cross_street(const Street& main, double s_cross, double half_length) {
  Street st;
  const Vec3 c = main.at(s_cross, 0);
  const double h = main.heading_at(s_cross) + M_PI / 2;
  for (double u = -half_length; u <= half_length; u += 1.0) {
    st.x.push_back(c.x + u * std::cos(h));
    st.y.push_back(c.y + u * std::sin(h));
    st.heading.push_back(h);
  }
  st.half_width = 6.0;
  return st;
}

struct Builder {
  World& w;
  Rng& rng;
  uint32_t seed_counter = 1;
  uint32_t seed() { return seed_counter++ * 2654435761u; }

  void vehicle_parts(std::vector<Primitive>& out, const Vec3& c, double yaw, bool truck) {
    const Vec3 paint = kPaint[rng.below(8)];
    const double len = truck ? rng.uniform(6, 8) : rng.uniform(4.2, 4.9), wid = truck ? 2.4 : rng.uniform(1.8, 2.0);
    const double body_h = truck ? 2.6 : rng.uniform(0.75, 0.9);
    const uint32_t s = seed();
    const double cy = std::cos(yaw), sy = std::sin(yaw);
    out.push_back(box(kVehicle, Material::CarPaint, {c.x, c.y, 0.3 + body_h / 2}, {len / 2, wid / 2, body_h / 2}, yaw,
                      paint, s));
    if (!truck) {
      const double off = -0.15 * len;
      out.push_back(box(kVehicle, Material::CarPaint, {c.x + off * cy, c.y + off * sy, 0.3 + body_h + 0.27},
                        {len * 0.28, wid / 2 - 0.08, 0.27}, yaw, paint, s + 1));
    }
  }
  void pedestrian_parts(std::vector<Primitive>& out, const Vec3& c, double yaw) {
    const Vec3 shirt = kPaint[rng.below(8)];
    const double h = rng.uniform(1.55, 1.9);
    out.push_back(box(kPedestrian, Material::Clothing, {c.x, c.y, h / 2}, {0.18, 0.25, h / 2}, yaw, shirt, seed()));
  }
  void cyclist_parts(std::vector<Primitive>& out, const Vec3& c, double yaw) {
    out.push_back(box(kBicyclist, Material::Plain, {c.x, c.y, 0.5}, {0.85, 0.15, 0.5}, yaw, {0.15, 0.15, 0.15}, seed()));
    out.push_back(box(kBicyclist, Material::Clothing, {c.x, c.y, 1.35}, {0.25, 0.22, 0.45}, yaw, kPaint[rng.below(8)], seed()));
  }
  void tree(const Vec3& foot) {
    const double h = rng.uniform(2.2, 3.2), r = rng.uniform(1.4, 2.6);
    w.statics.push_back(cylinder(kTreeTrunk, Material::Bark, foot, rng.uniform(0.15, 0.25), h + 0.4, {0.3, 0.2, 0.1}, seed()));
    w.statics.push_back(ellipsoid(kVegetation, Material::Foliage, {foot.x, foot.y, h + r * 0.8}, {r, r, r * 0.85},
                                  {0.15 + rng.uniform(0, 0.1), 0.4 + rng.uniform(0, 0.15), 0.1}, seed()));
  }
  void bush(const Vec3& c) {
    const double r = rng.uniform(0.5, 1.2);
    w.statics.push_back(ellipsoid(kVegetation, Material::Foliage, {c.x, c.y, r * 0.6}, {r * 1.3, r, r * 0.7},
                                  {0.2, 0.45, 0.12}, seed()));
  }
  void pole(const Vec3& foot, double yaw, bool sign, bool light) {
    const double h = light ? rng.uniform(5.0, 6.0) : rng.uniform(3.5, 5.5);
    w.statics.push_back(cylinder(kPole, Material::Metal, foot, 0.09, h, {0.45, 0.45, 0.47}, seed()));
    const double fx = -std::sin(yaw), fy = std::cos(yaw);  // towards the street
    if (sign) {
      const Vec3 colors[] = {{0.8, 0.1, 0.1}, {0.1, 0.25, 0.7}, {0.9, 0.8, 0.1}};
      w.statics.push_back(box(kSign, Material::SignFace, {foot.x + 0.12 * fx, foot.y + 0.12 * fy, rng.uniform(2.3, 2.9)},
                              {0.35, 0.03, 0.35}, yaw, colors[rng.below(3)], seed()));
    }
    if (light) {
      w.statics.push_back(box(kTrafficLight, Material::TrafficLight,
                              {foot.x + 0.9 * fx, foot.y + 0.9 * fy, h - 0.6}, {0.18, 0.15, 0.5}, yaw + M_PI / 2,
                              {0.1, 0.1, 0.1}, seed()));
    }
  }
};

// Where the scene happens along the main street: the ego's start, how far it travels, the street's length, the
// ego's lane offset, and the crossing street's position (drawn whether or not there is one).
struct Layout {
  double s_start = 70.0, travel = 0, length = 0, ego_d = 0, s_cross = 0;
  bool crossing = false;
};

// ---- ego speed plan: a speed per frame step, from the scene's profile.
void plan_ego_speeds(const SceneSpec& spec, Rng& rng, GeneratedScene& out) {
  double v = 0;
  switch (spec.profile) {
    case SpeedProfile::StopAndGo: v = rng.uniform(2.0, 4.0); break;
    case SpeedProfile::Urban: v = rng.uniform(5.0, 9.0); break;
    case SpeedProfile::Fast: v = rng.uniform(12.0, 16.0); break;
  }
  const double v0 = v;
  for (int k = 0; k + 1 < spec.frames; ++k) {
    const double phase = static_cast<double>(k) / std::max(spec.frames - 1, 1);
    double target = v0 * (1.0 + 0.1 * std::sin(2 * M_PI * phase));
    if (spec.profile == SpeedProfile::StopAndGo) target = phase < 0.3 ? v0 * (1 - phase / 0.3) : phase < 0.6 ? 0.0 : v0 * (phase - 0.6) / 0.4;
    out.speeds.push_back(std::max(0.0, target));
  }
}

// ---- streets: the main street long enough for the drive, and a crossing street in 60 % of the scenes.
Layout lay_out_streets(const SceneSpec& spec, Rng& rng, GeneratedScene& out) {
  World& w = out.world;
  Layout lay;
  const double dt = 1.0 / spec.fps;
  for (double s : out.speeds) lay.travel += s * dt;
  lay.length = lay.s_start + lay.travel + 110.0;
  w.streets.reserve(2);  // the main street's reference must stay valid when the crossing street is added
  w.streets.push_back(make_main_street(rng, lay.length));
  Street& main = w.streets[0];
  main.half_width = 7.0;
  main.sidewalk = rng.uniform(2.5, 4.0);
  lay.crossing = rng.bernoulli(0.6);
  lay.s_cross = lay.s_start + rng.uniform(15.0, std::max(20.0, lay.travel + 30.0));
  if (lay.crossing) w.streets.push_back(make_cross_street(main, lay.s_cross, 90.0));
  lay.ego_d = -main.lane_width / 2;
  return lay;
}

// ---- the ego: right-hand lane, frame poses from the planned speeds.
void drive_ego(const SceneSpec& spec, const Layout& lay, GeneratedScene& out) {
  const Street& main = out.world.streets[0];
  const double dt = 1.0 / spec.fps;
  double s = lay.s_start;
  for (int k = 0; k < spec.frames; ++k) {
    const Vec3 p = main.at(s, lay.ego_d);
    out.ego2world.push_back(RigidTransform::from_yaw(main.heading_at(s), {p.x, p.y, 0.0}));
    // The lane is offset from the centreline: on a curve of curvature kappa it is (1 - kappa d) times as long.
    const double kappa = std::remainder(main.heading_at(s + 0.5) - main.heading_at(s - 0.5), 2 * M_PI);
    if (k + 1 < spec.frames) s += out.speeds[static_cast<size_t>(k)] * dt / (1.0 - kappa * lay.ego_d);
  }
}

// ---- sun and sky.
void place_sun(Rng& rng, World& w) {
  const double sun_az = rng.uniform(0, 2 * M_PI), sun_el = rng.uniform(0.35, 1.1);
  w.sun = {std::cos(sun_el) * std::cos(sun_az), std::cos(sun_el) * std::sin(sun_az), std::sin(sun_el)};
}

bool near_crossing(const Layout& lay, const Street& main, double ss, double margin) {
  return lay.crossing && std::abs(ss - lay.s_cross) < 6.0 + main.sidewalk + margin;
}

// ---- along both sides of the main street: buildings with gaps (bushes in some), trees, poles with signs, parked
// vehicles at the curb, and sidewalk furniture.
void line_main_street(const SceneSpec& spec, const Layout& lay, Builder& b) {
  World& w = b.w;
  Rng& rng = b.rng;
  const Street& main = w.streets[0];
  const double curb = main.half_width, outer = main.half_width + main.sidewalk, length = lay.length;
  for (int side : {-1, 1}) {
    for (double ss = 0; ss < length;) {
      const double width = rng.uniform(8, 20), gap = rng.bernoulli(0.4) ? rng.uniform(2, 8) : 0.4;
      const double mid = ss + width / 2;
      if (!near_crossing(lay, main, mid, width / 2 + 2)) {
        const double setback = rng.uniform(0.3, 3.0), depth = rng.uniform(8, 14), height = rng.uniform(5, 22);
        const Vec3 c = main.at(mid, side * (outer + setback + depth / 2));
        w.statics.push_back(box(kBuilding, Material::Facade, {c.x, c.y, height / 2}, {width / 2, depth / 2, height / 2},
                                main.heading_at(mid), kFacade[rng.below(6)], b.seed()));
        if (gap > 3 && rng.bernoulli(0.7)) b.bush(main.at(ss + width + gap / 2, side * (outer + 1.5)));
      }
      ss += width + gap;
    }
    for (double ss = rng.uniform(0, 10); ss < length; ss += rng.uniform(8, 16)) {
      if (!near_crossing(lay, main, ss, 1) && rng.bernoulli(0.7)) b.tree(main.at(ss, side * (outer - 0.9)));
    }
    for (double ss = rng.uniform(0, 20); ss < length; ss += rng.uniform(20, 35)) {
      if (near_crossing(lay, main, ss, 1)) continue;
      b.pole(main.at(ss, side * (curb + 0.5)), main.heading_at(ss) + (side > 0 ? M_PI : 0.0), rng.bernoulli(0.6), false);
    }
    for (double ss = rng.uniform(0, 10); ss < length; ss += rng.uniform(6, 16)) {
      if (near_crossing(lay, main, ss, 4) || !rng.bernoulli(spec.parked_probability)) continue;
      b.vehicle_parts(w.statics, main.at(ss, side * (curb - 1.2)), main.heading_at(ss), rng.bernoulli(0.1));
    }
    // Generic objects, parked bicycles and motorcycles.
    for (double ss = rng.uniform(0, 15); ss < length; ss += rng.uniform(10, 25)) {
      if (near_crossing(lay, main, ss, 1)) continue;
      const Vec3 c = main.at(ss, side * (curb + rng.uniform(0.8, main.sidewalk - 0.5)));
      const double yaw = main.heading_at(ss);
      const uint64_t kind = rng.below(4);
      if (kind == 0) {
        w.statics.push_back(box(kBicycle, Material::Metal, {c.x, c.y, 0.5}, {0.85, 0.12, 0.5}, yaw, kPaint[rng.below(8)], b.seed()));
      } else if (kind == 1) {
        w.statics.push_back(box(kMotorcycle, Material::CarPaint, {c.x, c.y, 0.6}, {1.05, 0.35, 0.6}, yaw, kPaint[rng.below(8)], b.seed()));
      } else {
        const Vec3 half = kind == 2 ? Vec3{0.35, 0.35, 0.5} : Vec3{0.9, 0.3, 0.45};
        w.statics.push_back(box(kGeneralObject, Material::Plain, {c.x, c.y, half.z}, half, yaw, kPaint[rng.below(8)], b.seed()));
      }
    }
  }
}

// ---- the intersection: traffic lights on the corners (at a plain stretch of street without a crossing).
void place_traffic_lights(const Layout& lay, Builder& b) {
  const Street& main = b.w.streets[0];
  const double curb = main.half_width;
  const double s_lights = lay.crossing ? lay.s_cross : lay.s_start + b.rng.uniform(20, 40);
  for (int side : {-1, 1}) {
    for (int end : {-1, 1}) {
      const double ss = s_lights + end * (lay.crossing ? 6.0 + main.sidewalk + 1.0 : 1.5);
      b.pole(main.at(ss, side * (curb + 0.6)), main.heading_at(ss) + (side > 0 ? M_PI : 0.0), false, true);
    }
  }
}

// ---- buildings along the crossing street, away from the intersection.
void line_cross_street(const Layout& lay, Builder& b) {
  if (!lay.crossing) return;
  World& w = b.w;
  Rng& rng = b.rng;
  const Street& main = w.streets[0];
  const Street& cross = w.streets[1];
  for (int side : {-1, 1}) {
    for (double u = 0; u < cross.length(); u += rng.uniform(12, 22)) {
      const Vec3 c = cross.at(u, 0);
      const Vec3 m = main.at(lay.s_cross, 0);
      if (std::hypot(c.x - m.x, c.y - m.y) < main.half_width + main.sidewalk + 14) continue;
      const double width = rng.uniform(8, 16), height = rng.uniform(5, 18);
      const Vec3 bc = cross.at(u, side * (cross.half_width + cross.sidewalk + 6));
      w.statics.push_back(box(kBuilding, Material::Facade, {bc.x, bc.y, height / 2}, {width / 2, 5, height / 2},
                              cross.heading_at(u), kFacade[rng.below(6)], b.seed()));
    }
  }
}

// ---- a construction zone with cones near the ego's path.
void place_construction_zone(const Layout& lay, Builder& b) {
  const Street& main = b.w.streets[0];
  const double s0 = lay.s_start + b.rng.uniform(5, 25);
  const double d = main.half_width - 0.6;
  const int n = static_cast<int>(b.rng.uniform_int(4, 9));
  for (int i = 0; i < n; ++i) {
    b.w.statics.push_back(cylinder(kConstructionCone, Material::Cone, main.at(s0 + 2.0 * i, d), 0.2, 0.75,
                                   {0.95, 0.4, 0.05}, b.seed()));
  }
}

// ---- moving agents: cars in both directions (none right in front of the ego at the start), pedestrians on the
// sidewalks, cyclists at the right-hand curb.
void add_moving_agents(const Layout& lay, Builder& b) {
  World& w = b.w;
  Rng& rng = b.rng;
  const Street& main = w.streets[0];
  const double curb = main.half_width;
  const int cars = static_cast<int>(rng.uniform_int(4, 9));
  for (int i = 0; i < cars; ++i) {
    Agent a;
    const bool oncoming = rng.bernoulli(0.5);
    a.d = (oncoming ? 1 : -1) * main.lane_width * (rng.bernoulli(0.5) ? 0.5 : 1.5);
    a.reverse = oncoming;
    const double sp = rng.uniform(5, 14);
    a.speed = oncoming ? -sp : sp;
    a.s0 = lay.s_start + rng.uniform(-30, lay.travel + 60);
    if (!oncoming && std::abs(a.d - lay.ego_d) < 0.1 && std::abs(a.s0 - lay.s_start) < 15) a.s0 += 25;
    b.vehicle_parts(a.parts, {0, 0, 0}, 0.0, rng.bernoulli(0.15));
    w.agents.push_back(a);
  }
  const int peds = static_cast<int>(rng.uniform_int(5, 12));
  for (int i = 0; i < peds; ++i) {
    Agent a;
    const int side = rng.bernoulli(0.5) ? 1 : -1;
    a.d = side * (curb + rng.uniform(0.5, main.sidewalk - 0.4));
    a.reverse = rng.bernoulli(0.5);
    a.speed = (a.reverse ? -1 : 1) * rng.uniform(0.8, 1.6);
    a.s0 = lay.s_start + rng.uniform(-10, lay.travel + 40);
    b.pedestrian_parts(a.parts, {0, 0, 0}, 0.0);
    w.agents.push_back(a);
  }
  const int cyclists = static_cast<int>(rng.uniform_int(1, 3));
  for (int i = 0; i < cyclists; ++i) {
    Agent a;
    a.d = -(curb - 1.0);
    a.speed = rng.uniform(3.5, 6.0);
    a.s0 = lay.s_start + rng.uniform(0, lay.travel + 30);
    b.cyclist_parts(a.parts, {0, 0, 0}, 0.0);
    w.agents.push_back(a);
  }
}

// ---- the parallax world: floating objects on both sides of the main street (FloatingObjects).
void scatter_floating_objects(const SceneSpec& spec, const Layout& lay, Builder& b) {
  const FloatingObjects& f = spec.floating;
  const Street& main = b.w.streets[0];
  Rng& rng = b.rng;
  static const uint8_t kClasses[] = {kVehicle, kBuilding, kVegetation, kTreeTrunk, kConstructionCone, kGeneralObject};
  static const Vec3 kNeutral[] = {{0.55, 0.5, 0.42}, {0.3, 0.3, 0.33}, {0.62, 0.6, 0.58}, {0.42, 0.36, 0.3}};
  const auto log_uniform = [&](double lo, double hi) { return std::exp(rng.uniform(std::log(lo), std::log(hi))); };
  for (int side : {-1, 1}) {
    for (double ss = rng.uniform(0, f.spacing_max); ss < lay.length; ss += rng.uniform(f.spacing_min, f.spacing_max)) {
      const double d = side * rng.uniform(f.lateral_min, f.lateral_max);
      const double range = std::abs(d - lay.ego_d);  // lateral distance from the ego's lane
      const double base = log_uniform(f.alpha_min, f.alpha_max) * range;
      const Vec3 half{std::clamp(base * rng.uniform(0.6, 1.6), 0.1, f.max_half_xy),
                      std::clamp(base * rng.uniform(0.6, 1.6), 0.1, f.max_half_xy),
                      std::clamp(base * rng.uniform(0.6, 1.6), 0.1, std::min(f.max_half_z, (f.high - f.low) / 2))};
      const double bottom = rng.uniform(f.low, f.high - 2 * half.z);
      const uint8_t cls = kClasses[rng.below(6)];
      const double yaw = rng.uniform(0, 2 * M_PI);
      const double texture = range * f.texture_per_metre * log_uniform(0.7, 1.4);
      const Vec3 at = main.at(ss, d);
      const Vec3 centre{at.x, at.y, bottom + half.z}, foot{at.x, at.y, bottom};
      Primitive p;
      switch (cls) {
        case kVehicle: p = box(cls, Material::Metal, centre, half, yaw, kPaint[rng.below(8)], b.seed()); break;
        case kBuilding: p = box(cls, Material::Facade, centre, half, yaw, kFacade[rng.below(6)], b.seed()); break;
        case kVegetation:
          p = ellipsoid(cls, Material::Foliage, centre, half, {0.15 + rng.uniform(0, 0.1), 0.4 + rng.uniform(0, 0.15), 0.1},
                        b.seed());
          break;
        case kTreeTrunk:
          p = cylinder(cls, Material::Bark, foot, std::min(half.x, half.y), 2 * half.z, {0.3, 0.2, 0.1}, b.seed());
          break;
        case kConstructionCone:
          p = cylinder(cls, Material::Cone, foot, std::min(half.x, half.y), 2 * half.z, {0.95, 0.4, 0.05}, b.seed());
          break;
        default: p = box(cls, Material::Plain, centre, half, yaw, kNeutral[rng.below(4)], b.seed()); break;
      }
      p.texture_scale = texture;
      b.w.statics.push_back(p);
    }
  }
}

// ---- the ground map over every street, with a 60 m margin.
void lay_ground(Rng& rng, World& w) {
  double x0 = 1e9, y0 = 1e9, x1 = -1e9, y1 = -1e9;
  for (const auto& st : w.streets) {
    for (size_t i = 0; i < st.x.size(); ++i) {
      x0 = std::min(x0, st.x[i]);
      x1 = std::max(x1, st.x[i]);
      y0 = std::min(y0, st.y[i]);
      y1 = std::max(y1, st.y[i]);
    }
  }
  w.ground = GroundMap(w.streets, x0 - 60, y0 - 60, x1 + 60, y1 + 60, 0.2, static_cast<uint32_t>(rng.next_u64()));
}

}  // namespace

SpeedProfile profile_for_scene(int n) {
  static const SpeedProfile cycle[] = {SpeedProfile::Urban, SpeedProfile::Fast, SpeedProfile::StopAndGo,
                                       SpeedProfile::Fast};
  return cycle[n % 4];
}

GeneratedScene generate_scene(const SceneSpec& spec) {
  // The sections draw from one generator in this order; changing the order changes every scene.
  Rng rng = Rng::derive(spec.seed, 0x5ce1e);
  GeneratedScene out;
  plan_ego_speeds(spec, rng, out);
  const Layout lay = lay_out_streets(spec, rng, out);
  drive_ego(spec, lay, out);
  place_sun(rng, out.world);
  Builder b{out.world, rng};
  if (spec.floating_world) {
    scatter_floating_objects(spec, lay, b);
  } else {
    line_main_street(spec, lay, b);
    place_traffic_lights(lay, b);
    line_cross_street(lay, b);
    place_construction_zone(lay, b);
    add_moving_agents(lay, b);
  }
  lay_ground(rng, out.world);
  return out;
}

}  // namespace cvtocc::synth
