#include "cvtocc/geometry/line_of_sight.h"

#include <gtest/gtest.h>

namespace cvtocc {
namespace {

Camera camera_facing(double yaw, const Vec3& at) {
  Camera c;
  c.intrinsics = Mat4::from_3x3({100, 0, 50, 0, 100, 40, 0, 0, 1});
  // Optical axes to ego for a camera looking along +x, then the yaw.
  const RigidTransform optical({0, 0, 1, -1, 0, 0, 0, -1, 0}, {});
  c.sensor2ego = RigidTransform::from_yaw(yaw, at) * optical;
  c.width = 100;
  c.height = 80;
  return c;
}

TEST(LineOfSight, OfficialScalesAboutTheEgoOrigin) {
  const auto scales = default_line_of_sight_scales();
  ASSERT_EQ(scales.size(), 9u);
  EXPECT_DOUBLE_EQ(scales.front(), 0.8);
  EXPECT_DOUBLE_EQ(scales[4], 1.0);
  const auto pts = torch::tensor({10.0, 0.0, 2.0}, torch::kFloat64).view({1, 3});
  const auto out = line_of_sight_points_about_origin(pts, scales);
  ASSERT_EQ(out.sizes(), (std::vector<int64_t>{9, 1, 3}));
  EXPECT_NEAR(out[0][0][0].item<double>(), 8.0, 1e-12);
  EXPECT_NEAR(out[0][0][2].item<double>(), 1.6, 1e-12);  // z is scaled too
  EXPECT_NEAR(out[8][0][0].item<double>(), 12.0, 1e-12);
  EXPECT_NEAR(out[8][0][2].item<double>(), 2.4, 1e-12);
  EXPECT_TRUE(torch::equal(out[4], pts));  // scale 1 is the voxel itself
}

TEST(LineOfSight, Float32ScalesReproduceTheOfficialBits) {
  const auto r = round_scales_to_float32({0.8, 1.0});
  EXPECT_EQ(r[0], 0.800000011920928955078125);
  EXPECT_EQ(r[1], 1.0);
}

TEST(LineOfSight, PaperVariantFromTheCameraCentre) {
  const auto pts = torch::tensor({10.0, 0.0, 2.0, -5.0, 3.0, 1.0}, torch::kFloat64).view({2, 3});
  const auto centre = torch::tensor({1.5, 0.0, 1.6}, torch::kFloat64);
  const auto out = line_of_sight_points_from(pts, centre, {0.8, 1.0, 1.2});
  ASSERT_EQ(out.sizes(), (std::vector<int64_t>{3, 2, 3}));
  // c + 0.8 (p - c) = (1.5 + 0.8 * 8.5, 0, 1.6 + 0.8 * 0.4)
  EXPECT_NEAR(out[0][0][0].item<double>(), 8.3, 1e-12);
  EXPECT_NEAR(out[0][0][2].item<double>(), 1.92, 1e-12);
  EXPECT_TRUE(torch::allclose(out[1], pts));
  // With the origin as the centre it is the official variant.
  const auto zero = torch::zeros({3}, torch::kFloat64);
  EXPECT_TRUE(torch::allclose(line_of_sight_points_from(pts, zero, {0.9, 1.1}),
                              line_of_sight_points_about_origin(pts, {0.9, 1.1})));
}

TEST(LineOfSight, ViewingCameraPicksTheCameraThatSeesThePoint) {
  const std::vector<Camera> rig = {camera_facing(0, {1.5, 0, 1.6}), camera_facing(M_PI / 2, {0, 1, 1.6})};
  const auto pts = torch::tensor({20.0, 0.0, 1.6,    // ahead: front camera
                                  0.0, 20.0, 1.6,    // left: left camera
                                  -20.0, 0.0, 1.6},  // behind: nobody
                                 torch::kFloat64)
                       .view({3, 3});
  const auto which = viewing_camera(rig, pts);
  EXPECT_EQ(which[0].item<int64_t>(), 0);
  EXPECT_EQ(which[1].item<int64_t>(), 1);
  EXPECT_EQ(which[2].item<int64_t>(), -1);
  const auto centres = viewing_camera_centres(rig, pts);
  EXPECT_DOUBLE_EQ(centres[0][0].item<double>(), 1.5);
  EXPECT_DOUBLE_EQ(centres[1][1].item<double>(), 1.0);
  EXPECT_DOUBLE_EQ(centres[2][0].item<double>(), 0.0);  // fallback: the ego origin
  // From the projection matrices alone (what the network has): the same centres.
  std::vector<torch::Tensor> mats;
  for (const auto& cam : rig) mats.push_back(cam.ego2img().to_tensor());
  const auto from_mats = viewing_camera_centres(torch::stack(mats), static_cast<double>(rig[0].width),
                                                static_cast<double>(rig[0].height), pts);
  EXPECT_LT((from_mats - centres).abs().max().item<double>(), 1e-9);
}

}  // namespace
}  // namespace cvtocc
