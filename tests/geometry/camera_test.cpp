#include "cvtocc/geometry/camera.h"

#include <gtest/gtest.h>

namespace cvtocc {
namespace {

/// A front camera 1.5 m ahead of and 1.6 m above the ego origin, optical axes (x right, y down, z forward):
/// camera z -> ego x, camera x -> ego -y, camera y -> ego -z.
Camera front_camera() {
  Camera c;
  c.name = "FRONT";
  c.intrinsics = Mat4::from_3x3({100, 0, 50, 0, 100, 40, 0, 0, 1});
  c.sensor2ego = RigidTransform({0, 0, 1, -1, 0, 0, 0, -1, 0}, {1.5, 0, 1.6});
  c.width = 100;
  c.height = 80;
  return c;
}

TEST(Camera, ProjectsKnownPoints) {
  const Camera cam = front_camera();
  const Mat4 m = cam.ego2img();
  // 10 m straight ahead of the lens: the principal point.
  auto p = project_point(m, {11.5, 0, 1.6}, 100, 80);
  EXPECT_NEAR(p.u, 50, 1e-12);
  EXPECT_NEAR(p.v, 40, 1e-12);
  EXPECT_NEAR(p.depth, 10, 1e-12);
  EXPECT_TRUE(p.in_image);
  // 1 m to the right (ego -y) moves u by f / depth = 10 px; 1 m down moves v by 10 px.
  p = project_point(m, {11.5, -1, 1.6}, 100, 80);
  EXPECT_NEAR(p.u, 60, 1e-12);
  p = project_point(m, {11.5, 0, 0.6}, 100, 80);
  EXPECT_NEAR(p.v, 50, 1e-12);
  // Behind the camera: negative depth, never in the image.
  p = project_point(m, {-8.5, 0, 1.6}, 100, 80);
  EXPECT_NEAR(p.depth, -10, 1e-12);
  EXPECT_FALSE(p.in_image);
  // Exactly on the left edge (u = 0) is outside: the bounds are strict.
  p = project_point(m, {11.5, 5, 1.6}, 100, 80);
  EXPECT_NEAR(p.u, 0, 1e-12);
  EXPECT_FALSE(p.in_image);
  // Depth at the threshold is outside.
  p = project_point(m, {1.5 + 1e-6, 0, 1.6}, 100, 80);
  EXPECT_FALSE(p.in_image);
}

TEST(Camera, ResizeScalesIntrinsics) {
  const Camera half = front_camera().resized(0.5);
  EXPECT_EQ(half.width, 50);
  EXPECT_EQ(half.height, 40);
  EXPECT_DOUBLE_EQ(half.intrinsics(0, 0), 50);
  EXPECT_DOUBLE_EQ(half.intrinsics(0, 2), 25);
  EXPECT_DOUBLE_EQ(half.intrinsics(1, 2), 20);
  EXPECT_DOUBLE_EQ(half.intrinsics(2, 2), 1);
  const auto p = project_point(half.ego2img(), {11.5, -1, 1.6}, 50, 40);
  EXPECT_NEAR(p.u, 30, 1e-12);
  EXPECT_NEAR(p.v, 20, 1e-12);
  // diag(s, s, 1, 1) applied to ego2img is the same as resizing the intrinsics.
  const Mat4 a = image_scale_matrix(0.5) * front_camera().ego2img();
  EXPECT_LT(a.max_abs_diff(half.ego2img()), 1e-12);
}

TEST(Camera, BatchedProjectionMatchesSinglePoints) {
  const Camera cam = front_camera();
  const auto pts = torch::tensor({11.5, 0.0, 1.6, 11.5, -1.0, 1.6, -8.5, 0.0, 1.6, 11.5, 5.0, 1.6, 30.0, 2.0, 0.0},
                                 torch::kFloat64)
                       .view({5, 3});
  const auto two = torch::stack({cam.ego2img().to_tensor(), cam.resized(0.5).ego2img().to_tensor()});
  const auto proj = project_points(two, pts, 100, 80);
  ASSERT_EQ(proj.uv.sizes(), (std::vector<int64_t>{2, 5, 2}));
  ASSERT_EQ(proj.mask.sizes(), (std::vector<int64_t>{2, 5}));
  EXPECT_EQ(proj.mask.scalar_type(), torch::kBool);
  for (int n = 0; n < 5; ++n) {
    const Vec3 q{pts[n][0].item<double>(), pts[n][1].item<double>(), pts[n][2].item<double>()};
    const auto s = project_point(cam.ego2img(), q, 100, 80);
    EXPECT_NEAR(proj.uv[0][n][0].item<double>(), s.u / 100, 1e-12);
    EXPECT_NEAR(proj.uv[0][n][1].item<double>(), s.v / 80, 1e-12);
    EXPECT_NEAR(proj.depth[0][n].item<double>(), s.depth, 1e-12);
    EXPECT_EQ(proj.mask[0][n].item<bool>(), s.in_image) << n;
  }
  // The first point in the half-size camera, normalised by the full size, lands at (0.25, 0.25).
  EXPECT_NEAR(proj.uv[1][0][0].item<double>(), 0.25, 1e-12);
  EXPECT_NEAR(proj.uv[1][0][1].item<double>(), 0.25, 1e-12);
  // float32 in, float32 out.
  EXPECT_EQ(project_points(cam.ego2img().to_tensor(), pts.to(torch::kFloat32), 100, 80).uv.scalar_type(),
            torch::kFloat32);
  EXPECT_EQ(stack_ego2img({cam, cam}).sizes(), (std::vector<int64_t>{2, 4, 4}));
}

}  // namespace
}  // namespace cvtocc
