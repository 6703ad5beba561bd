// The EXIF orientation of an image file, read and applied as OpenCV 4's cv::imread does (imgcodecs' exif.cpp and
// loadsave.cpp), so that the readers of png_reader and jpeg_reader give cv::imread's pixels for rotated files too.
#pragma once

#include <cstddef>

#include <opencv2/core/mat.hpp>

namespace cvtocc {

/// The orientation (1–8) in an EXIF block (a TIFF header and IFD0: PNG's eXIf chunk), or 1 where it has none or
/// OpenCV's parser would stop before it: OpenCV reads IFD0's entries in order, gives up on the first string entry
/// (description, make, model, software, date, copyright) whose data lies outside the block, reads the orientation
/// from the entry whatever its declared type, and takes a byte order other than II or MM as big-endian.
int exif_orientation_of_tiff(const unsigned char* tiff, size_t size);

/// The same for a JPEG APP1 segment's payload: OpenCV skips its first 6 bytes ("Exif\0\0") without checking them.
int exif_orientation_of_app1(const unsigned char* payload, size_t size);

/// Turns an image of EXIF orientation `orientation` upright, in place, as cv::imread does; 1 and values outside
/// 1–8 leave it as it is.
void apply_exif_orientation(cv::Mat& image, int orientation);

}  // namespace cvtocc
