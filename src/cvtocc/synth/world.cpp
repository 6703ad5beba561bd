#include "cvtocc/synth/world.h"

#include <algorithm>
#include <cmath>

#include "cvtocc/synth/procedural_noise.h"

namespace cvtocc::synth {

double Primitive::footprint_radius() const {
  switch (shape) {
    case Shape::Box:
      return std::hypot(half.x, half.y);
    case Shape::Cylinder:
      return half.x;
    case Shape::Ellipsoid:
      return std::max(half.x, half.y);
  }
  return 0;
}

double Primitive::z_min() const {
  return shape == Shape::Cylinder ? centre.z : centre.z - half.z;
}

double Primitive::z_max() const {
  return shape == Shape::Cylinder ? centre.z + half.z : centre.z + half.z;
}

double intersect(const Primitive& p, const Vec3& o, const Vec3& d, double t_min, double t_max, Vec3& normal,
                 Vec3& local) {
  return intersect(p, std::cos(p.yaw), std::sin(p.yaw), p.footprint_radius(), o, d, t_min, t_max, normal, local);
}

double intersect(const Primitive& p, double c, double s, double r, const Vec3& o, const Vec3& d, double t_min,
                 double t_max, Vec3& normal, Vec3& local) {
  // Cheap rejection: the ray's closest approach to the footprint's vertical axis.
  {
    const double rx = p.centre.x - o.x, ry = p.centre.y - o.y, dxy = d.x * d.x + d.y * d.y;
    if (dxy > 1e-12) {
      const double along = (rx * d.x + ry * d.y) / dxy;
      const double px = rx - along * d.x, py = ry - along * d.y;
      if (px * px + py * py > r * r) return -1;
    } else if (rx * rx + ry * ry > r * r) {
      return -1;
    }
  }
  switch (p.shape) {
    case Shape::Box: {
      const Vec3 rel = o - p.centre;
      // Into the box frame: R^T (o - c), R^T d.
      const double lo[3] = {c * rel.x + s * rel.y, -s * rel.x + c * rel.y, rel.z};
      const double ld[3] = {c * d.x + s * d.y, -s * d.x + c * d.y, d.z};
      const double h[3] = {p.half.x, p.half.y, p.half.z};
      double t0 = t_min, t1 = t_max;
      int axis = -1;
      double sign = 0;
      for (int a = 0; a < 3; ++a) {
        if (std::abs(ld[a]) < 1e-12) {
          if (lo[a] < -h[a] || lo[a] > h[a]) return -1;
          continue;
        }
        const double inv = 1.0 / ld[a];
        double ta = (-h[a] - lo[a]) * inv, tb = (h[a] - lo[a]) * inv;
        double sg = -1;
        if (ta > tb) {
          std::swap(ta, tb);
          sg = 1;
        }
        if (ta > t0) {
          t0 = ta;
          axis = a;
          sign = sg;
        }
        t1 = std::min(t1, tb);
        if (t0 > t1) return -1;
      }
      if (axis < 0) return -1;  // origin inside the box
      const double n_local[3] = {axis == 0 ? sign : 0, axis == 1 ? sign : 0, axis == 2 ? sign : 0};
      normal = {c * n_local[0] - s * n_local[1], s * n_local[0] + c * n_local[1], n_local[2]};
      local = {lo[0] + t0 * ld[0], lo[1] + t0 * ld[1], lo[2] + t0 * ld[2]};
      return t0;
    }
    case Shape::Cylinder: {
      const double radius = p.half.x, z0 = p.centre.z, z1 = p.centre.z + p.half.z;
      const double ox = o.x - p.centre.x, oy = o.y - p.centre.y;
      double best = -1;
      const double a = d.x * d.x + d.y * d.y;
      if (a > 1e-12) {
        const double b = ox * d.x + oy * d.y, cc = ox * ox + oy * oy - radius * radius;
        const double disc = b * b - a * cc;
        if (disc >= 0) {
          const double sq = std::sqrt(disc);
          for (double t : {(-b - sq) / a, (-b + sq) / a}) {
            if (t > t_min && t < t_max) {
              const double z = o.z + t * d.z;
              if (z >= z0 && z <= z1) {
                best = t;
                normal = {(ox + t * d.x) / radius, (oy + t * d.y) / radius, 0};
                break;
              }
            }
          }
        }
      }
      if (std::abs(d.z) > 1e-12) {
        for (double zc : {z0, z1}) {
          const double t = (zc - o.z) / d.z;
          if (t > t_min && t < t_max && (best < 0 || t < best)) {
            const double x = ox + t * d.x, y = oy + t * d.y;
            if (x * x + y * y <= radius * radius) {
              best = t;
              normal = {0, 0, zc == z1 ? 1.0 : -1.0};
            }
          }
        }
      }
      if (best > 0) local = {ox + best * d.x, oy + best * d.y, o.z + best * d.z - z0};
      return best;
    }
    case Shape::Ellipsoid: {
      const Vec3 q{(o.x - p.centre.x) / p.half.x, (o.y - p.centre.y) / p.half.y, (o.z - p.centre.z) / p.half.z};
      const Vec3 e{d.x / p.half.x, d.y / p.half.y, d.z / p.half.z};
      const double a = e.dot(e), b = q.dot(e), cc = q.dot(q) - 1;
      const double disc = b * b - a * cc;
      if (disc < 0) return -1;
      const double sq = std::sqrt(disc);
      double t = (-b - sq) / a;
      if (!(t > t_min && t < t_max)) {
        t = (-b + sq) / a;
        if (!(t > t_min && t < t_max)) return -1;
      }
      const Vec3 hit = o + d * t;
      const Vec3 rel = hit - p.centre;
      const Vec3 n{rel.x / (p.half.x * p.half.x), rel.y / (p.half.y * p.half.y), rel.z / (p.half.z * p.half.z)};
      normal = n * (1.0 / n.norm());
      local = rel;
      return t;
    }
  }
  return -1;
}

bool overlaps_aabb(const Primitive& p, const Vec3& lo, const Vec3& hi) {
  if (!(p.z_min() < hi.z && p.z_max() > lo.z)) return false;
  switch (p.shape) {
    case Shape::Box: {
      // Separating axes in the plane: the AABB's x and y, and the box's two axes.
      const double c = std::cos(p.yaw), s = std::sin(p.yaw);
      const double ex = std::abs(c) * p.half.x + std::abs(s) * p.half.y;
      const double ey = std::abs(s) * p.half.x + std::abs(c) * p.half.y;
      if (!(p.centre.x - ex < hi.x && p.centre.x + ex > lo.x)) return false;
      if (!(p.centre.y - ey < hi.y && p.centre.y + ey > lo.y)) return false;
      const double mx = (lo.x + hi.x) / 2 - p.centre.x, my = (lo.y + hi.y) / 2 - p.centre.y;
      const double hx = (hi.x - lo.x) / 2, hy = (hi.y - lo.y) / 2;
      // Box axis u = (c, s): AABB half projection hx|c| + hy|s|.
      const double du = std::abs(mx * c + my * s), ru = hx * std::abs(c) + hy * std::abs(s);
      if (!(du < p.half.x + ru)) return false;
      const double dv = std::abs(-mx * s + my * c), rv = hx * std::abs(s) + hy * std::abs(c);
      return dv < p.half.y + rv;
    }
    case Shape::Cylinder: {
      const double cx = std::clamp(p.centre.x, lo.x, hi.x), cy = std::clamp(p.centre.y, lo.y, hi.y);
      const double dx = cx - p.centre.x, dy = cy - p.centre.y;
      return dx * dx + dy * dy < p.half.x * p.half.x;
    }
    case Shape::Ellipsoid: {
      // Axis-aligned scaling maps the AABB to an AABB: the closest point is a clamp, so this is exact.
      const double qx = (std::clamp(p.centre.x, lo.x, hi.x) - p.centre.x) / p.half.x;
      const double qy = (std::clamp(p.centre.y, lo.y, hi.y) - p.centre.y) / p.half.y;
      const double qz = (std::clamp(p.centre.z, lo.z, hi.z) - p.centre.z) / p.half.z;
      return qx * qx + qy * qy + qz * qz < 1.0;
    }
  }
  return false;
}

bool contains(const Primitive& p, const Vec3& q) {
  switch (p.shape) {
    case Shape::Box: {
      const double c = std::cos(p.yaw), s = std::sin(p.yaw);
      const Vec3 r = q - p.centre;
      return std::abs(c * r.x + s * r.y) <= p.half.x && std::abs(-s * r.x + c * r.y) <= p.half.y &&
             std::abs(r.z) <= p.half.z;
    }
    case Shape::Cylinder: {
      const double dx = q.x - p.centre.x, dy = q.y - p.centre.y;
      return dx * dx + dy * dy <= p.half.x * p.half.x && q.z >= p.centre.z && q.z <= p.centre.z + p.half.z;
    }
    case Shape::Ellipsoid: {
      const double x = (q.x - p.centre.x) / p.half.x, y = (q.y - p.centre.y) / p.half.y,
                   z = (q.z - p.centre.z) / p.half.z;
      return x * x + y * y + z * z <= 1.0;
    }
  }
  return false;
}

// ---- streets and ground --------------------------------------------------------------------------------------

Vec3 Street::at(double s, double d) const {
  const double len = length();
  double base_s = std::clamp(s, 0.0, len);
  const auto i = static_cast<size_t>(std::min(std::floor(base_s), std::max(len - 1, 0.0)));
  const double u = base_s - static_cast<double>(i);
  const size_t j = std::min(i + 1, x.size() - 1);
  double px = x[i] + (x[j] - x[i]) * u, py = y[i] + (y[j] - y[i]) * u;
  const double h = heading_at(s);
  if (s > len || s < 0) {  // extrapolate along the end heading
    const double extra = s > len ? s - len : s;
    px += extra * std::cos(h);
    py += extra * std::sin(h);
  }
  return {px - d * std::sin(h), py + d * std::cos(h), 0.0};
}

double Street::heading_at(double s) const {
  const double len = length();
  const double c = std::clamp(s, 0.0, len);
  const auto i = static_cast<size_t>(std::min(std::floor(c), std::max(len - 1, 0.0)));
  const size_t j = std::min(i + 1, heading.size() - 1);
  const double u = c - static_cast<double>(i);
  double dh = heading[j] - heading[i];
  dh = std::remainder(dh, 2 * M_PI);
  return heading[i] + dh * u;
}

GroundMap::GroundMap(const std::vector<Street>& streets, double x0, double y0, double x1, double y1, double cell,
                     uint32_t seed)
    : x0_(x0), y0_(y0), cell_(cell), seed_(seed) {
  nx_ = static_cast<int64_t>(std::ceil((x1 - x0) / cell));
  ny_ = static_cast<int64_t>(std::ceil((y1 - y0) / cell));
  cells_.assign(static_cast<size_t>(nx_ * ny_), Cell{});
  for (size_t si = 0; si < streets.size(); ++si) {
    const Street& st = streets[si];
    half_width_.push_back(st.half_width);
    sidewalk_.push_back(st.sidewalk);
    lane_width_.push_back(st.lane_width);
    const double reach = st.half_width + st.sidewalk + 12.0;
    for (size_t i = 0; i + 1 < st.x.size(); ++i) {
      const double ax = st.x[i], ay = st.y[i], bx = st.x[i + 1], by = st.y[i + 1];
      const double sx = bx - ax, sy = by - ay, len2 = sx * sx + sy * sy;
      const int64_t cx0 = std::max<int64_t>(0, static_cast<int64_t>((std::min(ax, bx) - reach - x0) / cell));
      const int64_t cx1 = std::min<int64_t>(nx_ - 1, static_cast<int64_t>((std::max(ax, bx) + reach - x0) / cell));
      const int64_t cy0 = std::max<int64_t>(0, static_cast<int64_t>((std::min(ay, by) - reach - y0) / cell));
      const int64_t cy1 = std::min<int64_t>(ny_ - 1, static_cast<int64_t>((std::max(ay, by) + reach - y0) / cell));
      for (int64_t cy = cy0; cy <= cy1; ++cy) {
        for (int64_t cx = cx0; cx <= cx1; ++cx) {
          const double px = x0 + (static_cast<double>(cx) + 0.5) * cell, py = y0 + (static_cast<double>(cy) + 0.5) * cell;
          double u = ((px - ax) * sx + (py - ay) * sy) / len2;
          const bool end = (i == 0 && u < 0) || (i + 2 == st.x.size() && u > 1);
          if (!end) u = std::clamp(u, 0.0, 1.0);
          const double qx = ax + u * sx, qy = ay + u * sy;
          const double dist = std::hypot(px - qx, py - qy);
          Cell& c = cells_[static_cast<size_t>(cy * nx_ + cx)];
          if (dist < std::abs(c.d)) {
            const double side = sx * (py - ay) - sy * (px - ax);  // > 0: left of the driving direction
            c.d = static_cast<float>(side >= 0 ? dist : -dist);
            c.s = static_cast<float>(static_cast<double>(i) + u);
            c.street = static_cast<uint8_t>(si);
          }
        }
      }
    }
  }
}

const GroundMap::Cell* GroundMap::cell_at(double x, double y) const {
  const auto cx = static_cast<int64_t>(std::floor((x - x0_) / cell_));
  const auto cy = static_cast<int64_t>(std::floor((y - y0_) / cell_));
  if (cx < 0 || cy < 0 || cx >= nx_ || cy >= ny_) return nullptr;
  const Cell& c = cells_[static_cast<size_t>(cy * nx_ + cx)];
  return c.street == 255 ? nullptr : &c;
}

uint8_t GroundMap::cls(double x, double y) const {
  const Cell* c = cell_at(x, y);
  if (c) {
    const double ad = std::abs(c->d);
    if (ad < half_width_[c->street]) return kRoad;
    if (ad < half_width_[c->street] + sidewalk_[c->street]) return kWalkable;
  }
  // Off the streets: grass or paved patches of about 8 m.
  return lattice(static_cast<int32_t>(std::floor(x / 8)), static_cast<int32_t>(std::floor(y / 8)), 0, seed_) < 0.6
             ? kVegetation
             : kWalkable;
}

Vec3 GroundMap::albedo(double x, double y) const {
  const uint8_t k = cls(x, y);
  const double n = detail_noise(x, y, 0.0, 2.0, seed_ + 5);
  if (k == kRoad) {
    const Cell* c = cell_at(x, y);
    const double d = c->d, ad = std::abs(d), s = c->s, lw = lane_width_[c->street], hw = half_width_[c->street];
    if (ad < 0.12) return {0.85, 0.7, 0.15};  // centre line
    if (std::abs(ad - lw) < 0.08 && std::fmod(s, 9.0) < 3.0) return {0.9, 0.9, 0.88};  // dashed lane line
    if (std::abs(ad - (hw - 0.3)) < 0.08) return {0.9, 0.9, 0.88};  // edge line
    const double g = 0.22 + 0.12 * n;
    return {g, g, g * 1.02};
  }
  if (k == kWalkable) {
    const Cell* c = cell_at(x, y);
    const double u = c ? c->s : x, v = c ? static_cast<double>(c->d) : y;
    const double seam = (std::fmod(std::abs(u), 0.6) < 0.04 || std::fmod(std::abs(v), 0.6) < 0.04) ? 0.75 : 1.0;
    const double g = (0.55 + 0.15 * n) * seam;
    return {g, g * 0.97, g * 0.92};
  }
  return {0.18 + 0.1 * n, 0.38 + 0.2 * n, 0.12 + 0.06 * n};
}

RigidTransform Agent::pose(const std::vector<Street>& streets, double t) const {
  const Street& st = streets[static_cast<size_t>(street)];
  const double s = s0 + speed * t;
  const Vec3 p = st.at(s, d);
  return RigidTransform::from_yaw(st.heading_at(s) + (reverse ? M_PI : 0.0), p);
}

std::vector<Primitive> World::primitives_at(double t) const {
  std::vector<Primitive> out = statics;
  for (const auto& a : agents) {
    const RigidTransform pose = a.pose(streets, t);
    const double yaw = pose.yaw();
    for (Primitive p : a.parts) {
      p.centre = pose.apply(p.centre);
      p.yaw += yaw;
      out.push_back(p);
    }
  }
  return out;
}

}  // namespace cvtocc::synth
