// Points along the line of sight of each voxel, where the cost volume samples history features (spec §3.7).
//
// The official code scales voxel-centre coordinates about the ego origin: p_s = s · p for the scales
// s ∈ {0.8, 0.85, …, 1.2}, so every "ray" goes through (0, 0, 0) (z included) and scale 1 is the voxel
// itself. The paper's wording instead puts the points on the ray from the optical centre c of the camera
// that sees the voxel: p_s = c + s · (p − c). Both are here; the cost-volume module picks one by config.
#pragma once

#include <vector>

#include <torch/types.h>

#include "cvtocc/geometry/camera.h"

namespace cvtocc {

/// The nine official scales, 0.8 … 1.2 in steps of 0.05.
std::vector<double> default_line_of_sight_scales();

/// The official points p_s = s · p. points (..., 3), scales (S) -> (S, ..., 3) in float64. The official code
/// holds its scales as float32 before multiplying float64 coordinates; pass scales already rounded through
/// float32 to reproduce its bits (see round_scales_to_float32).
torch::Tensor line_of_sight_points_about_origin(const torch::Tensor& points, const std::vector<double>& scales);

/// The paper's points p_s = c + s · (p − c). points (..., 3); origins (..., 3) broadcastable to points (one
/// camera centre per point, or a single (3) centre) -> (S, ..., 3) in float64.
torch::Tensor line_of_sight_points_from(const torch::Tensor& points, const torch::Tensor& origins,
                                        const std::vector<double>& scales);

/// Each scale rounded to the nearest float32 (0.8 -> 0.800000011920929).
std::vector<double> round_scales_to_float32(const std::vector<double>& scales);

/// For points (P, 3) in the ego frame, the index of the camera that sees each one (-1 for none): among the
/// cameras whose image contains the point's projection (project_point's rule), the one where it lands
/// closest to the image centre. Returns int64 (P).
torch::Tensor viewing_camera(const std::vector<Camera>& cameras, const torch::Tensor& points);

/// Camera centres (P, 3) float64 for viewing_camera's choice; points seen by no camera get `fallback`
/// (the ego origin by default, which makes the two line-of-sight variants agree there).
torch::Tensor viewing_camera_centres(const std::vector<Camera>& cameras, const torch::Tensor& points,
                                     const Vec3& fallback = {});

/// The same choice from projection matrices alone, as the network has them: ego2img (N, 4, 4) float64 with
/// every camera's image `width` x `height` (the padded network input), points (P, 3) -> centres (P, 3) float64.
/// Each camera's optical centre solves P · (c, 1) = 0, i.e. c = −M⁻¹ m for P = [M | m]; points no camera sees
/// get `fallback`.
torch::Tensor viewing_camera_centres(const torch::Tensor& ego2img, double width, double height,
                                     const torch::Tensor& points, const Vec3& fallback = {});

}  // namespace cvtocc
