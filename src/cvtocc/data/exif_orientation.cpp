#include "cvtocc/data/exif_orientation.h"

#include <cstdint>

#include <opencv2/core.hpp>

namespace cvtocc {

namespace {

constexpr uint16_t kOrientation = 0x0112;

// The string entries OpenCV's ExifReader parses in IFD0 (and whose bounds it checks, giving up on the block when
// they fail).
bool is_string_tag(uint16_t tag) {
  return tag == 0x010E || tag == 0x010F || tag == 0x0110 || tag == 0x0131 || tag == 0x0132 || tag == 0x8298;
}

// Reads through the block as OpenCV's getU16/getU32 do; `ok` turns false where a read would leave it (OpenCV throws).
struct TiffBlock {
  const unsigned char* data;
  size_t size;
  bool little;
  bool ok = true;

  uint16_t u16(size_t at) {
    if (at + 1 >= size) {
      ok = false;
      return 0;
    }
    return little ? static_cast<uint16_t>(data[at] | data[at + 1] << 8)
                  : static_cast<uint16_t>(data[at] << 8 | data[at + 1]);
  }
  uint32_t u32(size_t at) {
    if (at + 3 >= size) {
      ok = false;
      return 0;
    }
    const uint32_t b0 = data[at], b1 = data[at + 1], b2 = data[at + 2], b3 = data[at + 3];
    return little ? (b0 | b1 << 8 | b2 << 16 | b3 << 24) : (b3 | b2 << 8 | b1 << 16 | b0 << 24);
  }
};

}  // namespace

int exif_orientation_of_tiff(const unsigned char* tiff, size_t size) {
  if (tiff == nullptr || size < 8) return 1;
  TiffBlock b{tiff, size, tiff[0] == 'I' && tiff[1] == 'I'};
  if (b.u16(2) != 42) return 1;
  const size_t ifd = b.u32(4);
  const uint16_t entries = b.u16(ifd);
  if (!b.ok) return 1;
  for (size_t i = 0; i < entries; ++i) {
    const size_t at = ifd + 2 + i * 12;
    const uint16_t tag = b.u16(at);
    if (!b.ok) return 1;
    if (tag == kOrientation) {
      const int value = b.u16(at + 8);
      return b.ok && value >= 1 && value <= 8 ? value : 1;
    }
    if (is_string_tag(tag)) {
      const size_t count = b.u32(at + 4);
      const size_t offset = count > 4 ? b.u32(at + 8) : 8;
      if (!b.ok || offset > size || offset + count > size) return 1;
    }
  }
  return 1;
}

int exif_orientation_of_app1(const unsigned char* payload, size_t size) {
  constexpr size_t kHeader = 6;  // "Exif\0\0"
  return size > kHeader ? exif_orientation_of_tiff(payload + kHeader, size - kHeader) : 1;
}

void apply_exif_orientation(cv::Mat& image, int orientation) {
  // OpenCV's ExifTransform (imgcodecs/src/loadsave.cpp), case by case.
  switch (orientation) {
    case 2: cv::flip(image, image, 1); break;  // mirrored left-right
    case 3: cv::flip(image, image, -1); break;  // upside down
    case 4: cv::flip(image, image, 0); break;  // mirrored top-bottom
    case 5: cv::transpose(image, image); break;
    case 6: cv::transpose(image, image); cv::flip(image, image, 1); break;  // turned 90° clockwise
    case 7: cv::transpose(image, image); cv::flip(image, image, -1); break;
    case 8: cv::transpose(image, image); cv::flip(image, image, 0); break;  // turned 90° counter-clockwise
    default: break;
  }
}

}  // namespace cvtocc
