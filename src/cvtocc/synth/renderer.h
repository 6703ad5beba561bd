// Per-pixel ray casting of a world snapshot into a pinhole camera: procedural textures, a directional sun,
// ambient light and a sky gradient. Deterministic per pixel, parallel over rows.
#pragma once

#include <opencv2/core.hpp>

#include "cvtocc/geometry/camera.h"
#include "cvtocc/synth/scene_index.h"

namespace cvtocc::synth {

struct RenderView {
  Mat4 intrinsics;            ///< K (top-left 3x3) at the render resolution, optical axes (x right, y down, z forward)
  RigidTransform sensor2world;
  int width = 0, height = 0;
  double max_range = 120.0;   ///< metres: beyond it the sky (distance haze hides the cut)
  double haze = 1.0;          ///< the distance haze's strength (0: none, the parallax world: no depth cue)
};

struct RenderResult {
  cv::Mat bgr;    ///< CV_8UC3
  cv::Mat depth;  ///< CV_32F camera depth (z along the optical axis), 0 where the ray sees the sky
};

RenderResult render(const World& world, const SceneIndex& index, const RenderView& view, bool with_depth = false);

/// Albedo of a primitive at an object-frame point (the texture function, exposed for tests).
Vec3 material_albedo(const Primitive& p, const Vec3& local);

}  // namespace cvtocc::synth
