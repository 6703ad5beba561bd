// RayIoU (eval/ray_iou.h): hand-worked grids, the DDA against an exhaustive and a marching reference, the
// origins' rules, and the evaluator's independence of the order of frames on disk.
#include <algorithm>
#include <cmath>
#include <random>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/core/error.h"
#include "cvtocc/eval/occupancy_metrics.h"
#include "cvtocc/eval/ray_iou.h"

namespace cvtocc {
namespace {

constexpr int64_t kFree = 15;  // Waymo training label space: 16 classes, free last

// A corridor along +x: x in [0, 20), y in [-4, 4), z in [0, 4) at 0.5 m.
VoxelGrid corridor() {
  GridConfig g;
  g.point_cloud_range = {0, -4, 0, 20, 4, 4};
  g.voxel_size = {0.5, 0.5, 0.5};
  return VoxelGrid(g);
}

torch::Tensor empty_volume(const VoxelGrid& g) {
  return torch::full({g.size_x(), g.size_y(), g.size_z()}, kFree, torch::kUInt8);
}

// A wall of `cls` filling the slab x in [x0, x0 + 0.5).
void add_wall(torch::Tensor& v, const VoxelGrid& g, double x0, int64_t cls) {
  const auto i = static_cast<int64_t>((x0 - g.range()[0]) / g.voxel_size()[0]);
  v.select(0, i).fill_(cls);
}

RayProtocol protocol(std::vector<double> thresholds = {1, 2, 4}) {
  RayProtocol p;
  p.sensor = "custom";
  p.thresholds = std::move(thresholds);
  p.field_of_view_only = false;
  return p;
}

TEST(RayIou, PitchSeriesIsSparseOccs) {
  // nuScenes: 10 pitches from -45 deg ever closer together, extended by the last step until >= 0.21 rad.
  const auto nus = ray_pitches(0.21);
  ASSERT_EQ(nus.size(), 39u);
  EXPECT_DOUBLE_EQ(nus[0], -M_PI / 4);
  EXPECT_NEAR(nus[1], -(M_PI / 2 - std::atan(2.0)), 1e-15);
  const double step = nus[9] - nus[8];
  for (size_t k = 10; k < nus.size(); ++k) EXPECT_NEAR(nus[k] - nus[k - 1], step, 1e-12);
  EXPECT_LT(nus[37], 0.21);
  EXPECT_GE(nus[38], 0.21);
  EXPECT_EQ(ray_directions(nus).size(), 39u * 360u);  // SparseOcc's 14,040 rays per origin
  // Waymo: the top LiDAR reaches +2.4 deg above the horizon.
  const auto waymo = ray_pitches(2.4 * M_PI / 180);
  EXPECT_EQ(waymo.size(), 23u);
  EXPECT_GE(waymo.back(), 2.4 * M_PI / 180);
  for (const auto& d : ray_directions(waymo)) EXPECT_NEAR(d.norm(), 1.0, 1e-12);
  const auto dirs = ray_directions({0.0});
  EXPECT_NEAR(dirs[90].y, 1.0, 1e-12);  // azimuth 90 deg is +y (left)
  EXPECT_NEAR(dirs[0].x, 1.0, 1e-12);
}

TEST(RayIou, WallAtAKnownDistance) {
  const auto g = corridor();
  auto v = empty_volume(g);
  add_wall(v, g, 10.0, 3);
  const uint8_t* p = v.data_ptr<uint8_t>();
  const RayHit h = cast_ray(g, p, kFree, {2.0, 0.1, 2.1}, {1, 0, 0});
  EXPECT_EQ(h.label, 3);
  EXPECT_NEAR(h.depth, 8.0, 1e-12);  // the ray enters the wall at x = 10
  // At 45 deg in the x-z plane from (2, 0.1, 0.1) the ray leaves through the top (z = 4) at x = 5.9.
  const double s = std::sqrt(0.5);
  const RayHit up = cast_ray(g, p, kFree, {2.0, 0.1, 0.1}, {s, 0, s});
  EXPECT_EQ(up.label, kFree);
  EXPECT_EQ(up.voxel, -1);
  EXPECT_NEAR(up.depth, 3.9 / s, 1e-9);
  // An origin outside the grid enters it first: from x = -3 the wall is 13 m away.
  EXPECT_NEAR(cast_ray(g, p, kFree, {-3.0, 0.1, 2.1}, {1, 0, 0}).depth, 13.0, 1e-12);
  // Backwards, the ray leaves the grid at x = 0 without a hit.
  const RayHit back = cast_ray(g, p, kFree, {2.0, 0.1, 2.1}, {-1, 0, 0});
  EXPECT_EQ(back.label, kFree);
  EXPECT_NEAR(back.depth, 2.0, 1e-12);
  // A ray that never meets the grid.
  EXPECT_EQ(cast_ray(g, p, kFree, {2.0, 0.1, 9.0}, {1, 0, 0}).depth, 0.0);
}

TEST(RayIou, BoundariesEdgesAndCorners) {
  const auto g = corridor();
  const auto at = [&](double x, double y, double z) {  // the voxel holding (x, y, z)
    return g.linear_index(*g.index_of({x, y, z}));
  };
  auto v = empty_volume(g);
  auto* p = v.data_ptr<uint8_t>();
  // An origin on the boundary y = 0 heading to -y starts in the cell below it: the occupied cell above is
  // touched at one point only (the current frame's sensor sits on such a boundary on the default grids).
  p[at(2.2, 0.2, 2.2)] = 4;
  p[at(2.2, -1.8, 2.2)] = 5;
  const Vec3 o{2.2, 0.0, 2.2};
  const RayHit down = cast_ray(g, p, kFree, o, {0, -1, 0});
  EXPECT_EQ(down.label, 5);
  EXPECT_NEAR(down.depth, 1.5, 1e-12);
  EXPECT_EQ(cast_ray_reference(g, p, kFree, o, {0, -1, 0}).voxel, down.voxel);
  EXPECT_EQ(cast_ray(g, p, kFree, o, {0, 1, 0}).label, 4);  // heading up it is in the cell at once
  EXPECT_EQ(cast_ray(g, p, kFree, o, {0, 1, 0}).depth, 0.0);
  // Through a corner: the two cells beside the diagonal are touched at a point, the ray goes on diagonally.
  auto w = empty_volume(g);
  auto* q = w.data_ptr<uint8_t>();
  q[at(2.7, 0.2, 2.2)] = 6;  // beside the corner (2.5, 0.5)
  q[at(2.2, 0.7, 2.2)] = 6;
  q[at(2.7, 0.7, 2.2)] = 7;  // diagonal
  const double s = std::sqrt(0.5);
  const Vec3 corner_o{2.0, 0.0, 2.2}, diag{s, s, 0};
  const RayHit hit = cast_ray(g, q, kFree, corner_o, diag);
  const RayHit ref = cast_ray_reference(g, q, kFree, corner_o, diag);
  EXPECT_EQ(hit.label, 7);
  EXPECT_EQ(hit.voxel, ref.voxel);
  EXPECT_NEAR(hit.depth, 0.5 / s, 1e-12);
}

TEST(RayIou, DepthOffByOneAndAHalfMetresCountsAtTwoAndFourNotOne) {
  const auto g = corridor();
  auto gt = empty_volume(g), pred = empty_volume(g);
  add_wall(gt, g, 10.0, 3);
  add_wall(pred, g, 11.5, 3);
  const std::vector<Vec3> origins{{2.0, 0.1, 2.1}}, dirs{{1, 0, 0}};
  const auto c = ray_counts(g, gt, pred, {}, 16, kFree, origins, dirs, protocol());
  EXPECT_EQ(c.rays, 1);
  EXPECT_EQ(c.gt[3], 1);
  EXPECT_EQ(c.pred[3], 1);
  EXPECT_EQ(c.tp[0][3], 0);  // |9.5 - 8| = 1.5 >= 1
  EXPECT_EQ(c.tp[1][3], 1);
  EXPECT_EQ(c.tp[2][3], 1);
  const auto s = ray_iou_scores(c, {3});
  EXPECT_DOUBLE_EQ(s.iou[0][3], 0.0);  // 0 / (1 + 1 - 0)
  EXPECT_DOUBLE_EQ(s.iou[1][3], 1.0);  // 1 / (1 + 1 - 1)
  EXPECT_DOUBLE_EQ(s.iou[2][3], 1.0);
  EXPECT_DOUBLE_EQ(s.rayiou, 2.0 / 3.0);
  EXPECT_TRUE(std::isnan(s.iou[0][4]));  // no ray of class 4 anywhere
}

TEST(RayIou, ClassMismatchAndEmptyPrediction) {
  const auto g = corridor();
  auto gt = empty_volume(g), pred = empty_volume(g);
  add_wall(gt, g, 10.0, 3);
  add_wall(pred, g, 10.0, 5);  // the right place, the wrong class
  const std::vector<Vec3> origins{{2.0, 0.1, 2.1}}, dirs{{1, 0, 0}};
  const auto c = ray_counts(g, gt, pred, {}, 16, kFree, origins, dirs, protocol());
  EXPECT_EQ(c.gt[3], 1);
  EXPECT_EQ(c.pred[5], 1);
  EXPECT_EQ(c.tp[2][3] + c.tp[2][5], 0);
  const auto s = ray_iou_scores(c, {3, 5});
  EXPECT_DOUBLE_EQ(s.iou[2][3], 0.0);
  EXPECT_DOUBLE_EQ(s.iou[2][5], 0.0);  // a false positive of class 5: 0 / (0 + 1 - 0)
  // An empty prediction: the ray still counts (the ground truth hits), its predicted class is free.
  const auto e = ray_counts(g, gt, empty_volume(g), {}, 16, kFree, origins, dirs, protocol());
  EXPECT_EQ(e.rays, 1);
  EXPECT_EQ(e.pred[kFree], 1);
  EXPECT_DOUBLE_EQ(ray_iou_scores(e, {3}).iou[0][3], 0.0);
  // A ray whose ground truth hits nothing is dropped, whatever the prediction says.
  const std::vector<Vec3> back{{-1, 0, 0}};
  auto behind = pred.clone();
  behind.select(0, 0).fill_(7);
  const auto d = ray_counts(g, gt, behind, {}, 16, kFree, origins, back, protocol());
  EXPECT_EQ(d.rays, 0);
  EXPECT_EQ(d.pred[7], 0);
  EXPECT_TRUE(std::isnan(ray_iou_scores(d, {3, 7}).rayiou));
  // The field of view: a hit outside it drops the ray.
  auto p = protocol();
  p.field_of_view_only = true;
  const auto none_seen = torch::zeros({g.size_x(), g.size_y(), g.size_z()}, torch::kBool);
  EXPECT_EQ(ray_counts(g, gt, pred, none_seen, 16, kFree, origins, dirs, p).rays, 0);
  EXPECT_EQ(ray_counts(g, gt, pred, none_seen.logical_not(), 16, kFree, origins, dirs, p).rays, 1);
  // Labels outside the class range are refused.
  auto bad = pred.clone();
  bad[0][0][0] = 200;
  EXPECT_THROW(ray_counts(g, gt, bad, {}, 16, kFree, origins, dirs, protocol()), Error);
}

// Random grids (anisotropic voxels, an offset range), random origins inside and outside, random and
// axis-parallel directions.
struct RandomRays {
  VoxelGrid grid;
  torch::Tensor volume;
  std::vector<Vec3> origins, dirs;
};

// `in_plane`: axis-parallel and horizontal rays may also start on a cell boundary, so that some run inside a
// boundary plane (between two cells; which one holds the ray is the half-open convention's choice).
RandomRays random_rays(uint64_t seed, int64_t rays, double occupancy, bool in_plane = true) {
  GridConfig cfg;
  cfg.point_cloud_range = {-3.2, -2.0, -1.0, 3.2, 2.8, 1.4};
  cfg.voxel_size = {0.8, 0.6, 0.4};  // 8 x 8 x 6
  RandomRays r{VoxelGrid(cfg), {}, {}, {}};
  torch::manual_seed(seed);
  const auto dims = r.grid.dims();
  r.volume = torch::randint(0, kFree, {dims[0], dims[1], dims[2]}, torch::kUInt8);
  r.volume.masked_fill_(torch::rand({dims[0], dims[1], dims[2]}) > occupancy, kFree);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  for (int64_t n = 0; n < rays; ++n) {
    Vec3 o{u(rng) * 5, u(rng) * 4, u(rng) * 2.5};
    Vec3 d{u(rng), u(rng), u(rng)};
    if (n % 7 == 0) {  // along one axis
      const double sign = u(rng) > 0 ? 1 : -1;
      d = n % 3 == 0 ? Vec3{sign, 0, 0} : n % 3 == 1 ? Vec3{0, sign, 0} : Vec3{0, 0, sign};
    }
    if (n % 11 == 0) d.z = 0;  // horizontal rays
    if (d.norm() < 1e-3) d = {1, 0, 0};
    if (n % 5 == 0 && (in_plane || (n % 7 != 0 && n % 11 != 0))) {  // an origin on a boundary, edge or corner
      const auto snap = [](double x, double lo, double size) { return lo + size * std::round((x - lo) / size); };
      o.x = snap(o.x, -3.2, 0.8);
      if (n % 10 == 0) o.y = snap(o.y, -2.0, 0.6);
      if (n % 20 == 0) o.z = snap(o.z, -1.0, 0.4);
    }
    r.origins.push_back(o);
    r.dirs.push_back(d * (1.0 / d.norm()));
  }
  return r;
}

TEST(RayIou, DdaEqualsTheExhaustiveReferenceOnRandomGrids) {
  int64_t hits = 0;
  for (uint64_t seed : {1, 2, 3}) {
    for (double occupancy : {0.05, 0.3}) {
      const auto r = random_rays(seed, 600, occupancy);
      const uint8_t* p = r.volume.data_ptr<uint8_t>();
      for (size_t n = 0; n < r.origins.size(); ++n) {
        const RayHit fast = cast_ray(r.grid, p, kFree, r.origins[n], r.dirs[n]);
        const RayHit ref = cast_ray_reference(r.grid, p, kFree, r.origins[n], r.dirs[n]);
        ASSERT_EQ(fast.voxel, ref.voxel) << "seed " << seed << " ray " << n;
        ASSERT_EQ(fast.label, ref.label);
        ASSERT_NEAR(fast.depth, ref.depth, 1e-9);
        hits += fast.voxel >= 0;
      }
    }
  }
  EXPECT_GT(hits, 500);  // of 3600 rays: the comparison is not one of misses only
}

TEST(RayIou, DdaAgreesWithADenseRayMarch) {
  const double step = 1e-3;
  int64_t grazed = 0, compared = 0;
  for (uint64_t seed : {4, 5}) {
    const auto r = random_rays(seed, 400, 0.2, /*in_plane=*/false);  // the march samples by floor alone
    const uint8_t* p = r.volume.data_ptr<uint8_t>();
    for (size_t n = 0; n < r.origins.size(); ++n) {
      const RayHit fast = cast_ray(r.grid, p, kFree, r.origins[n], r.dirs[n]);
      const RayHit march = march_ray(r.grid, p, kFree, r.origins[n], r.dirs[n], step);
      ++compared;
      if (fast.voxel != march.voxel) {
        // The march may step over a voxel the ray only grazes; nothing else may differ.
        ASSERT_GE(fast.voxel, 0) << "ray " << n;
        ASSERT_LT(ray_chord(r.grid, fast.voxel, r.origins[n], r.dirs[n]), 2 * step) << "ray " << n;
        ++grazed;
        continue;
      }
      ASSERT_EQ(fast.label, march.label);
      ASSERT_NEAR(fast.depth, march.depth, step + 1e-9);
    }
  }
  EXPECT_LT(grazed, compared / 100);
}

Scene straight_scene(int frames, double metres_per_frame) {
  Scene s;
  s.name = "straight";
  s.split = "val";
  for (int i = 0; i < frames; ++i) {
    Frame f;
    f.index = i;
    f.timestamp_us = 1000000 + 100000 * i;
    f.ego2global = RigidTransform::from_yaw(0.3, {100.0 + metres_per_frame * i * std::cos(0.3),
                                                  -50.0 + metres_per_frame * i * std::sin(0.3), 0.0});
    s.frames.push_back(f);
  }
  return s;
}

TEST(RayIou, OriginsAreTheScenesSensorPositionsKeptInTheGridAndThinnedLikeNumpy) {
  const VoxelGrid grid{GridConfig{}};  // the Occ3D grid: |x|, |y| < 40
  RayProtocol p = protocol();
  p.sensor_offset = {1.43, 0.0, 2.184};
  const Scene s = straight_scene(20, 5.0);  // driving along its own x axis at 5 m per frame
  // Frame 10's ego frame: frame i's sensor at x = 5 (i - 10) + 1.43; kept where |x| < 39: frames 2..17.
  const auto all = [&] {
    RayProtocol q = p;
    q.max_origins = 100;
    return ray_origins(s, 10, grid, q);
  }();
  ASSERT_EQ(all.size(), 16u);
  EXPECT_NEAR(all.front().x, 5 * (2 - 10) + 1.43, 1e-9);
  EXPECT_NEAR(all.back().x, 5 * (17 - 10) + 1.43, 1e-9);
  for (const auto& o : all) {
    EXPECT_NEAR(o.y, 0.0, 1e-9);
    EXPECT_NEAR(o.z, 2.184, 1e-9);
  }
  EXPECT_EQ(all[8], p.sensor_offset);  // the current frame's own sensor, exactly
  // Eight of them: np.round(np.linspace(0, 15, 8)) = 0, 2, 4, 6, 9, 11, 13, 15 -> frames 2, 4, 6, 8, 11, 13, 15, 17.
  const auto eight = ray_origins(s, 10, grid, p);
  ASSERT_EQ(eight.size(), 8u);
  const int frames[] = {2, 4, 6, 8, 11, 13, 15, 17};
  for (size_t k = 0; k < 8; ++k) EXPECT_NEAR(eight[k].x, 5.0 * (frames[k] - 10) + 1.43, 1e-9) << k;
  // The order of frames on disk does not matter.
  Scene shuffled = s;
  std::mt19937 rng(7);
  std::shuffle(shuffled.frames.begin(), shuffled.frames.end(), rng);
  const auto again = ray_origins(shuffled, 10, grid, p);
  ASSERT_EQ(again.size(), 8u);
  for (size_t k = 0; k < 8; ++k) EXPECT_EQ(again[k], eight[k]);
  // A short scene takes what exists; an unknown frame is an error.
  EXPECT_EQ(ray_origins(straight_scene(3, 5.0), 0, grid, p).size(), 3u);
  EXPECT_THROW(ray_origins(s, 99, grid, p), Error);
}

Manifest ray_manifest() {
  Manifest m;
  m.dataset = "ray-test";
  m.label_format = LabelFormat::Occ3dWaymo;
  m.classes = occ3d_waymo_classes();
  m.free_label = kFree;
  m.grid.point_cloud_range = {-8, -8, -1, 8, 8, 2.2};
  m.grid.voxel_size = {0.8, 0.8, 0.8};
  m.scenes.push_back(straight_scene(6, 0.7));
  m.scenes.back().name = "a";
  m.scenes.push_back(straight_scene(4, 1.5));
  m.scenes.back().name = "b";
  return m;
}

TEST(RayIou, EvaluatorScoresAPerfectPredictionOneAndIgnoresTheOrderOfFramesAndScenes) {
  const Manifest m = ray_manifest();
  const VoxelGrid grid(m.grid);
  RayIouConfig cfg;
  std::vector<torch::Tensor> gts, preds;
  torch::manual_seed(3);
  for (int n = 0; n < 10; ++n) {
    auto gt = torch::full({20, 20, 4}, kFree, torch::kUInt8);
    gt.select(2, 0).fill_(10);  // road on the lowest layer
    gt.masked_fill_(torch::rand({20, 20, 4}) < 0.03, n % 4);
    gts.push_back(gt);
    auto pred = gt.clone();
    pred.masked_fill_(torch::rand({20, 20, 4}) < 0.05, 2);
    preds.push_back(pred);
  }
  const auto classes = headline_classes(m.label_format, 16, kFree);
  // A perfect prediction: every class with a ray scores 1 at every threshold.
  RayIouEvaluator perfect(m, cfg);
  for (int n = 0; n < 6; ++n) perfect.add("a", n, gts[n], gts[n], {});
  const auto pj = perfect.json(classes);
  EXPECT_DOUBLE_EQ(pj["rayiou"].get<double>(), 1.0);
  EXPECT_GT(pj["rays"].get<int64_t>(), 1000);
  EXPECT_EQ(pj["protocol"]["sensor"], "waymo");
  // The same frames added in another order, from a manifest listing its scenes' frames in another order.
  RayIouEvaluator forward(m, cfg);
  for (int n = 0; n < 6; ++n) forward.add("a", n, gts[n], preds[n], {});
  for (int n = 0; n < 4; ++n) forward.add("b", n, gts[6 + n], preds[6 + n], {});
  Manifest shuffled = m;
  std::reverse(shuffled.scenes.begin(), shuffled.scenes.end());
  for (auto& s : shuffled.scenes) std::reverse(s.frames.begin(), s.frames.end());
  RayIouEvaluator backward(shuffled, cfg);
  for (int n = 3; n >= 0; --n) backward.add("b", n, gts[6 + n], preds[6 + n], {});
  for (int n = 5; n >= 0; --n) backward.add("a", n, gts[n], preds[n], {});
  EXPECT_EQ(forward.counts().gt, backward.counts().gt);
  EXPECT_EQ(forward.counts().pred, backward.counts().pred);
  EXPECT_EQ(forward.counts().tp, backward.counts().tp);
  EXPECT_EQ(forward.counts().origins, backward.counts().origins);
  const double ray = forward.json(classes)["rayiou"].get<double>();
  EXPECT_GT(ray, 0.0);
  EXPECT_LT(ray, 1.0);
  // The counts are exact integers summed over chunks: one thread gives the same.
  const int threads = at::get_num_threads();
  at::set_num_threads(1);
  RayIouEvaluator serial(m, cfg);
  for (int n = 0; n < 6; ++n) serial.add("a", n, gts[n], preds[n], {});
  for (int n = 0; n < 4; ++n) serial.add("b", n, gts[6 + n], preds[6 + n], {});
  at::set_num_threads(threads);
  EXPECT_EQ(serial.counts().tp, forward.counts().tp);
}

TEST(RayIou, ProtocolFollowsTheLabelFormatUnlessTold) {
  RayIouConfig cfg;
  EXPECT_EQ(ray_protocol(cfg, LabelFormat::Occ3dWaymo).sensor, "waymo");
  const auto nus = ray_protocol(cfg, LabelFormat::Occ3dNuscenes);
  EXPECT_EQ(nus.sensor, "nuscenes");
  EXPECT_DOUBLE_EQ(nus.pitch_max, 0.21);
  EXPECT_NEAR(nus.sensor_offset.z, 1.84023, 1e-12);
  cfg.sensor = RaySensor::Custom;
  cfg.sensor_offset = {0, 0, 2.0};
  cfg.pitch_max_deg = 10;
  const auto custom = ray_protocol(cfg, LabelFormat::Occ3dNuscenes);
  EXPECT_EQ(custom.sensor, "custom");
  EXPECT_DOUBLE_EQ(custom.sensor_offset.z, 2.0);
  EXPECT_NEAR(custom.pitch_max, 10 * M_PI / 180, 1e-15);
}

}  // namespace
}  // namespace cvtocc
