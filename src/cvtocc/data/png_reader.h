// PNG decoding through libpng with our own error and warning handlers, so that a damaged file gives one line
// naming it and libpng's reason, instead of OpenCV's decoder printing "libpng error: ..." to stderr first. The
// pixels equal cv::imread(path, cv::IMREAD_COLOR)'s (tests/data/image_codecs_test.cpp compares them): 16-bit
// samples keep their high byte, alpha and tRNS transparency are dropped, grey and palette images expand to BGR, and
// an eXIf chunk's orientation turns the image as OpenCV turns it (exif_orientation.h).
#pragma once

#include <filesystem>

#include <opencv2/core/mat.hpp>

namespace cvtocc {

/// True when the file starts with the 8-byte PNG signature.
bool has_png_signature(const std::filesystem::path& path);

/// Decodes a PNG file to 8-bit BGR; throws an input Error naming the file and libpng's message otherwise.
cv::Mat read_png_bgr(const std::filesystem::path& path);

}  // namespace cvtocc
