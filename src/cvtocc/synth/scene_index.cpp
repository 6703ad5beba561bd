#include "cvtocc/synth/scene_index.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace cvtocc::synth {

SceneIndex::SceneIndex(std::vector<Primitive> primitives, double cell) : prims_(std::move(primitives)), cell_(cell) {
  double xa = std::numeric_limits<double>::infinity(), ya = xa, xb = -xa, yb = -xa;
  for (const auto& p : prims_) {
    const double r = p.footprint_radius();
    xa = std::min(xa, p.centre.x - r);
    xb = std::max(xb, p.centre.x + r);
    ya = std::min(ya, p.centre.y - r);
    yb = std::max(yb, p.centre.y + r);
    z_top_ = std::max(z_top_, p.z_max());
  }
  if (prims_.empty()) xa = ya = 0, xb = yb = 1;
  for (const auto& p : prims_) trig_.push_back({std::cos(p.yaw), std::sin(p.yaw), p.footprint_radius()});
  x0_ = xa - cell;
  y0_ = ya - cell;
  nx_ = static_cast<int64_t>(std::ceil((xb - x0_) / cell)) + 1;
  ny_ = static_cast<int64_t>(std::ceil((yb - y0_) / cell)) + 1;
  std::vector<uint32_t> counts(static_cast<size_t>(nx_ * ny_) + 1, 0);
  auto cells_of = [&](const Primitive& p, auto&& fn) {
    const double r = p.footprint_radius();
    const int64_t cx0 = static_cast<int64_t>((p.centre.x - r - x0_) / cell_), cx1 = static_cast<int64_t>((p.centre.x + r - x0_) / cell_);
    const int64_t cy0 = static_cast<int64_t>((p.centre.y - r - y0_) / cell_), cy1 = static_cast<int64_t>((p.centre.y + r - y0_) / cell_);
    for (int64_t cy = std::max<int64_t>(cy0, 0); cy <= std::min(cy1, ny_ - 1); ++cy)
      for (int64_t cx = std::max<int64_t>(cx0, 0); cx <= std::min(cx1, nx_ - 1); ++cx) fn(cy * nx_ + cx);
  };
  for (const auto& p : prims_) cells_of(p, [&](int64_t c) { ++counts[static_cast<size_t>(c) + 1]; });
  offsets_.assign(counts.size(), 0);
  for (size_t i = 1; i < counts.size(); ++i) offsets_[i] = offsets_[i - 1] + counts[i];
  items_.assign(offsets_.back(), 0);
  std::vector<uint32_t> fill(offsets_.begin(), offsets_.end() - 1);
  for (size_t i = 0; i < prims_.size(); ++i) {
    cells_of(prims_[i], [&](int64_t c) { items_[fill[static_cast<size_t>(c)]++] = static_cast<uint32_t>(i); });
  }
}

void SceneIndex::test_cell(int64_t cx, int64_t cy, const Vec3& o, const Vec3& d, double t_end, RayHit& best) const {
  const size_t c = static_cast<size_t>(cy * nx_ + cx);
  for (uint32_t k = offsets_[c]; k < offsets_[c + 1]; ++k) {
    const Primitive& p = prims_[items_[k]];
    Vec3 n, l;
    const double limit = best.t > 0 ? best.t : t_end;
    const auto& cs = trig_[items_[k]];
    const double t = intersect(p, cs[0], cs[1], cs[2], o, d, 1e-6, limit, n, l);
    if (t > 0 && t < limit) {
      best.t = t;
      best.primitive = static_cast<int>(items_[k]);
      best.ground = false;
      best.normal = n;
      best.local = l;
    }
  }
}

RayHit SceneIndex::trace(const Vec3& o, const Vec3& d, double t_max) const {
  RayHit best;
  double t_ground = std::numeric_limits<double>::infinity();
  if (d.z < -1e-12 && o.z > 0) t_ground = -o.z / d.z;
  double t_end = std::min(t_ground, t_max);
  if (d.z > 1e-12) t_end = std::min(t_end, std::max(0.0, (z_top_ - o.z) / d.z));
  // 2-D DDA over the cells the ray's footprint crosses, from where it enters the grid.
  const double gx1 = x0_ + static_cast<double>(nx_) * cell_, gy1 = y0_ + static_cast<double>(ny_) * cell_;
  double t0 = 0, t1 = t_end;
  const double dd[2] = {d.x, d.y}, oo[2] = {o.x, o.y}, lo[2] = {x0_, y0_}, hi[2] = {gx1, gy1};
  bool inside = true;
  for (int a = 0; a < 2 && inside; ++a) {
    if (std::abs(dd[a]) < 1e-12) {
      inside = oo[a] >= lo[a] && oo[a] < hi[a];
    } else {
      double ta = (lo[a] - oo[a]) / dd[a], tb = (hi[a] - oo[a]) / dd[a];
      if (ta > tb) std::swap(ta, tb);
      t0 = std::max(t0, ta);
      t1 = std::min(t1, tb);
      inside = t0 <= t1;
    }
  }
  if (inside && !prims_.empty()) {
    const double px = o.x + d.x * t0, py = o.y + d.y * t0;
    int64_t cx = std::clamp<int64_t>(static_cast<int64_t>(std::floor((px - x0_) / cell_)), 0, nx_ - 1);
    int64_t cy = std::clamp<int64_t>(static_cast<int64_t>(std::floor((py - y0_) / cell_)), 0, ny_ - 1);
    const int64_t step_x = d.x > 0 ? 1 : -1, step_y = d.y > 0 ? 1 : -1;
    const double inf = std::numeric_limits<double>::infinity();
    const double dtx = std::abs(d.x) > 1e-12 ? cell_ / std::abs(d.x) : inf;
    const double dty = std::abs(d.y) > 1e-12 ? cell_ / std::abs(d.y) : inf;
    double tx = std::abs(d.x) > 1e-12
                    ? ((x0_ + static_cast<double>(cx + (step_x > 0 ? 1 : 0)) * cell_) - o.x) / d.x
                    : inf;
    double ty = std::abs(d.y) > 1e-12
                    ? ((y0_ + static_cast<double>(cy + (step_y > 0 ? 1 : 0)) * cell_) - o.y) / d.y
                    : inf;
    while (true) {
      test_cell(cx, cy, o, d, t_end, best);
      const double t_exit = std::min(tx, ty);
      if ((best.t > 0 && best.t <= t_exit) || t_exit > t1) break;
      if (tx < ty) {
        cx += step_x;
        tx += dtx;
      } else {
        cy += step_y;
        ty += dty;
      }
      if (cx < 0 || cy < 0 || cx >= nx_ || cy >= ny_) break;
    }
  }
  if (best.t > 0) return best;
  if (t_ground < t_max) {
    best.t = t_ground;
    best.ground = true;
    best.normal = {0, 0, 1};
    best.local = o + d * t_ground;
  }
  return best;
}

}  // namespace cvtocc::synth
