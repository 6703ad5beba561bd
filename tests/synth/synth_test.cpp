#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <set>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/data/dataset_stats.h"
#include "cvtocc/data/occ_labels.h"
#include "cvtocc/data/png_reader.h"
#include "cvtocc/data/sample_loader.h"
#include "cvtocc/synth/camera_rig.h"
#include "cvtocc/synth/occupancy_labels.h"
#include "cvtocc/synth/renderer.h"
#include "cvtocc/synth/scene_generator.h"
#include "cvtocc/synth/synthetic_dataset.h"
#include "../test_util.h"

namespace cvtocc::synth {
namespace {

Primitive make_box(const Vec3& c, const Vec3& half, double yaw, uint8_t cls) {
  Primitive p;
  p.shape = Shape::Box;
  p.centre = c;
  p.half = half;
  p.yaw = yaw;
  p.cls = cls;
  return p;
}

TEST(Voxelize, ExactVoxelisationOfAKnownBox) {
  GridConfig g;
  g.point_cloud_range = {0, 0, -1, 4, 4, 3};
  g.voxel_size = {1, 1, 1};
  const VoxelGrid grid(g);
  // x in [1, 2], y in [0.5, 2.5], z in [0.5, 1.5]: touching faces do not count.
  const auto sem = voxelize({make_box({1.5, 1.5, 1.0}, {0.5, 1.0, 0.5}, 0.0, kVehicle)}, GroundMap(), RigidTransform(), grid);
  ASSERT_EQ(sem.sizes(), (std::vector<int64_t>{4, 4, 4}));
  EXPECT_EQ((sem == kVehicle).sum().item<int64_t>(), 6);
  for (int j = 0; j < 3; ++j)
    for (int k = 1; k <= 2; ++k) EXPECT_EQ(sem[1][j][k].item<int>(), kVehicle) << j << " " << k;
  EXPECT_NE(sem[1][3][1].item<int>(), kVehicle);
  EXPECT_NE(sem[0][0][1].item<int>(), kVehicle);
  // The ground surface z = 0 is the bottom of layer 1: its free voxels take the ground class, nothing else does.
  EXPECT_EQ((sem.select(2, 0) == kFree).sum().item<int64_t>(), 16);
  EXPECT_EQ((sem.select(2, 3) == kFree).sum().item<int64_t>(), 16);
  EXPECT_EQ((sem.select(2, 1) == kFree).sum().item<int64_t>(), 0);
  // Higher-priority classes win overlaps (a pole inside a tree crown stays a pole).
  Primitive pole;
  pole.shape = Shape::Cylinder;
  pole.cls = kPole;
  pole.centre = {1.5, 1.5, 0.0};
  pole.half = {0.1, 0.1, 2.5};
  const auto both = voxelize({make_box({1.5, 1.5, 1.0}, {0.5, 1.0, 0.5}, 0.0, kBuilding), pole}, GroundMap(), RigidTransform(), grid);
  EXPECT_EQ(both[1][1][1].item<int>(), kPole);
  EXPECT_EQ(both[1][0][1].item<int>(), kBuilding);
}

TEST(Voxelize, RotatedBoxAndEgoFrame) {
  GridConfig g;
  g.point_cloud_range = {-4, -4, -1, 4, 4, 3};
  g.voxel_size = {0.5, 0.5, 0.5};
  const VoxelGrid grid(g);
  // A box at world (11, 5) seen from an ego at (10, 5) facing +y: it lies 1 m to the ego's right (ego -y).
  const RigidTransform ego2world = RigidTransform::from_yaw(M_PI / 2, {10, 5, 0});
  const auto sem = voxelize({make_box({11, 5, 1}, {0.2, 0.2, 0.2}, 0.3, kSign)}, GroundMap(), ego2world, grid);
  const auto idx = grid.index_of({0.0, -1.0, 1.0});
  ASSERT_TRUE(idx.has_value());
  EXPECT_EQ(sem[idx->i][idx->j][idx->k].item<int>(), kSign);
  EXPECT_GT((sem == kSign).sum().item<int64_t>(), 0);
  EXPECT_LE((sem == kSign).sum().item<int64_t>(), 8);
}

TEST(Visibility, AVoxelBehindAWallIsNotCameraVisible) {
  GridConfig g;
  g.point_cloud_range = {-10, -10, -1, 10, 10, 3};
  g.voxel_size = {1, 1, 1};
  const VoxelGrid grid(g);
  const auto sem = voxelize({make_box({5.5, 0, 1.5}, {0.5, 8, 1.5}, 0.0, kBuilding)}, GroundMap(), RigidTransform(), grid);
  const Camera cam = make_camera("FRONT", 0.0, 0.0, {0, 0, 1.5}, 60.0, 64, 48);
  const auto vis = camera_visibility(grid, sem, {cam}, 1);
  const auto at = [&](double x, double y, double z) {
    const auto i = grid.index_of({x, y, z});
    return vis[i->i][i->j][i->k].item<bool>();
  };
  EXPECT_TRUE(at(3.5, 0.5, 1.5));   // free, in front of the wall
  EXPECT_TRUE(at(5.5, 0.5, 1.5));   // the wall's face: the first occupied voxel is visible
  EXPECT_FALSE(at(6.5, 0.5, 1.5));  // inside / behind the wall
  EXPECT_FALSE(at(8.5, 0.5, 1.5));
  EXPECT_FALSE(at(-3.5, 0.5, 1.5)); // behind the camera
  // The same with a thread count of 1: the union does not depend on scheduling.
  const int threads = at::get_num_threads();
  at::set_num_threads(1);
  EXPECT_TRUE(torch::equal(camera_visibility(grid, sem, {cam}, 1), vis));
  at::set_num_threads(threads);
}

TEST(Visibility, FieldOfViewOfTheFrontRig) {
  const VoxelGrid grid;
  const auto rig = make_rig(RigKind::Waymo5, 192, 128);
  const auto fov = in_field_of_view(grid, rig);
  const auto at = [&](double x, double y, double z) {
    const auto i = grid.index_of({x, y, z});
    return fov[i->i][i->j][i->k].item<bool>();
  };
  EXPECT_FALSE(at(-20, 0, 1));  // behind the ego: outside the front rig's infov
  EXPECT_TRUE(at(20, 0, 1));
  EXPECT_TRUE(at(0.5, 15, 1.5));  // side camera
  const auto nus = in_field_of_view(grid, make_rig(RigKind::Nuscenes6, 160, 90));
  const auto i = grid.index_of({-20, 0, 1});
  EXPECT_TRUE(nus[i->i][i->j][i->k].item<bool>());  // the 360° rig sees behind
}

TEST(SceneGenerator, EgoPosesFollowThePlannedSpeeds) {
  for (auto profile : {SpeedProfile::StopAndGo, SpeedProfile::Urban, SpeedProfile::Fast}) {
    SceneSpec spec;
    spec.seed = 3;
    spec.frames = 30;
    spec.profile = profile;
    const auto scene = generate_scene(spec);
    ASSERT_EQ(scene.ego2world.size(), 30u);
    ASSERT_EQ(scene.speeds.size(), 29u);
    double net = 0;
    for (size_t k = 0; k + 1 < scene.ego2world.size(); ++k) {
      const double step = (scene.ego2world[k + 1].translation() - scene.ego2world[k].translation()).norm();
      EXPECT_NEAR(step, scene.speeds[k] * 0.1, 0.01 * scene.speeds[k] * 0.1 + 1e-6) << k;
    }
    net = (scene.ego2world.back().translation() - scene.ego2world.front().translation()).norm() / 30.0;
    if (profile == SpeedProfile::Fast) { EXPECT_GT(net, 1.0); }  // the paper's fast half: > 1 m per frame
    if (profile != SpeedProfile::Fast) { EXPECT_LT(net, 1.0); }
  }
}

// The parallax world (docs/results.md §4): no primitive touches the ground or leaves the labelled band, there
// is no traffic, the classes are the six of FloatingObjects, an object's size grows with its lateral distance
// (its angular size does not: near and far objects have the same median size / distance) and so does its
// texture scale; the world's other worlds are untouched (the same scene without the flag has buildings).
TEST(SceneGenerator, ParallaxWorldFloatsObjectsOfDistanceFreeAngularSize) {
  SceneSpec spec;
  spec.seed = 5;
  spec.frames = 40;
  spec.floating_world = true;
  const auto scene = generate_scene(spec);
  EXPECT_TRUE(scene.world.agents.empty());
  ASSERT_GT(scene.world.statics.size(), 100u);
  const std::set<uint8_t> allowed = {kVehicle, kBuilding, kVegetation, kTreeTrunk, kConstructionCone, kGeneralObject};
  std::vector<double> near_ratio, far_ratio, texture_per_metre;
  const Street& main = scene.world.streets[0];
  for (const auto& p : scene.world.statics) {
    EXPECT_GE(p.z_min(), spec.floating.low - 1e-9);
    EXPECT_LE(p.z_max(), spec.floating.high + 1e-9);
    EXPECT_TRUE(allowed.count(p.cls)) << int(p.cls);
    // Lateral distance from the ego's lane: the nearest street sample's offset.
    double best = 1e18, lateral = 0;
    for (size_t i = 0; i < main.x.size(); ++i) {
      const double dx = p.centre.x - main.x[i], dy = p.centre.y - main.y[i], d2 = dx * dx + dy * dy;
      if (d2 < best) {
        best = d2;
        lateral = -std::sin(main.heading[i]) * dx + std::cos(main.heading[i]) * dy;
      }
    }
    const double range = std::abs(lateral + main.lane_width / 2);
    const double size = std::max(p.half.x, p.half.y);
    if (range < 15 && size > 0.1) near_ratio.push_back(size / range);
    if (range > 25 && size < spec.floating.max_half_xy) far_ratio.push_back(size / range);
    texture_per_metre.push_back(p.texture_scale / range);
  }
  const auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
  };
  ASSERT_GT(near_ratio.size(), 20u);
  ASSERT_GT(far_ratio.size(), 20u);
  EXPECT_NEAR(median(near_ratio) / median(far_ratio), 1.0, 0.3);
  for (double t : texture_per_metre) {
    EXPECT_GT(t, 0.1 * 0.7 - 0.02);
    EXPECT_LT(t, 0.1 * 1.4 + 0.02);
  }
  // Its labels: objects occupy only the band's layers, the layer under the band stays free, the ground layer
  // keeps its ground classes.
  GridConfig g;
  g.voxel_size = {1.6, 1.6, 0.8};
  const VoxelGrid grid(g);
  const auto sem = voxelize(scene.world.primitives_at(0), scene.world.ground, scene.ego2world[0], grid);
  const auto below_band = sem.select(2, 2);  // [0.6, 1.4] m
  EXPECT_TRUE(torch::all(below_band == kFree).item<bool>());
  const auto ground = sem.select(2, 1);      // [-0.2, 0.6] m
  EXPECT_TRUE(torch::all((ground == kRoad) | (ground == kWalkable) | (ground == kVegetation)).item<bool>());
  int64_t objects = 0;
  for (uint8_t c : allowed) objects += (sem.slice(2, 3) == c).sum().item<int64_t>();
  EXPECT_GT(objects, 100);
  spec.floating_world = false;
  bool buildings = false;
  for (const auto& p : generate_scene(spec).world.statics) buildings = buildings || p.cls == kBuilding;
  EXPECT_TRUE(buildings);
}

// A texture scaled by 2 is the default texture at twice the size, bit for bit (the parallax world's objects
// keep an angular texture frequency; texture_scale 1 is exactly the default texture of the other worlds).
TEST(Renderer, TextureScaleStretchesTheTextureExactly) {
  for (auto m : {Material::Plain, Material::Metal, Material::Foliage, Material::Facade, Material::Bark,
                 Material::Cone}) {
    Primitive p = make_box({0, 0, 0}, {1.5, 1.25, 2.0}, 0, kBuilding);
    p.material = m;
    p.color = {0.6, 0.4, 0.3};
    p.seed = 1234;
    Primitive q = p;
    q.half = {3.0, 2.5, 4.0};
    q.texture_scale = 2.0;
    for (int i = 0; i < 200; ++i) {
      // Points on the x faces and the y faces (the facade tells the faces apart).
      const double a = std::fmod(i * 0.37, 2.5) - 1.25, b = std::fmod(i * 0.61, 4.0) - 2.0;
      const Vec3 on_x{i % 2 ? 1.5 : -1.5, a, b}, on_y{std::fmod(i * 0.53, 3.0) - 1.5, i % 2 ? 1.25 : -1.25, b};
      for (const Vec3& l : {on_x, on_y}) {
        const Vec3 x1 = material_albedo(p, l), x2 = material_albedo(q, {2 * l.x, 2 * l.y, 2 * l.z});
        EXPECT_TRUE(x1 == x2) << static_cast<int>(m) << " at " << l;
      }
    }
  }
}

TEST(Renderer, ReprojectionConsistency) {
  SceneSpec spec;
  spec.seed = 11;
  spec.frames = 6;
  spec.profile = SpeedProfile::Urban;
  const auto scene = generate_scene(spec);
  const Camera cam = make_rig(RigKind::Waymo5, 320, 213)[0];
  auto view_at = [&](int k) {
    RenderView v;
    v.intrinsics = cam.intrinsics;
    v.sensor2world = scene.ego2world[static_cast<size_t>(k)] * cam.sensor2ego;
    v.width = static_cast<int>(cam.width);
    v.height = static_cast<int>(cam.height);
    return v;
  };
  const SceneIndex i0(scene.world.primitives_at(0.0)), i5(scene.world.primitives_at(0.5));
  const RenderView v0 = view_at(0), v5 = view_at(5);
  const auto r0 = render(scene.world, i0, v0, true), r5 = render(scene.world, i5, v5, true);
  const Mat4 world2img5 = cam.intrinsics * v5.sensor2world.inverse().matrix();
  int tested = 0, consistent = 0;
  double colour_err = 0;
  for (int y = 2; y < v0.height; y += 7) {
    for (int x = 3; x < v0.width; x += 7) {
      const float depth = r0.depth.at<float>(y, x);
      if (depth <= 0 || depth > 60) continue;
      // Back-project pixel (x, y) of frame 0 to the world, then into frame 5.
      const Vec3 pc{(x + 0.5 - cam.intrinsics(0, 2)) / cam.intrinsics(0, 0) * depth,
                    (y + 0.5 - cam.intrinsics(1, 2)) / cam.intrinsics(1, 1) * depth, depth};
      const Vec3 pw = v0.sensor2world.apply(pc);
      const auto pr = project_point(world2img5, pw, v5.width, v5.height);
      if (!pr.in_image) continue;
      ++tested;
      const int u = static_cast<int>(pr.u), v = static_cast<int>(pr.v);
      const float d5 = r5.depth.at<float>(v, u);
      if (std::abs(d5 - pr.depth) < 0.03 * pr.depth + 0.15) {
        ++consistent;
        const auto a = r0.bgr.at<cv::Vec3b>(y, x), b = r5.bgr.at<cv::Vec3b>(v, u);
        colour_err += (std::abs(a[0] - b[0]) + std::abs(a[1] - b[1]) + std::abs(a[2] - b[2])) / 3.0;
      }
    }
  }
  ASSERT_GT(tested, 200);
  // Moving agents and disocclusions account for the rest.
  EXPECT_GT(consistent, 0.8 * tested) << consistent << " of " << tested;
  EXPECT_LT(colour_err / consistent, 25.0);
}

TEST(SyntheticDataset, TinyDatasetIsCompleteDeterministicAndReadable) {
  const auto dir = test::temp_dir();
  SynthOptions o;
  o.preset = synth_preset("tiny");
  o.scenes = 4;
  o.frames = 6;
  o.seed = 5;
  o.out = dir / "a";
  o.preview = true;
  const int threads = at::get_num_threads();
  at::set_num_threads(2);
  generate_synthetic_dataset(o);
  at::set_num_threads(1);
  o.out = dir / "b";
  o.preview = false;
  generate_synthetic_dataset(o);
  at::set_num_threads(threads);
  // Same seed, same bytes, whatever the thread count.
  const Manifest m = load_manifest(dir / "a");
  EXPECT_EQ(read_text_file(dir / "a/manifest.json"), read_text_file(dir / "b/manifest.json"));
  for (const auto& s : m.scenes)
    for (const auto& f : s.frames) {
      EXPECT_EQ(read_text_file(dir / "a" / f.label), read_text_file(dir / "b" / f.label));
      for (const auto& c : f.cameras) EXPECT_EQ(read_text_file(dir / "a" / c.image), read_text_file(dir / "b" / c.image));
    }
  EXPECT_TRUE(std::filesystem::exists(dir / "a/preview/000_000.png"));
  EXPECT_EQ(m.scenes_of("train").size(), 3u);
  EXPECT_EQ(m.scenes_of("val").size(), 1u);
  EXPECT_EQ(m.cameras, (std::vector<std::string>{"FRONT", "FRONT_LEFT", "SIDE_LEFT", "FRONT_RIGHT", "SIDE_RIGHT"}));
  // Every file referenced is sound (what inspect-data --check does).
  EXPECT_TRUE(check_dataset_files(m, "", MaskPolicy{}).empty());
  // All 15 Occ3D-Waymo classes occur in valid voxels.
  const auto stats = compute_dataset_stats(m, "", MaskPolicy{}, true);
  for (int c = 0; c < 15; ++c) EXPECT_GT(stats.class_counts[static_cast<size_t>(c)], 0) << m.classes[static_cast<size_t>(c)];
  // Images carry texture: spread and fine detail.
  for (const auto& c : m.scenes[0].frames[0].cameras) {
    cv::Mat img;
    cv::cvtColor(read_png_bgr(dir / "a" / c.image), img, cv::COLOR_BGR2GRAY);
    cv::Scalar mean, stdev;
    cv::meanStdDev(img, mean, stdev);
    EXPECT_GT(stdev[0], 15.0) << c.image;
    cv::Mat lap;
    cv::Laplacian(img, lap, CV_64F);
    cv::meanStdDev(lap, mean, stdev);
    EXPECT_GT(stdev[0] * stdev[0], 50.0) << c.image;
  }
  // The data layer turns it into samples.
  auto shared = std::make_shared<const Manifest>(m);
  const SampleLoader loader(shared, "train", DataConfig{}, SampleMode::Train, 0);
  const Sample s = loader.load(3);
  EXPECT_EQ(s.images.sizes(), (std::vector<int64_t>{1, 5, 3, 64, 96}));
  EXPECT_EQ(s.semantics.sizes(), (std::vector<int64_t>{50, 50, 8}));
}

TEST(SyntheticDataset, RefusesToOverwriteAndLeavesNothingHalfWritten) {
  const auto dir = test::temp_dir();
  std::filesystem::create_directories(dir / "out");
  write_text_atomically(dir / "out/keep.txt", "x");
  SynthOptions o;
  o.preset = synth_preset("tiny");
  o.scenes = 1;
  o.frames = 1;
  o.out = dir / "out";
  const std::string msg = test::error_message([&] { generate_synthetic_dataset(o); });
  EXPECT_NE(msg.find("exists and is not empty (pass --force to replace it)"), std::string::npos) << msg;
  EXPECT_TRUE(std::filesystem::exists(dir / "out/keep.txt"));
  EXPECT_THROW(synth_preset("kitti"), cvtocc::Error);
  size_t n = 0;
  for ([[maybe_unused]] const auto& e : std::filesystem::directory_iterator(dir)) ++n;
  EXPECT_EQ(n, 1u);  // no .partial folder left behind
}

}  // namespace
}  // namespace cvtocc::synth
