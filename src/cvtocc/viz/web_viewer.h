// `cvtocc view`: a self-contained folder that shows a scene's ground truth and predictions in 3-D in any
// browser (index.html, viewer.js, viewer.css, three.min.js, data.js, the camera images), with no network
// access and no server: it opens from the file system. The page's sources are src/cvtocc/viz/web.
#pragma once

#include <filesystem>
#include <string>

#include "cvtocc/data/occ_labels.h"

namespace cvtocc {

struct ViewerOptions {
  std::filesystem::path data;      ///< dataset folder (manifest.json)
  std::filesystem::path pred_dir;  ///< prediction files <scene>/<frame>.npz ("" = ground truth only)
  std::filesystem::path out;       ///< the viewer folder (replaced as a whole once complete)
  std::string scene;               ///< "" = the first scene of `split`
  std::string split = "val";
  int64_t max_frames = 50;         ///< the first frames of the scene in time order (0 = all)
  std::string method;              ///< shown in the page ("" = none)
  MaskPolicy masks;                ///< the voxels marked observed (the evaluation's valid mask)
  bool images = true;              ///< copy the frames' camera images
  bool overwrite = false;          ///< replace an existing `out`
};

struct ViewerSummary {
  std::string scene;
  int64_t frames = 0;
  int64_t gt_voxels = 0, pred_voxels = 0;
  int64_t bytes = 0;  ///< size of data.js
};

/// Writes the viewer folder; input problems are one-line Errors naming the file. Nothing is left half-written:
/// the folder is staged and moved into place when complete.
ViewerSummary write_viewer(const ViewerOptions& opts);

/// Packs the non-free voxels of semantics (uint8 [X, Y, Z]) as little-endian uint32 words
/// (linear << 6) | (observed << 5) | class, observed from `valid` (undefined: all), base64-encoded.
std::string pack_voxels(const torch::Tensor& semantics, const torch::Tensor& valid, int64_t free_label);
/// Standard base64 (RFC 4648, with padding).
std::string base64_encode(const unsigned char* bytes, std::size_t n);

}  // namespace cvtocc
