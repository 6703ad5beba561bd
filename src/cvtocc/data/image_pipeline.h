// Multi-camera image pipeline (spec §1.6, §1.8): load BGR, zero-pad shorter views at the bottom to a common
// size, resize by a scale (intrinsics follow as diag(s, s, 1, 1)), optionally subtract the caffe mean,
// zero-pad to a multiple of 32. No augmentation (Waymo trains without any).
#pragma once

#include <array>
#include <vector>

#include <opencv2/core.hpp>
#include <torch/types.h>

#include "cvtocc/core/config.h"
#include "cvtocc/data/manifest.h"

namespace cvtocc {

struct ImagePipelineConfig {
  double scale = 0.5;
  bool normalize = false;
  std::array<double, 3> mean_bgr{103.530, 116.280, 123.675};
  std::array<double, 3> std_bgr{1.0, 1.0, 1.0};
  int64_t size_divisor = 32;

  void visit(ConfigVisitor& v);
};

struct CameraImages {
  torch::Tensor images;   ///< (N, 3, H_pad, W_pad) float32, BGR
  torch::Tensor ego2img;  ///< (N, 4, 4) float64, resize included
  int64_t height = 0;     ///< H_pad: the size the encoder normalises projections by (spec §3.5)
  int64_t width = 0;      ///< W_pad
  int64_t resized_height = 0;  ///< after resize, before the /32 padding
  int64_t resized_width = 0;
  std::vector<std::array<int64_t, 2>> original_sizes;  ///< (height, width) per camera, as read
};

/// The pipeline on decoded 8-bit BGR images (one per camera) and their unscaled ego2img matrices.
CameraImages process_camera_images(const std::vector<cv::Mat>& bgr, const std::vector<Mat4>& ego2img,
                                   const ImagePipelineConfig& cfg);

/// Loads the images of one frame (sizes checked against the manifest) and runs the pipeline.
CameraImages load_camera_images(const Manifest& manifest, const Frame& frame, const ImagePipelineConfig& cfg);

/// Reads one PNG or JPEG image (told apart by their signatures) as 8-bit BGR; an input Error names the file if it is
/// missing, damaged or neither.
cv::Mat read_bgr_image(const std::filesystem::path& path);

}  // namespace cvtocc
