// PNG encoding through libpng, so that writing an image needs no codec library besides libpng (issue 38: OpenCV's
// imgcodecs pulls GDAL and 200 packages with it). The bytes equal cv::imencode(".png", image, params)'s for the
// same settings (tests/data/image_codecs_test.cpp compares them where imgcodecs is installed): the same libpng
// calls in the same order, so the files the synthetic generator writes are byte for byte those it wrote before.
#pragma once

#include <string>

#include <opencv2/core/mat.hpp>

namespace cvtocc {

/// How a PNG is compressed. `level` -1 is OpenCV's default for imencode/imwrite without parameters (the SUB
/// filter, zlib level 1, the RLE strategy: tuned for speed); 0–9 is that zlib level with libpng's adaptive
/// filters and zlib's default strategy (OpenCV's IMWRITE_PNG_COMPRESSION).
struct PngEncoding {
  int level = -1;
};

/// Encodes an 8-bit image (1 channel grey, 3 channels BGR, 4 channels BGRA) as PNG bytes. Throws an internal Error
/// for any other type (a caller's mistake, not the user's input).
std::string encode_png(const cv::Mat& image, PngEncoding encoding = {});

}  // namespace cvtocc
