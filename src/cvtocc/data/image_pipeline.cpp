#include "cvtocc/data/image_pipeline.h"

#include <cmath>

#include <opencv2/imgproc.hpp>

#include "cvtocc/core/error.h"
#include "cvtocc/data/jpeg_reader.h"
#include "cvtocc/data/png_reader.h"

namespace cvtocc {

void ImagePipelineConfig::visit(ConfigVisitor& v) {
  field(v, "scale", scale,
        "image resize factor, applied after the common-size padding (Waymo 0.5: 1280x1920 -> 640x960; nuScenes 1.0)");
  field(v, "normalize", normalize,
        "caffe mean subtraction: subtract mean_bgr and divide by std_bgr (nuScenes: true; Waymo: false, as the "
        "official Waymo configs never apply it, spec section 1.6)");
  field(v, "mean_bgr", mean_bgr, "caffe mean per BGR channel, subtracted when normalize is on");
  field(v, "std_bgr", std_bgr, "std per BGR channel, divided by when normalize is on");
  field(v, "size_divisor", size_divisor, "pad height and width to a multiple of this");
  v.check(scale > 0, "scale", "must be positive");
  v.check(size_divisor >= 1, "size_divisor", "must be at least 1");
  for (double s : std_bgr) v.check(s > 0, "std_bgr", "must be positive");
}

cv::Mat read_bgr_image(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path)) throw input_error(path.string(), ": image file not found");
  // By content, not by name; libpng's and libjpeg's messages in our one line, not on stderr.
  if (has_png_signature(path)) return read_png_bgr(path);
  if (has_jpeg_signature(path)) return read_jpeg_bgr(path);
  throw input_error(path.string(), ": not a PNG or JPEG image (the two formats cvtocc reads)");
}

CameraImages process_camera_images(const std::vector<cv::Mat>& bgr, const std::vector<Mat4>& ego2img,
                                   const ImagePipelineConfig& cfg) {
  CVTOCC_INTERNAL_CHECK(!bgr.empty() && bgr.size() == ego2img.size());
  CameraImages out;
  int max_h = 0, max_w = 0;
  for (const auto& m : bgr) {
    CVTOCC_INTERNAL_CHECK(m.type() == CV_8UC3, "expected 8-bit BGR images");
    max_h = std::max(max_h, m.rows);
    max_w = std::max(max_w, m.cols);
    out.original_sizes.push_back({m.rows, m.cols});
  }
  // mmcv's rescale: new size = int(size * scale + 0.5).
  const int new_w = static_cast<int>(max_w * cfg.scale + 0.5), new_h = static_cast<int>(max_h * cfg.scale + 0.5);
  const int64_t div = cfg.size_divisor;
  const int pad_h = static_cast<int>((new_h + div - 1) / div * div), pad_w = static_cast<int>((new_w + div - 1) / div * div);
  out.resized_height = new_h;
  out.resized_width = new_w;
  out.height = pad_h;
  out.width = pad_w;
  out.images = torch::zeros({static_cast<int64_t>(bgr.size()), 3, pad_h, pad_w}, torch::kFloat32);
  const Mat4 scale = image_scale_matrix(cfg.scale);
  std::vector<torch::Tensor> mats;
  for (size_t n = 0; n < bgr.size(); ++n) {
    cv::Mat padded;
    // Bottom/right zero padding to the common size keeps the top-left anchor: intrinsics unchanged.
    cv::copyMakeBorder(bgr[n], padded, 0, max_h - bgr[n].rows, 0, max_w - bgr[n].cols, cv::BORDER_CONSTANT,
                       cv::Scalar(0, 0, 0));
    cv::Mat f;
    padded.convertTo(f, CV_32FC3);
    cv::Mat resized;
    if (new_w != max_w || new_h != max_h) {
      cv::resize(f, resized, cv::Size(new_w, new_h), 0, 0, cv::INTER_LINEAR);
    } else {
      resized = f;
    }
    if (cfg.normalize) {
      resized = (resized - cv::Scalar(cfg.mean_bgr[0], cfg.mean_bgr[1], cfg.mean_bgr[2]));
      cv::divide(resized, cv::Scalar(cfg.std_bgr[0], cfg.std_bgr[1], cfg.std_bgr[2]), resized);
    }
    // HWC -> CHW into the zero-padded (3, H_pad, W_pad) slot.
    const auto hwc = torch::from_blob(resized.ptr<float>(), {new_h, new_w, 3},
                                      {static_cast<int64_t>(resized.step1()), 3, 1}, torch::kFloat32);
    out.images[static_cast<int64_t>(n)].narrow(1, 0, new_h).narrow(2, 0, new_w).copy_(hwc.permute({2, 0, 1}));
    mats.push_back((scale * ego2img[n]).to_tensor());
  }
  out.ego2img = torch::stack(mats);
  return out;
}

CameraImages load_camera_images(const Manifest& manifest, const Frame& frame, const ImagePipelineConfig& cfg) {
  std::vector<cv::Mat> images;
  std::vector<Mat4> mats;
  for (size_t c = 0; c < frame.cameras.size(); ++c) {
    const CameraFrame& cam = frame.cameras[c];
    const auto path = manifest.resolve(cam.image);
    cv::Mat img = read_bgr_image(path);
    if (img.cols != cam.width || img.rows != cam.height) {
      throw input_error(path.string(), ": image is ", img.cols, "x", img.rows, ", the manifest says ", cam.width,
                        "x", cam.height);
    }
    images.push_back(std::move(img));
    mats.push_back(cam.intrinsics * cam.sensor2ego.inverse().matrix());
  }
  return process_camera_images(images, mats, cfg);
}

}  // namespace cvtocc
