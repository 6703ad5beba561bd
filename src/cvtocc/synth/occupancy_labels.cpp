#include "cvtocc/synth/occupancy_labels.h"

#include <ATen/Parallel.h>

#include <atomic>
#include <cmath>
#include <limits>
#include <memory>
#include <mutex>

namespace cvtocc::synth {

void LidarModel::visit(ConfigVisitor& v) {
  field(v, "beams", beams, "elevation channels of the roof LiDAR");
  field(v, "azimuths", azimuths, "rays per revolution");
}

namespace {

/// Higher wins where primitives overlap: thin and small things over big ones.
int priority(uint8_t cls) {
  static const int table[kNumClasses] = {
      /*GO*/ 6, /*VEHICLE*/ 5, /*PED*/ 9, /*SIGN*/ 12, /*BICYCLIST*/ 9, /*TL*/ 13, /*POLE*/ 11, /*CONE*/ 10,
      /*BICYCLE*/ 8, /*MOTO*/ 7, /*BUILDING*/ 1, /*VEG*/ 2, /*TRUNK*/ 4, /*ROAD*/ 0, /*WALK*/ 0, /*FREE*/ -1};
  return table[cls];
}

}  // namespace

torch::Tensor voxelize(const std::vector<Primitive>& primitives, const GroundMap& ground,
                       const RigidTransform& ego2world, const VoxelGrid& grid) {
  const int64_t X = grid.size_x(), Y = grid.size_y(), Z = grid.size_z();
  auto sem = torch::full({X, Y, Z}, static_cast<int64_t>(kFree), torch::kUInt8);
  uint8_t* s = sem.data_ptr<uint8_t>();
  const RigidTransform world2ego = ego2world.inverse();
  const double ego_yaw = ego2world.yaw();
  const Vec3 lo = grid.range_min(), vs{grid.voxel_size()[0], grid.voxel_size()[1], grid.voxel_size()[2]};
  for (const Primitive& wp : primitives) {
    Primitive p = wp;
    p.centre = world2ego.apply(wp.centre);
    p.yaw = wp.yaw - ego_yaw;
    const double r = p.footprint_radius();
    const auto clamp_idx = [](double v, int64_t n) { return std::min<int64_t>(std::max<int64_t>(static_cast<int64_t>(std::floor(v)), 0), n - 1); };
    if (p.centre.x + r < lo.x || p.centre.x - r > lo.x + vs.x * X || p.centre.y + r < lo.y ||
        p.centre.y - r > lo.y + vs.y * Y || p.z_max() < lo.z || p.z_min() > lo.z + vs.z * Z) {
      continue;
    }
    const int64_t i0 = clamp_idx((p.centre.x - r - lo.x) / vs.x, X), i1 = clamp_idx((p.centre.x + r - lo.x) / vs.x, X);
    const int64_t j0 = clamp_idx((p.centre.y - r - lo.y) / vs.y, Y), j1 = clamp_idx((p.centre.y + r - lo.y) / vs.y, Y);
    const int64_t k0 = clamp_idx((p.z_min() - lo.z) / vs.z, Z), k1 = clamp_idx((p.z_max() - lo.z) / vs.z, Z);
    const int pr = priority(p.cls);
    for (int64_t i = i0; i <= i1; ++i)
      for (int64_t j = j0; j <= j1; ++j)
        for (int64_t k = k0; k <= k1; ++k) {
          const Vec3 a{lo.x + vs.x * i, lo.y + vs.y * j, lo.z + vs.z * k};
          const Vec3 b{a.x + vs.x, a.y + vs.y, a.z + vs.z};
          if (!overlaps_aabb(p, a, b)) continue;
          uint8_t& cell = s[(i * Y + j) * Z + k];
          if (cell == kFree || priority(cell) < pr) cell = p.cls;
        }
  }
  // The ground surface z = 0 lies in layer k_g; its free voxels take the ground class below them.
  const int64_t kg = static_cast<int64_t>(std::floor((0.0 - lo.z) / vs.z));
  if (kg >= 0 && kg < Z) {
    for (int64_t i = 0; i < X; ++i)
      for (int64_t j = 0; j < Y; ++j) {
        uint8_t& cell = s[(i * Y + j) * Z + kg];
        if (cell != kFree) continue;
        const Vec3 w = ego2world.apply(grid.voxel_centre({i, j, kg}));
        cell = ground.cls(w.x, w.y);
      }
  }
  return sem;
}

void cast_visibility_ray(const VoxelGrid& grid, const uint8_t* sem, const Vec3& o, const Vec3& d, uint8_t* visible) {
  const int64_t n[3] = {grid.size_x(), grid.size_y(), grid.size_z()};
  const double lo[3] = {grid.range()[0], grid.range()[1], grid.range()[2]};
  const double hi[3] = {grid.range()[3], grid.range()[4], grid.range()[5]};
  const double vs[3] = {grid.voxel_size()[0], grid.voxel_size()[1], grid.voxel_size()[2]};
  const double oo[3] = {o.x, o.y, o.z}, dd[3] = {d.x, d.y, d.z};
  // Enter the grid box.
  double t0 = 0, t1 = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (std::abs(dd[a]) < 1e-12) {
      if (oo[a] < lo[a] || oo[a] >= hi[a]) return;
      continue;
    }
    double ta = (lo[a] - oo[a]) / dd[a], tb = (hi[a] - oo[a]) / dd[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  if (t0 > t1) return;
  int64_t idx[3], step[3];
  double t_next[3], t_delta[3];
  for (int a = 0; a < 3; ++a) {
    const double p = oo[a] + dd[a] * (t0 + 1e-9);
    idx[a] = std::min<int64_t>(std::max<int64_t>(static_cast<int64_t>(std::floor((p - lo[a]) / vs[a])), 0), n[a] - 1);
    if (dd[a] > 1e-12) {
      step[a] = 1;
      t_next[a] = (lo[a] + vs[a] * static_cast<double>(idx[a] + 1) - oo[a]) / dd[a];
      t_delta[a] = vs[a] / dd[a];
    } else if (dd[a] < -1e-12) {
      step[a] = -1;
      t_next[a] = (lo[a] + vs[a] * static_cast<double>(idx[a]) - oo[a]) / dd[a];
      t_delta[a] = -vs[a] / dd[a];
    } else {
      step[a] = 0;
      t_next[a] = t_delta[a] = std::numeric_limits<double>::infinity();
    }
  }
  while (true) {
    const int64_t lin = (idx[0] * n[1] + idx[1]) * n[2] + idx[2];
    visible[lin] = 1;
    if (sem[lin] != kFree) return;  // the first occupied voxel is visible, nothing behind it
    const int a = t_next[0] < t_next[1] ? (t_next[0] < t_next[2] ? 0 : 2) : (t_next[1] < t_next[2] ? 1 : 2);
    idx[a] += step[a];
    if (idx[a] < 0 || idx[a] >= n[a]) return;
    t_next[a] += t_delta[a];
  }
}

namespace {

/// Runs `count` rays in parallel; each thread chunk ORs into its own mask, merged at the end (so the result
/// does not depend on the thread count).
template <class RayFn>
torch::Tensor cast_many(const VoxelGrid& grid, const torch::Tensor& semantics, int64_t count, RayFn&& ray) {
  const auto sem = semantics.contiguous();
  const uint8_t* s = sem.data_ptr<uint8_t>();
  const int64_t nv = grid.num_voxels();
  auto out = torch::zeros({grid.size_x(), grid.size_y(), grid.size_z()}, torch::kUInt8);
  uint8_t* merged = out.data_ptr<uint8_t>();
  std::mutex mu;
  at::parallel_for(0, count, 256, [&](int64_t a, int64_t b) {
    std::vector<uint8_t> local(static_cast<size_t>(nv), 0);
    for (int64_t r = a; r < b; ++r) {
      Vec3 o, d;
      ray(r, o, d);
      cast_visibility_ray(grid, s, o, d, local.data());
    }
    std::lock_guard<std::mutex> lock(mu);
    for (int64_t i = 0; i < nv; ++i) merged[i] |= local[static_cast<size_t>(i)];
  });
  return out.to(torch::kBool);
}

}  // namespace

torch::Tensor camera_visibility(const VoxelGrid& grid, const torch::Tensor& semantics,
                                const std::vector<Camera>& cameras, int stride) {
  struct RayTable {
    size_t cam;
    int64_t cols, rows;
  };
  std::vector<RayTable> tables;
  int64_t total = 0;
  for (size_t c = 0; c < cameras.size(); ++c) {
    const int64_t cols = (cameras[c].width + stride - 1) / stride, rows = (cameras[c].height + stride - 1) / stride;
    tables.push_back({c, cols, rows});
    total += cols * rows;
  }
  std::vector<Mat4> k_inv;
  for (const auto& c : cameras) k_inv.push_back(c.intrinsics.inverse());
  return cast_many(grid, semantics, total, [&](int64_t r, Vec3& o, Vec3& d) {
    size_t t = 0;
    while (r >= tables[t].cols * tables[t].rows) {
      r -= tables[t].cols * tables[t].rows;
      ++t;
    }
    const Camera& cam = cameras[tables[t].cam];
    const double u = static_cast<double>(r % tables[t].cols) * stride + 0.5 * stride;
    const double v = static_cast<double>(r / tables[t].cols) * stride + 0.5 * stride;
    // Direction in the sensor frame: K^-1 (u, v, 1) with the 3x3 part of the intrinsics.
    const Mat4& ki = k_inv[tables[t].cam];
    const Vec3 dir_s{ki(0, 0) * u + ki(0, 1) * v + ki(0, 2), ki(1, 0) * u + ki(1, 1) * v + ki(1, 2),
                     ki(2, 0) * u + ki(2, 1) * v + ki(2, 2)};
    const auto& R = cam.sensor2ego.rotation();
    Vec3 dir{R[0] * dir_s.x + R[1] * dir_s.y + R[2] * dir_s.z, R[3] * dir_s.x + R[4] * dir_s.y + R[5] * dir_s.z,
             R[6] * dir_s.x + R[7] * dir_s.y + R[8] * dir_s.z};
    d = dir * (1.0 / dir.norm());
    o = cam.centre();
  });
}

torch::Tensor in_field_of_view(const VoxelGrid& grid, const std::vector<Camera>& cameras) {
  // project_point's rule per voxel centre and camera, without tensor temporaries.
  auto out = torch::zeros({grid.size_x(), grid.size_y(), grid.size_z()}, torch::kBool);
  bool* o = out.data_ptr<bool>();
  std::vector<Mat4> mats;
  for (const auto& c : cameras) mats.push_back(c.ego2img());
  const int64_t Y = grid.size_y(), Z = grid.size_z();
  at::parallel_for(0, grid.size_x(), 1, [&](int64_t i0, int64_t i1) {
    for (int64_t i = i0; i < i1; ++i)
      for (int64_t j = 0; j < Y; ++j)
        for (int64_t k = 0; k < Z; ++k) {
          const Vec3 c = grid.voxel_centre({i, j, k});
          bool seen = false;
          for (size_t n = 0; n < cameras.size() && !seen; ++n) {
            seen = project_point(mats[n], c, static_cast<double>(cameras[n].width),
                                 static_cast<double>(cameras[n].height)).in_image;
          }
          o[(i * Y + j) * Z + k] = seen;
        }
  });
  return out;
}

torch::Tensor lidar_visibility(const VoxelGrid& grid, const torch::Tensor& semantics, const LidarModel& lidar) {
  const int64_t total = static_cast<int64_t>(lidar.beams) * lidar.azimuths;
  return cast_many(grid, semantics, total, [&](int64_t r, Vec3& o, Vec3& d) {
    const int64_t beam = r / lidar.azimuths, az = r % lidar.azimuths;
    const double el = (lidar.elevation_min_deg +
                       (lidar.elevation_max_deg - lidar.elevation_min_deg) * static_cast<double>(beam) /
                           std::max(lidar.beams - 1, 1)) * M_PI / 180.0;
    const double a = 2 * M_PI * static_cast<double>(az) / lidar.azimuths;
    d = {std::cos(el) * std::cos(a), std::cos(el) * std::sin(a), std::sin(el)};
    o = lidar.origin;
  });
}

SnapshotLabels label_snapshot(const std::vector<Primitive>& primitives, const GroundMap& ground,
                              const RigidTransform& ego2world, const VoxelGrid& grid,
                              const std::vector<Camera>& cameras, int camera_stride, const LidarModel& lidar) {
  SnapshotLabels out;
  out.semantics = voxelize(primitives, ground, ego2world, grid);
  out.camera = camera_visibility(grid, out.semantics, cameras, camera_stride);
  out.infov = in_field_of_view(grid, cameras);
  out.lidar = lidar_visibility(grid, out.semantics, lidar);
  return out;
}

}  // namespace cvtocc::synth
