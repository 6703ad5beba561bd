#include "cvtocc/synth/renderer.h"

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>

#include "cvtocc/synth/procedural_noise.h"

namespace cvtocc::synth {

namespace {

Vec3 mul(const Vec3& a, double s) { return {a.x * s, a.y * s, a.z * s}; }

Vec3 facade(const Primitive& p, const Vec3& l) {
  // Which face: the local axis where the point lies on the surface.
  const bool x_face = std::abs(std::abs(l.x) - p.half.x) < 1e-3;
  const double u = x_face ? l.y + p.half.y : l.x + p.half.x;  // horizontal coordinate on the face
  const double z = l.z + p.half.z;                              // height above the building's base
  const double n = detail_noise(l.x, l.y, l.z, 3.0 / p.texture_scale, p.seed);
  const bool roof = std::abs(l.z - p.half.z) < 1e-3;
  if (roof) return mul(Vec3{0.35, 0.33, 0.32}, 0.8 + 0.4 * n);
  // Bays, storeys, windows and mortar in metres of the default texture (texture_scale 1: exactly as designed).
  const double ts = p.texture_scale;
  const double bay = (2.0 + (p.seed % 3) * 0.5) * ts, storey = 3.2 * ts;
  const double fu = std::fmod(u, bay), fz = std::fmod(z, storey);
  if (z > 1.2 * ts && z < 2 * p.half.z - 0.6 * ts && fu > 0.5 * ts && fu < bay - 0.5 * ts && fz > 0.9 * ts &&
      fz < 2.6 * ts) {
    const double r = value_noise(u * 0.7 / ts, z * 0.7 / ts, p.seed, p.seed + 3);
    return {0.12 + 0.25 * r, 0.16 + 0.25 * r, 0.22 + 0.3 * r};  // glass with reflections
  }
  const double mortar = std::fmod(z, 0.25 * ts) < 0.03 * ts ? 0.8 : 1.0;
  return mul(p.color, (0.75 + 0.45 * n) * mortar);
}

}  // namespace

Vec3 material_albedo(const Primitive& p, const Vec3& l) {
  const double n = detail_noise(l.x, l.y, l.z, 4.0 / p.texture_scale, p.seed);
  switch (p.material) {
    case Material::Facade:
      return facade(p, l);
    case Material::CarPaint: {
      const bool glass = l.z > p.half.z * 0.35 && p.half.z < 0.6;  // the cabin box's upper part
      if (glass) return mul(Vec3{0.1, 0.12, 0.15}, 0.8 + 0.6 * n);
      return mul(p.color, 0.8 + 0.35 * n);
    }
    case Material::Bark: {
      const double a = std::atan2(l.y, l.x);
      return mul(Vec3{0.3, 0.2, 0.12}, 0.6 + 0.6 * value_noise(a * 4, l.z * 3 / p.texture_scale, 0, p.seed));
    }
    case Material::Foliage:
      return mul(p.color, 0.5 + 0.8 * detail_noise(l.x, l.y, l.z, 3.0 / p.texture_scale, p.seed));
    case Material::Metal:
      return mul(p.color, 0.85 + 0.25 * n);
    case Material::SignFace: {
      const double r = std::max(std::abs(l.x) / std::max(p.half.x, 1e-3), std::abs(l.z) / std::max(p.half.z, 1e-3));
      if (r > 0.8) return {0.9, 0.9, 0.9};
      return mul(p.color, 0.85 + 0.25 * n);
    }
    case Material::TrafficLight: {
      const double lamp = std::fmod(l.z + p.half.z, 2 * p.half.z / 3) - p.half.z / 3;
      if (std::abs(lamp) < p.half.z / 6 && std::abs(l.y) < p.half.y * 0.6) {
        const int which = static_cast<int>((l.z + p.half.z) / (2 * p.half.z / 3));
        return which == 2 ? Vec3{0.9, 0.15, 0.1} : which == 1 ? Vec3{0.9, 0.7, 0.1} : Vec3{0.1, 0.8, 0.3};
      }
      return mul(Vec3{0.08, 0.08, 0.08}, 0.8 + 0.4 * n);
    }
    case Material::Cone: {
      const double h = l.z / std::max(p.half.z, 1e-3);
      if (h > 0.45 && h < 0.65) return {0.92, 0.92, 0.92};
      return mul(Vec3{0.95, 0.4, 0.05}, 0.85 + 0.25 * n);
    }
    case Material::Clothing: {
      const double h = (l.z + p.half.z) / (2 * p.half.z);
      if (h > 0.86) return {0.75, 0.55, 0.42};                              // head
      if (h > 0.5) return mul(p.color, 0.75 + 0.4 * n);                      // shirt
      return mul(Vec3{p.color.z * 0.5, p.color.x * 0.4, p.color.y * 0.5}, 0.8 + 0.4 * n);  // trousers
    }
    default:
      return mul(p.color, 0.75 + 0.45 * n);
  }
}

RenderResult render(const World& world, const SceneIndex& index, const RenderView& view, bool with_depth) {
  RenderResult out;
  out.bgr = cv::Mat(view.height, view.width, CV_8UC3);
  if (with_depth) out.depth = cv::Mat(view.height, view.width, CV_32F);
  const double fx = view.intrinsics(0, 0), fy = view.intrinsics(1, 1);
  const double cx = view.intrinsics(0, 2), cy = view.intrinsics(1, 2);
  const auto& r = view.sensor2world.rotation();
  const Vec3 origin = view.sensor2world.translation();
  const Vec3 sun = world.sun;
  at::parallel_for(0, view.height, 1, [&](int64_t y0, int64_t y1) {
    for (int64_t y = y0; y < y1; ++y) {
      auto* row = out.bgr.ptr<cv::Vec3b>(static_cast<int>(y));
      float* drow = with_depth ? out.depth.ptr<float>(static_cast<int>(y)) : nullptr;
      for (int x = 0; x < view.width; ++x) {
        // Pixel centre (x + 0.5, y + 0.5) through K^-1, then into the world.
        const double a = (x + 0.5 - cx) / fx, b = (static_cast<double>(y) + 0.5 - cy) / fy;
        const double inv = 1.0 / std::sqrt(a * a + b * b + 1.0);
        const Vec3 dc{a * inv, b * inv, inv};
        const Vec3 d{r[0] * dc.x + r[1] * dc.y + r[2] * dc.z, r[3] * dc.x + r[4] * dc.y + r[5] * dc.z,
                     r[6] * dc.x + r[7] * dc.y + r[8] * dc.z};
        const RayHit hit = index.trace(origin, d, view.max_range);
        Vec3 c;
        if (hit.t < 0) {
          const double e = std::clamp(d.z * 2.5, 0.0, 1.0);
          c = world.sky_horizon + (world.sky_top - world.sky_horizon) * e;
          if (drow) drow[x] = 0.f;
        } else {
          const Vec3 albedo = hit.ground ? world.ground.albedo(hit.local.x, hit.local.y)
                                         : material_albedo(index.primitives()[static_cast<size_t>(hit.primitive)], hit.local);
          const double diffuse = std::max(0.0, hit.normal.dot(sun));
          const double light = 0.38 + 0.72 * diffuse;
          // Distance haze towards the horizon colour keeps far pixels from aliasing into noise.
          const double haze = view.haze * std::min(0.6, hit.t / (view.max_range * 1.6));
          c = albedo * (light * (1 - haze)) + world.sky_horizon * haze;
          if (drow) drow[x] = static_cast<float>(hit.t * dc.z);
        }
        auto to8 = [](double v) { return static_cast<uchar>(std::clamp(std::sqrt(std::max(v, 0.0)) * 255.0, 0.0, 255.0)); };
        row[x] = cv::Vec3b(to8(c.z), to8(c.y), to8(c.x));
      }
    }
  });
  return out;
}

}  // namespace cvtocc::synth
