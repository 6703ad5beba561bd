// Camera rigs of the synthetic datasets: a Waymo-like 5-camera front rig and a nuScenes-like 6-camera 360° rig.
// Cameras use optical axes (x right, y down, z forward); sensor2ego holds the mounting.
#pragma once

#include <string>
#include <vector>

#include "cvtocc/geometry/camera.h"

namespace cvtocc::synth {

enum class RigKind { Waymo5, Nuscenes6 };

/// Cameras in manifest (network) order at image size (width, height) of the front camera; other cameras keep
/// their own aspect (Waymo's side cameras are shorter: 886 of 1280 rows).
std::vector<Camera> make_rig(RigKind kind, int64_t front_width, int64_t front_height);

/// A camera looking along yaw (radians, 0 = ego +x, positive = left) from `position`, pitched down by `pitch`.
Camera make_camera(const std::string& name, double yaw, double pitch, const Vec3& position, double hfov_deg,
                   int64_t width, int64_t height);

}  // namespace cvtocc::synth
