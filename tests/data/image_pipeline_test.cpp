#include "cvtocc/data/image_pipeline.h"

#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "cvtocc/core/error.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

cv::Mat ramp(int h, int w, int seed) {
  cv::Mat m(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      m.at<cv::Vec3b>(y, x) = cv::Vec3b(static_cast<uchar>((x * 7 + y + seed) % 256), static_cast<uchar>((y * 11) % 256),
                                        static_cast<uchar>((x + 3 * y) % 256));
  return m;
}

TEST(ImagePipeline, PadResizeAndIntrinsics) {
  // Two views as Waymo: the second is shorter and gets zero rows at the bottom.
  const std::vector<cv::Mat> imgs = {ramp(128, 192, 0), ramp(88, 192, 5)};
  const Mat4 k = Mat4::from_3x3({100, 0, 96, 0, 100, 64, 0, 0, 1});
  ImagePipelineConfig cfg;  // scale 0.5, no normalisation, /32
  const auto out = process_camera_images(imgs, {k, k}, cfg);
  ASSERT_EQ(out.images.sizes(), (std::vector<int64_t>{2, 3, 64, 96}));
  EXPECT_EQ(out.height, 64);
  EXPECT_EQ(out.width, 96);
  EXPECT_EQ(out.original_sizes[1], (std::array<int64_t, 2>{88, 192}));
  // An exact x0.5 bilinear resize is the mean of each 2x2 block (spec §1.6).
  const auto& a = imgs[0];
  for (int c = 0; c < 3; ++c) {
    const float mean = (a.at<cv::Vec3b>(10, 20)[c] + a.at<cv::Vec3b>(10, 21)[c] + a.at<cv::Vec3b>(11, 20)[c] +
                        a.at<cv::Vec3b>(11, 21)[c]) / 4.0f;
    EXPECT_FLOAT_EQ(out.images[0][c][5][10].item<float>(), mean) << c;
  }
  // The shorter view: rows 88..127 were zero, i.e. 44..63 after resizing.
  EXPECT_EQ(out.images[1].narrow(1, 44, 20).abs().sum().item<float>(), 0.0f);
  EXPECT_GT(out.images[1].narrow(1, 0, 43).abs().sum().item<float>(), 0.0f);
  // ego2img = diag(0.5, 0.5, 1, 1) K.
  EXPECT_DOUBLE_EQ(out.ego2img[0][0][0].item<double>(), 50);
  EXPECT_DOUBLE_EQ(out.ego2img[0][0][2].item<double>(), 48);
  EXPECT_DOUBLE_EQ(out.ego2img[1][1][2].item<double>(), 32);
  EXPECT_DOUBLE_EQ(out.ego2img[1][2][2].item<double>(), 1);
}

TEST(ImagePipeline, NormaliseAndPadToMultipleOf32) {
  const std::vector<cv::Mat> imgs = {ramp(50, 70, 1)};
  ImagePipelineConfig cfg;
  cfg.scale = 1.0;
  cfg.normalize = true;
  const auto out = process_camera_images(imgs, {Mat4()}, cfg);
  ASSERT_EQ(out.images.sizes(), (std::vector<int64_t>{1, 3, 64, 96}));
  EXPECT_EQ(out.resized_height, 50);
  EXPECT_EQ(out.resized_width, 70);
  const auto px = imgs[0].at<cv::Vec3b>(7, 9);
  EXPECT_NEAR(out.images[0][0][7][9].item<float>(), px[0] - 103.530, 1e-4);  // B
  EXPECT_NEAR(out.images[0][2][7][9].item<float>(), px[2] - 123.675, 1e-4);  // R
  // The /32 padding is zero (after normalisation, as mmcv pads the normalised image).
  EXPECT_EQ(out.images[0].narrow(1, 50, 14).abs().sum().item<float>(), 0.0f);
  EXPECT_EQ(out.images[0].narrow(2, 70, 26).abs().sum().item<float>(), 0.0f);
}

TEST(ImagePipeline, UnreadableImagesNameTheFile) {
  const auto dir = test::temp_dir();
  EXPECT_EQ(test::error_message([&] { read_bgr_image(dir / "none.png"); }),
            (dir / "none.png").string() + ": image file not found");
  std::ofstream(dir / "junk.png") << "not a png";
  EXPECT_EQ(test::error_message([&] { read_bgr_image(dir / "junk.png"); }),
            (dir / "junk.png").string() + ": not a PNG or JPEG image (the two formats cvtocc reads)");
}

}  // namespace
}  // namespace cvtocc
