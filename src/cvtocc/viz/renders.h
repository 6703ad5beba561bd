// PNG pictures of occupancy (OpenCV): BEV class maps of ground truth and prediction side by side with a legend,
// a 3-D voxel view, the camera images of a frame, and the training curves of a JSONL log.
#pragma once

#include <array>
#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <torch/types.h>

#include "cvtocc/data/manifest.h"

namespace cvtocc {

/// BGR colours per training class (Waymo 16 or nuScenes 18; free last). Other counts get a generated palette.
std::vector<std::array<uint8_t, 3>> class_palette(LabelFormat format, int64_t num_classes);

/// Top-down class map: each BEV cell shows the top-most non-free class among its `valid` voxels (x forward =
/// up, y left = left); cells whose voxels are all free show light grey, cells with no valid voxel the hatched grey
/// of "unobserved". semantics uint8 [X, Y, Z]; valid bool [X, Y, Z] (undefined = all valid). `scale` pixels per cell.
cv::Mat render_bev(const torch::Tensor& semantics, const torch::Tensor& valid, int64_t free_label,
                   const std::vector<std::array<uint8_t, 3>>& palette, int scale);

/// An isometric 3-D view of the non-free voxels (shaded cubes, painter's order), `valid` as above.
cv::Mat render_voxels(const torch::Tensor& semantics, const torch::Tensor& valid, int64_t free_label,
                      const std::vector<std::array<uint8_t, 3>>& palette, int width);

/// A legend of class swatches and names (free and "unobserved" included).
cv::Mat render_legend(const std::vector<std::string>& classes, const std::vector<std::array<uint8_t, 3>>& palette,
                      int height);

/// The images side by side at a common height, each with its camera name.
cv::Mat render_cameras(const std::vector<cv::Mat>& images, const std::vector<std::string>& names, int height);

/// Curves of `keys` (e.g. loss, loss_occ, loss_refine) against step from a training JSONL log, with axes.
/// An unreadable log or one without such values is an input Error naming the file.
cv::Mat render_training_curves(const std::filesystem::path& jsonl, const std::vector<std::string>& keys,
                               int width, int height);

/// Concatenates with a title bar above each panel.
cv::Mat titled(const cv::Mat& image, const std::string& title);

/// Encodes PNG and writes it atomically.
void write_png(const std::filesystem::path& path, const cv::Mat& image);

}  // namespace cvtocc
