#include "cvtocc/eval/ray_iou.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <mutex>

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include "cvtocc/core/error.h"
#include "cvtocc/data/dataset_stats.h"

namespace cvtocc {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kPi = 3.14159265358979323846;

// The stretch [t0, t1] of the line origin + t·dir inside the box [lo, hi); false when it misses the box.
bool slab(const double o[3], const double d[3], const double lo[3], const double hi[3], double& t0, double& t1) {
  t0 = -kInf;
  t1 = kInf;
  for (int a = 0; a < 3; ++a) {
    if (d[a] == 0.0) {
      if (o[a] < lo[a] || o[a] >= hi[a]) return false;
      continue;
    }
    double ta = (lo[a] - o[a]) / d[a], tb = (hi[a] - o[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  return t0 < t1;
}

struct GridBox {
  double lo[3], hi[3], size[3];
  int64_t dims[3];
  explicit GridBox(const VoxelGrid& g) {
    for (int a = 0; a < 3; ++a) {
      lo[a] = g.range()[a];
      hi[a] = g.range()[a + 3];
      size[a] = g.voxel_size()[a];
      dims[a] = g.dims()[a];
    }
  }
  int64_t linear(const int64_t i[3]) const { return (i[0] * dims[1] + i[1]) * dims[2] + i[2]; }
  void voxel_box(int64_t n, double vlo[3], double vhi[3]) const {
    const int64_t idx[3] = {n / (dims[1] * dims[2]), (n / dims[2]) % dims[1], n % dims[2]};
    for (int a = 0; a < 3; ++a) {
      vlo[a] = lo[a] + size[a] * static_cast<double>(idx[a]);
      vhi[a] = lo[a] + size[a] * static_cast<double>(idx[a] + 1);
    }
  }
};

RayHit miss(int64_t free_label, double depth) { return {free_label, -1, depth}; }

}  // namespace

RayProtocol ray_protocol(const RayIouConfig& cfg, LabelFormat format) {
  RayProtocol p;
  RaySensor s = cfg.sensor;
  if (s == RaySensor::Auto) s = format == LabelFormat::Occ3dNuscenes ? RaySensor::Nuscenes : RaySensor::Waymo;
  switch (s) {
    case RaySensor::Waymo:
      p.sensor = "waymo";
      p.sensor_offset = {1.43, 0.0, 2.184};
      p.pitch_max = 2.4 * kPi / 180.0;
      break;
    case RaySensor::Nuscenes:
      p.sensor = "nuscenes";
      p.sensor_offset = {0.943713, 0.0, 1.84023};
      p.pitch_max = 0.21;
      break;
    default:
      p.sensor = "custom";
      p.sensor_offset = {cfg.sensor_offset[0], cfg.sensor_offset[1], cfg.sensor_offset[2]};
      p.pitch_max = cfg.pitch_max_deg * kPi / 180.0;
      break;
  }
  p.thresholds = cfg.thresholds;
  p.max_origins = cfg.max_origins;
  p.origin_margin = cfg.origin_margin;
  p.field_of_view_only = cfg.field_of_view_only;
  return p;
}

std::vector<double> ray_pitches(double pitch_max) {
  std::vector<double> out;
  for (int k = 0; k < 10; ++k) out.push_back(-(kPi / 2 - std::atan(static_cast<double>(k + 1))));
  while (out.back() < pitch_max) out.push_back(out.back() + (out.back() - out[out.size() - 2]));
  return out;
}

std::vector<Vec3> ray_directions(const std::vector<double>& pitches) {
  std::vector<Vec3> out;
  out.reserve(pitches.size() * 360);
  for (double pitch : pitches) {
    for (int deg = 0; deg < 360; ++deg) {
      const double az = static_cast<double>(deg) * kPi / 180.0;
      out.push_back({std::cos(pitch) * std::cos(az), std::cos(pitch) * std::sin(az), std::sin(pitch)});
    }
  }
  return out;
}

std::vector<Vec3> ray_origins(const Scene& scene, int64_t frame_index, const VoxelGrid& grid, const RayProtocol& p) {
  const std::vector<const Frame*> frames = frames_in_time_order(scene);
  const Frame* ref = nullptr;
  for (const Frame* f : frames) {
    if (f->index == frame_index) ref = f;
  }
  if (ref == nullptr) throw input_error("scene '", scene.name, "': no frame ", frame_index, " for the RayIoU origins");
  const RigidTransform global2ref = ref->ego2global.inverse();
  const auto& r = grid.range();
  std::vector<Vec3> kept;
  for (const Frame* f : frames) {
    const Vec3 o = f == ref ? p.sensor_offset : (global2ref * f->ego2global).apply(p.sensor_offset);
    if (o.x > r[0] + p.origin_margin && o.x < r[3] - p.origin_margin && o.y > r[1] + p.origin_margin &&
        o.y < r[4] - p.origin_margin) {
      kept.push_back(o);
    }
  }
  const auto n = static_cast<int64_t>(kept.size());
  if (n <= p.max_origins) return kept;
  // np.round(np.linspace(0, n - 1, max_origins)): round half to even, the default floating-point rounding mode.
  std::vector<Vec3> out;
  const int64_t m = p.max_origins;
  const double step = m > 1 ? static_cast<double>(n - 1) / static_cast<double>(m - 1) : 0.0;
  for (int64_t i = 0; i < m; ++i) {
    const double x = i == m - 1 && m > 1 ? static_cast<double>(n - 1) : static_cast<double>(i) * step;
    out.push_back(kept[static_cast<size_t>(std::nearbyint(x))]);
  }
  return out;
}

namespace {
// cast_ray's DDA on a grid's box, built once per frame by ray_counts rather than once per ray.
RayHit cast_through(const GridBox& b, const uint8_t* semantics, int64_t free_label, const Vec3& origin,
                    const Vec3& dir) {
  const double o[3] = {origin.x, origin.y, origin.z}, d[3] = {dir.x, dir.y, dir.z};
  double t0, t1;
  if (!slab(o, d, b.lo, b.hi, t0, t1) || t1 <= 0) return miss(free_label, 0.0);
  double t = std::max(t0, 0.0);
  int64_t idx[3];
  int step[3];
  for (int a = 0; a < 3; ++a) {
    // The voxel the ray runs into from here: on a cell boundary, the one on the side it is heading to (a ray
    // heading down from the boundary between cells 99 and 100 starts in 99; it only touches 100 at a point).
    // The boundaries are lo + size·i, as the steps below and the reference compute them; floor's guess is put
    // right against them, so that a point on a boundary is on it whatever the rounding of the division.
    const double p = o[a] + d[a] * t;
    const auto boundary = [&](int64_t i) { return b.lo[a] + b.size[a] * static_cast<double>(i); };
    auto cell = static_cast<int64_t>(std::floor((p - b.lo[a]) / b.size[a]));
    if (p < boundary(cell)) {
      --cell;
    } else if (p >= boundary(cell + 1)) {
      ++cell;
    }
    if (d[a] < 0 && p == boundary(cell)) --cell;
    idx[a] = std::clamp<int64_t>(cell, 0, b.dims[a] - 1);
    step[a] = d[a] > 0 ? 1 : (d[a] < 0 ? -1 : 0);
  }
  const int64_t max_steps = b.dims[0] + b.dims[1] + b.dims[2] + 3;
  for (int64_t n = 0; n < max_steps; ++n) {
    const int64_t lin = b.linear(idx);
    if (semantics[lin] != free_label) return {static_cast<int64_t>(semantics[lin]), lin, t};
    // The distance at which the ray crosses the next cell boundary of each axis, from the boundary's position
    // (no accumulated increments), and a step across the nearest one: across every axis whose boundary it
    // crosses at that distance (through an edge or a corner, the cells beside it are touched at a point only).
    double cross[3] = {kInf, kInf, kInf};
    double next = kInf;
    for (int a = 0; a < 3; ++a) {
      if (step[a] == 0) continue;
      const double boundary = b.lo[a] + b.size[a] * static_cast<double>(idx[a] + (step[a] > 0 ? 1 : 0));
      cross[a] = (boundary - o[a]) / d[a];
      next = std::min(next, cross[a]);
    }
    if (next == kInf) break;
    t = std::max(t, next);
    for (int a = 0; a < 3; ++a) {
      if (cross[a] != next) continue;
      idx[a] += step[a];
      if (idx[a] < 0 || idx[a] >= b.dims[a]) return miss(free_label, t);
    }
  }
  return miss(free_label, t1);
}
}  // namespace

RayHit cast_ray(const VoxelGrid& grid, const uint8_t* semantics, int64_t free_label, const Vec3& origin,
                const Vec3& dir) {
  return cast_through(GridBox(grid), semantics, free_label, origin, dir);
}

RayHit cast_ray_reference(const VoxelGrid& grid, const uint8_t* semantics, int64_t free_label, const Vec3& origin,
                          const Vec3& dir) {
  const GridBox b(grid);
  const double o[3] = {origin.x, origin.y, origin.z}, d[3] = {dir.x, dir.y, dir.z};
  RayHit best = miss(free_label, 0.0);
  double g0, g1;
  if (slab(o, d, b.lo, b.hi, g0, g1) && g1 > 0) best.depth = g1;
  double best_entry = kInf;
  for (int64_t n = 0; n < grid.num_voxels(); ++n) {
    if (semantics[n] == free_label) continue;
    double vlo[3], vhi[3], t0, t1;
    b.voxel_box(n, vlo, vhi);
    if (!slab(o, d, vlo, vhi, t0, t1)) continue;
    const double enter = std::max(t0, 0.0);
    if (t1 > enter && enter < best_entry) {
      best_entry = enter;
      best = {static_cast<int64_t>(semantics[n]), n, enter};
    }
  }
  return best;
}

RayHit march_ray(const VoxelGrid& grid, const uint8_t* semantics, int64_t free_label, const Vec3& origin,
                 const Vec3& dir, double step) {
  const GridBox b(grid);
  const double o[3] = {origin.x, origin.y, origin.z}, d[3] = {dir.x, dir.y, dir.z};
  double t0, t1;
  if (!slab(o, d, b.lo, b.hi, t0, t1) || t1 <= 0) return miss(free_label, 0.0);
  for (double t = std::max(t0, 0.0); t < t1; t += step) {
    int64_t idx[3];
    bool inside = true;
    for (int a = 0; a < 3; ++a) {
      idx[a] = static_cast<int64_t>(std::floor((o[a] + d[a] * (t + 0.5 * step) - b.lo[a]) / b.size[a]));
      inside = inside && idx[a] >= 0 && idx[a] < b.dims[a];
    }
    if (!inside) continue;
    const int64_t lin = b.linear(idx);
    if (semantics[lin] != free_label) return {static_cast<int64_t>(semantics[lin]), lin, t};
  }
  return miss(free_label, t1);
}

double ray_chord(const VoxelGrid& grid, int64_t voxel, const Vec3& origin, const Vec3& dir) {
  const GridBox b(grid);
  const double o[3] = {origin.x, origin.y, origin.z}, d[3] = {dir.x, dir.y, dir.z};
  double vlo[3], vhi[3], t0, t1;
  b.voxel_box(voxel, vlo, vhi);
  if (!slab(o, d, vlo, vhi, t0, t1)) return 0.0;
  return std::max(0.0, t1 - std::max(t0, 0.0));
}

RayCounts::RayCounts(size_t num_classes, size_t num_thresholds)
    : gt(num_classes, 0), pred(num_classes, 0), tp(num_thresholds, std::vector<int64_t>(num_classes, 0)) {}

void RayCounts::operator+=(const RayCounts& o) {
  CVTOCC_CHECK(o.gt.size() == gt.size() && o.tp.size() == tp.size(), "RayCounts: adding counts of another shape");
  for (size_t c = 0; c < gt.size(); ++c) {
    gt[c] += o.gt[c];
    pred[c] += o.pred[c];
    for (size_t t = 0; t < tp.size(); ++t) tp[t][c] += o.tp[t][c];
  }
  rays += o.rays;
  origins += o.origins;
}

RayCounts ray_counts(const VoxelGrid& grid, const torch::Tensor& gt, const torch::Tensor& pred,
                     const torch::Tensor& fov, int64_t num_classes, int64_t free_label,
                     const std::vector<Vec3>& origins, const std::vector<Vec3>& directions, const RayProtocol& p) {
  const auto grid_dims = grid.dims();
  const std::vector<int64_t> dims(grid_dims.begin(), grid_dims.end());
  CVTOCC_CHECK(gt.sizes().vec() == dims && pred.sizes().vec() == dims, "ray_counts: ground truth ", gt.sizes(),
               " and prediction ", pred.sizes(), " must both be the grid's ", torch::IntArrayRef(dims));
  const auto g = gt.to(torch::kUInt8).contiguous().cpu(), q = pred.to(torch::kUInt8).contiguous().cpu();
  for (const auto* t : {&gt, &pred}) {
    CVTOCC_CHECK(t->numel() == 0 || (t->min().item<int64_t>() >= 0 && t->max().item<int64_t>() < num_classes),
                 "ray_counts: labels must lie in [0, ", num_classes, ")");
  }
  torch::Tensor f;
  if (p.field_of_view_only && fov.defined()) {
    CVTOCC_CHECK(fov.sizes().vec() == dims, "ray_counts: the field-of-view mask must be the grid's shape");
    f = fov.to(torch::kBool).contiguous().cpu();
  }
  const uint8_t* gp = g.data_ptr<uint8_t>();
  const uint8_t* qp = q.data_ptr<uint8_t>();
  const bool* fp = f.defined() ? f.data_ptr<bool>() : nullptr;
  const auto C = static_cast<size_t>(num_classes), T = p.thresholds.size();
  RayCounts total(C, T);
  total.origins = static_cast<int64_t>(origins.size());
  std::mutex merge;
  const GridBox box(grid);
  const auto D = static_cast<int64_t>(directions.size());
  at::parallel_for(0, static_cast<int64_t>(origins.size()) * D, 2048, [&](int64_t r0, int64_t r1) {
    RayCounts local(C, T);
    for (int64_t r = r0; r < r1; ++r) {
      const Vec3& o = origins[static_cast<size_t>(r / D)];
      const Vec3& d = directions[static_cast<size_t>(r % D)];
      const RayHit hg = cast_through(box, gp, free_label, o, d);
      if (hg.voxel < 0 || (fp != nullptr && !fp[hg.voxel])) continue;
      const RayHit hp = cast_through(box, qp, free_label, o, d);
      ++local.rays;
      ++local.gt[static_cast<size_t>(hg.label)];
      ++local.pred[static_cast<size_t>(hp.label)];
      if (hp.label != hg.label) continue;
      const double err = std::abs(hp.depth - hg.depth);
      for (size_t t = 0; t < T; ++t) {
        if (err < p.thresholds[t]) ++local.tp[t][static_cast<size_t>(hg.label)];
      }
    }
    const std::lock_guard<std::mutex> lock(merge);
    total += local;  // integer counts: the sum does not depend on the order the chunks finish in
  });
  return total;
}

RayIouScores ray_iou_scores(const RayCounts& c, const std::vector<int64_t>& averaged_classes) {
  RayIouScores s;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  double sum_of_means = 0;
  int64_t means = 0;
  for (size_t t = 0; t < c.tp.size(); ++t) {
    std::vector<double> iou(c.gt.size(), nan);
    for (size_t k = 0; k < c.gt.size(); ++k) {
      const int64_t denom = c.gt[k] + c.pred[k] - c.tp[t][k];
      if (denom > 0) iou[k] = static_cast<double>(c.tp[t][k]) / static_cast<double>(denom);
    }
    double sum = 0;
    int64_t n = 0;
    for (int64_t k : averaged_classes) {
      if (!std::isnan(iou[static_cast<size_t>(k)])) {
        sum += iou[static_cast<size_t>(k)];
        ++n;
      }
    }
    s.mean.push_back(n > 0 ? sum / static_cast<double>(n) : nan);
    if (n > 0) {
      sum_of_means += s.mean.back();
      ++means;
    }
    s.iou.push_back(std::move(iou));
  }
  s.rayiou = means > 0 ? sum_of_means / static_cast<double>(means) : nan;
  return s;
}

RayIouEvaluator::RayIouEvaluator(const Manifest& manifest, const RayIouConfig& cfg)
    : manifest_(manifest),
      grid_(manifest.grid),
      protocol_(ray_protocol(cfg, manifest.label_format)),
      directions_(ray_directions(ray_pitches(protocol_.pitch_max))),
      counts_(manifest.classes.size(), protocol_.thresholds.size()) {}

void RayIouEvaluator::add(const std::string& scene, int64_t frame_index, const torch::Tensor& gt,
                          const torch::Tensor& pred, const torch::Tensor& fov) {
  const auto origins = ray_origins(manifest_.scene(scene), frame_index, grid_, protocol_);
  counts_ += ray_counts(grid_, gt, pred, fov, static_cast<int64_t>(manifest_.classes.size()), manifest_.free_label,
                        origins, directions_, protocol_);
  ++frames_;
}

namespace {
nlohmann::json number_or_null(double v) { return std::isnan(v) ? nlohmann::json(nullptr) : nlohmann::json(v); }

}  // namespace

std::string ray_iou_key(double threshold) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "rayiou@%g", threshold);
  return buf;
}

nlohmann::json RayIouEvaluator::json(const std::vector<int64_t>& averaged_classes) const {
  const auto s = ray_iou_scores(counts_, averaged_classes);
  const auto& p = protocol_;
  nlohmann::json j;
  j["protocol"] = {{"name", "SparseOcc RayIoU"},
                   {"sensor", p.sensor},
                   {"sensor_offset_m", {p.sensor_offset.x, p.sensor_offset.y, p.sensor_offset.z}},
                   {"pitch_max_deg", p.pitch_max * 180.0 / kPi},
                   {"pitches", ray_pitches(p.pitch_max).size()},
                   {"azimuth_step_deg", 1},
                   {"rays_per_origin", directions_.size()},
                   {"thresholds_m", p.thresholds},
                   {"max_origins", p.max_origins},
                   {"origin_margin_m", p.origin_margin},
                   {"field_of_view_only", p.field_of_view_only}};
  j["frames"] = frames_;
  j["origins_per_frame"] = frames_ > 0 ? static_cast<double>(counts_.origins) / static_cast<double>(frames_) : 0.0;
  j["rays"] = counts_.rays;
  j["rayiou"] = number_or_null(s.rayiou);
  nlohmann::json at = nlohmann::json::object();
  for (size_t t = 0; t < p.thresholds.size(); ++t) at[ray_iou_key(p.thresholds[t])] = number_or_null(s.mean[t]);
  j["at_threshold"] = at;
  std::vector<std::string> names;
  for (int64_t c : averaged_classes) names.push_back(manifest_.classes[static_cast<size_t>(c)]);
  j["averaged_classes"] = names;
  nlohmann::json per_class = nlohmann::json::object();
  for (size_t c = 0; c < manifest_.classes.size(); ++c) {
    if (static_cast<int64_t>(c) == manifest_.free_label) continue;
    nlohmann::json row = nlohmann::json::object();
    for (size_t t = 0; t < p.thresholds.size(); ++t) row[ray_iou_key(p.thresholds[t])] = number_or_null(s.iou[t][c]);
    row["gt_rays"] = counts_.gt[c];
    row["pred_rays"] = counts_.pred[c];
    per_class[manifest_.classes[c]] = row;
  }
  j["per_class"] = per_class;
  j["counts"] = {{"gt", counts_.gt}, {"pred", counts_.pred}, {"tp", counts_.tp}};
  return j;
}

}  // namespace cvtocc
