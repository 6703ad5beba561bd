// JPEG decoding through libjpeg (issue 38: no OpenCV imgcodecs, which pulls GDAL and 200 packages with it). The
// pixels equal cv::imread(path, cv::IMREAD_COLOR)'s (tests/data/image_codecs_test.cpp compares them where imgcodecs
// is installed): libjpeg's defaults (the slow integer DCT, fancy upsampling), grey images expanded to BGR, and the
// EXIF orientation of the file's first APP1 segment applied as OpenCV applies it (exif_orientation.h). A damaged file is one line naming it and libjpeg's
// reason; a file that decodes with a libjpeg warning ("Corrupt JPEG data: ...", which cv::imread printed to
// stderr and accepted) is accepted too, and the warning is logged once with the file's name.
#pragma once

#include <filesystem>

#include <opencv2/core/mat.hpp>

namespace cvtocc {

/// True when the file starts with a JPEG start-of-image marker (FF D8 FF).
bool has_jpeg_signature(const std::filesystem::path& path);

/// Decodes a JPEG file to 8-bit BGR; throws an input Error naming the file and libjpeg's message otherwise. CMYK and
/// YCCK files (print formats) are refused with a one-line error.
cv::Mat read_jpeg_bgr(const std::filesystem::path& path);

}  // namespace cvtocc
