#include "cvtocc/synth/camera_rig.h"

#include <cmath>

namespace cvtocc::synth {

Camera make_camera(const std::string& name, double yaw, double pitch, const Vec3& position, double hfov_deg,
                   int64_t width, int64_t height) {
  Camera c;
  c.name = name;
  c.width = width;
  c.height = height;
  const double f = 0.5 * static_cast<double>(width) / std::tan(0.5 * hfov_deg * M_PI / 180.0);
  c.intrinsics = Mat4::from_3x3({f, 0, 0.5 * static_cast<double>(width), 0, f, 0.5 * static_cast<double>(height), 0, 0, 1});
  // Optical -> a forward-looking ego-aligned frame: z_opt -> x, x_opt -> -y, y_opt -> -z.
  const RigidTransform optical({0, 0, 1, -1, 0, 0, 0, -1, 0}, {});
  const double cp = std::cos(pitch), sp = std::sin(pitch);
  const RigidTransform tilt({cp, 0, sp, 0, 1, 0, -sp, 0, cp}, {});  // pitch down about y
  c.sensor2ego = RigidTransform::from_yaw(yaw, position) * tilt * optical;
  return c;
}

std::vector<Camera> make_rig(RigKind kind, int64_t w, int64_t h) {
  const double deg = M_PI / 180.0;
  if (kind == RigKind::Waymo5) {
    // Waymo: three 1920x1280 front cameras and two 1920x886 side cameras, ~50° horizontal field of view each.
    const int64_t side_h = static_cast<int64_t>(std::lround(static_cast<double>(h) * 886.0 / 1280.0));
    return {make_camera("FRONT", 0.0, 0.0, {1.5, 0.0, 2.1}, 50.4, w, h),
            make_camera("FRONT_LEFT", 45 * deg, 0.0, {1.4, 0.2, 2.1}, 50.4, w, h),
            make_camera("SIDE_LEFT", 90 * deg, 0.0, {1.1, 0.3, 2.1}, 50.4, w, side_h),
            make_camera("FRONT_RIGHT", -45 * deg, 0.0, {1.4, -0.2, 2.1}, 50.4, w, h),
            make_camera("SIDE_RIGHT", -90 * deg, 0.0, {1.1, -0.3, 2.1}, 50.4, w, side_h)};
  }
  // nuScenes: six 1600x900 cameras, ~65° each (the back camera ~110°), together 360°.
  return {make_camera("CAM_FRONT", 0.0, 0.0, {1.7, 0.0, 1.5}, 64.0, w, h),
          make_camera("CAM_FRONT_RIGHT", -55 * deg, 0.0, {1.5, -0.5, 1.5}, 64.0, w, h),
          make_camera("CAM_FRONT_LEFT", 55 * deg, 0.0, {1.5, 0.5, 1.5}, 64.0, w, h),
          make_camera("CAM_BACK", 180 * deg, 0.0, {0.0, 0.0, 1.5}, 110.0, w, h),
          make_camera("CAM_BACK_LEFT", 110 * deg, 0.0, {1.0, 0.5, 1.5}, 64.0, w, h),
          make_camera("CAM_BACK_RIGHT", -110 * deg, 0.0, {1.0, -0.5, 1.5}, 64.0, w, h)};
}

}  // namespace cvtocc::synth
