// The data layer's image codecs (png_reader, png_writer, jpeg_reader: libpng and libjpeg, issue 38) against OpenCV's
// imgcodecs, their reference, where it is installed (CVTOCC_TEST_HAVE_IMGCODECS: scripts/install-deps.sh installs it
// for these tests; the library itself never links it). The tests without the reference run everywhere.
#include <cstdio>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include <jpeglib.h>
#include <zlib.h>
#include <opencv2/core.hpp>
#ifdef CVTOCC_TEST_HAVE_IMGCODECS
#include <opencv2/imgcodecs.hpp>
#endif

#include <gtest/gtest.h>

#include "cvtocc/core/error.h"
#include "cvtocc/data/exif_orientation.h"
#include "cvtocc/data/image_pipeline.h"
#include "cvtocc/data/jpeg_reader.h"
#include "cvtocc/data/png_reader.h"
#include "cvtocc/data/png_writer.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

void write_bytes(const std::filesystem::path& path, const std::string& bytes) {
  std::ofstream(path, std::ios::binary) << bytes;
}

// Random pixels (incompressible) or a smooth ramp with noise (what filters and zlib levels tell apart).
cv::Mat test_image(int type, cv::Size size, int seed, bool smooth) {
  cv::Mat m(size, type);
  cv::RNG rng(static_cast<uint64_t>(seed) + 1);
  rng.fill(m, cv::RNG::UNIFORM, 0, smooth ? 8 : 256);
  if (smooth) {
    for (int y = 0; y < m.rows; ++y) {
      auto* row = m.ptr<uchar>(y);
      for (int x = 0; x < m.cols * m.channels(); ++x) row[x] = static_cast<uchar>(row[x] + (x / m.channels() * 3 + y * 2) % 240);
    }
  }
  return m;
}

// A baseline JPEG of an 8-bit grey, BGR or (4 channels) CMYK image, written with libjpeg's defaults (no imgcodecs
// needed).
std::string encode_jpeg(const cv::Mat& image, int quality) {
  jpeg_compress_struct cinfo;
  jpeg_error_mgr err;
  cinfo.err = jpeg_std_error(&err);
  jpeg_create_compress(&cinfo);
  unsigned char* buffer = nullptr;
  unsigned long size = 0;
  jpeg_mem_dest(&cinfo, &buffer, &size);
  cinfo.image_width = static_cast<JDIMENSION>(image.cols);
  cinfo.image_height = static_cast<JDIMENSION>(image.rows);
  cinfo.input_components = image.channels();
  cinfo.in_color_space = image.channels() == 1 ? JCS_GRAYSCALE : image.channels() == 3 ? JCS_EXT_BGR : JCS_CMYK;
  jpeg_set_defaults(&cinfo);
  jpeg_set_quality(&cinfo, quality, TRUE);
  jpeg_start_compress(&cinfo, TRUE);
  while (cinfo.next_scanline < cinfo.image_height) {
    JSAMPROW row = const_cast<JSAMPROW>(image.ptr<uchar>(static_cast<int>(cinfo.next_scanline)));
    jpeg_write_scanlines(&cinfo, &row, 1);
  }
  jpeg_finish_compress(&cinfo);
  std::string out(reinterpret_cast<const char*>(buffer), size);
  jpeg_destroy_compress(&cinfo);
  std::free(buffer);
  return out;
}

// An EXIF block (TIFF header and IFD0) holding only an orientation, of TIFF type `type` (3 SHORT, as EXIF defines
// it; 4 LONG, which OpenCV reads alike); with the "Exif\0\0" of a JPEG APP1 segment in front where `app1`.
std::string exif_payload(int orientation, bool little_endian, bool app1 = true, int type = 3) {
  std::string p = app1 ? std::string("Exif\0\0", 6) : std::string();
  const auto u16 = [&](int v) {
    if (little_endian) {
      p += static_cast<char>(v & 0xFF), p += static_cast<char>(v >> 8);
    } else {
      p += static_cast<char>(v >> 8), p += static_cast<char>(v & 0xFF);
    }
  };
  const auto u32 = [&](uint32_t v) {
    if (little_endian) {
      u16(static_cast<int>(v & 0xFFFF)), u16(static_cast<int>(v >> 16));
    } else {
      u16(static_cast<int>(v >> 16)), u16(static_cast<int>(v & 0xFFFF));
    }
  };
  p += little_endian ? "II" : "MM";
  u16(42);
  u32(8);  // IFD0 right after the header
  u16(1);  // one entry
  u16(0x0112), u16(type), u32(1);
  if (type == 4 && !little_endian) {
    u32(static_cast<uint32_t>(orientation));  // a LONG's value, big-endian: OpenCV reads its first 2 bytes (0)
  } else {
    u16(orientation), u16(0);
  }
  u32(0);  // no next IFD
  return p;
}

// A JPEG with APP1 segments inserted after its start-of-image marker, in order.
std::string with_app1(const std::string& jpeg, const std::vector<std::string>& payloads) {
  std::string segments;
  for (const auto& payload : payloads) {
    const size_t length = payload.size() + 2;
    segments += "\xFF\xE1";
    segments += static_cast<char>(length >> 8), segments += static_cast<char>(length & 0xFF);
    segments += payload;
  }
  return jpeg.substr(0, 2) + segments + jpeg.substr(2);
}

// A PNG with an eXIf chunk inserted after IHDR (before the image data, where libpng writes it).
std::string with_exif_chunk(const std::string& png, const std::string& tiff) {
  const size_t after_ihdr = 8 + 4 + 4 + 13 + 4;
  const std::string type_and_data = "eXIf" + tiff;
  const auto be32 = [](uint32_t v) {
    return std::string{static_cast<char>(v >> 24), static_cast<char>(v >> 16 & 0xFF), static_cast<char>(v >> 8 & 0xFF),
                       static_cast<char>(v & 0xFF)};
  };
  const uint32_t crc = static_cast<uint32_t>(
      crc32(0, reinterpret_cast<const Bytef*>(type_and_data.data()), static_cast<uInt>(type_and_data.size())));
  return png.substr(0, after_ihdr) + be32(static_cast<uint32_t>(tiff.size())) + type_and_data + be32(crc) +
         png.substr(after_ihdr);
}

TEST(PngWriter, RoundTripsThroughTheReader) {
  const auto dir = test::temp_dir();
  int n = 0;
  for (int type : {CV_8UC1, CV_8UC3, CV_8UC4}) {
    for (const cv::Size size : {cv::Size(1, 1), cv::Size(37, 5), cv::Size(96, 64)}) {
      for (int level : {-1, 0, 1, 9}) {
        const cv::Mat src = test_image(type, size, n, n % 2 == 0);
        const auto file = dir / ("img" + std::to_string(n++) + ".png");
        write_bytes(file, encode_png(src, PngEncoding{level}));
        ASSERT_TRUE(has_png_signature(file));
        const cv::Mat back = read_png_bgr(file);
        cv::Mat expected;  // what read_png_bgr gives: grey expanded, alpha dropped
        if (type == CV_8UC1) {
          cv::merge(std::vector<cv::Mat>{src, src, src}, expected);
        } else if (type == CV_8UC4) {
          std::vector<cv::Mat> planes;
          cv::split(src, planes);
          planes.pop_back();
          cv::merge(planes, expected);
        } else {
          expected = src;
        }
        ASSERT_EQ(back.size(), src.size());
        EXPECT_EQ(cv::norm(back, expected, cv::NORM_INF), 0.0) << file << " type " << type << " level " << level;
      }
    }
  }
}

TEST(PngWriter, RefusesWhatItCannotWrite) {
  EXPECT_THROW(encode_png(cv::Mat(4, 4, CV_16UC3, cv::Scalar(1, 2, 3))), Error);
  EXPECT_THROW(encode_png(cv::Mat(4, 4, CV_8UC2, cv::Scalar(1, 2))), Error);
  EXPECT_THROW(encode_png(cv::Mat()), Error);
  EXPECT_THROW(encode_png(cv::Mat(4, 4, CV_8UC3), PngEncoding{10}), Error);
}

// A damaged PNG gives one line naming the file and libpng's reason, and prints nothing itself.
TEST(PngReader, DamagedFilesAreOneLineErrorsAndPrintNothing) {
  const auto dir = test::temp_dir();
  const std::string bytes = encode_png(test_image(CV_8UC3, cv::Size(60, 40), 3, false));
  ASSERT_GT(bytes.size(), 200u);
  std::string corrupt = bytes;
  for (size_t i = 100; i < 140; ++i) corrupt[i] = 'x';  // inside the image data
  write_bytes(dir / "corrupt.png", corrupt);
  write_bytes(dir / "truncated.png", bytes.substr(0, bytes.size() / 2));
  for (const char* name : {"corrupt.png", "truncated.png"}) {
    testing::internal::CaptureStderr();
    const std::string msg = test::error_message([&] { read_bgr_image(dir / name); });
    const std::string printed = testing::internal::GetCapturedStderr();
    EXPECT_EQ(printed, "") << name;
    EXPECT_EQ(msg.rfind((dir / name).string() + ": not a readable PNG image (libpng: ", 0), 0u) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
}

TEST(JpegReader, DecodesWhatLibjpegWritesAndReadsByContent) {
  const auto dir = test::temp_dir();
  const cv::Mat bgr = test_image(CV_8UC3, cv::Size(41, 23), 5, true);
  write_bytes(dir / "a.png", encode_jpeg(bgr, 98));  // a JPEG under a PNG name: read by its signature
  ASSERT_TRUE(has_jpeg_signature(dir / "a.png"));
  ASSERT_FALSE(has_png_signature(dir / "a.png"));
  const cv::Mat back = read_bgr_image(dir / "a.png");
  ASSERT_EQ(back.type(), CV_8UC3);
  ASSERT_EQ(back.size(), bgr.size());
  EXPECT_LT(cv::norm(back, bgr, cv::NORM_L1) / static_cast<double>(bgr.total() * 3), 6.0);  // lossy, but close
  const cv::Mat grey = test_image(CV_8UC1, cv::Size(16, 9), 6, true);
  write_bytes(dir / "g.jpg", encode_jpeg(grey, 90));
  const cv::Mat g = read_jpeg_bgr(dir / "g.jpg");
  std::vector<cv::Mat> planes;
  cv::split(g, planes);
  ASSERT_EQ(planes.size(), 3u);
  EXPECT_EQ(cv::norm(planes[0], planes[1], cv::NORM_INF), 0.0);  // grey expands to three equal channels
  EXPECT_EQ(cv::norm(planes[0], planes[2], cv::NORM_INF), 0.0);
}

TEST(ExifOrientation, IsReadAsOpenCvReadsIt) {
  const auto of_app1 = [](const std::string& p) {
    return exif_orientation_of_app1(reinterpret_cast<const unsigned char*>(p.data()), p.size());
  };
  const auto of_tiff = [](const std::string& p) {
    return exif_orientation_of_tiff(reinterpret_cast<const unsigned char*>(p.data()), p.size());
  };
  for (bool little : {true, false}) {
    for (int o = 1; o <= 8; ++o) {
      EXPECT_EQ(of_app1(exif_payload(o, little)), o);
      EXPECT_EQ(of_tiff(exif_payload(o, little, false)), o);
    }
    EXPECT_EQ(of_app1(exif_payload(9, little)), 1);  // out of range: upright
    EXPECT_EQ(of_app1(exif_payload(6, little).substr(0, 20)), 1);  // the entry cut off
  }
  EXPECT_EQ(of_app1(exif_payload(6, true, true, 4)), 6);  // a LONG, little-endian: its low bytes come first
  EXPECT_EQ(of_app1(exif_payload(6, false, true, 4)), 1);  // big-endian: the first 2 bytes are 0
  EXPECT_EQ(of_app1("http://ns.adobe.com/xap/1.0/\0<x:xmpmeta/>"), 1);  // XMP: no orientation
  // A string entry whose data lies outside the block stops OpenCV's parser before a later orientation.
  std::string broken = exif_payload(6, true, false);
  broken[8] = 2;  // two entries
  const std::string make = std::string("\x0F\x01\x02\x00", 4) + std::string("\x40\x00\x00\x00", 4) +
                           std::string("\x00\x10\x00\x00", 4);  // MAKE, ASCII, 64 bytes at offset 4096
  broken.insert(10, make);
  EXPECT_EQ(of_tiff(broken), 1);
  std::string small = broken;
  small[10 + 4] = 4;  // 4 bytes: held in the entry itself
  EXPECT_EQ(of_tiff(small), 6);
  // The eight orientations turn a 2x3 image as EXIF defines them: orientation 6 is shown turned 90° clockwise.
  const cv::Mat_<uchar> m = (cv::Mat_<uchar>(2, 3) << 1, 2, 3, 4, 5, 6);
  cv::Mat r = m.clone();
  apply_exif_orientation(r, 6);
  const cv::Mat_<uchar> turned = (cv::Mat_<uchar>(3, 2) << 4, 1, 5, 2, 6, 3);
  EXPECT_EQ(cv::norm(r, turned, cv::NORM_INF), 0.0);
  r = m.clone();
  apply_exif_orientation(r, 3);
  const cv::Mat_<uchar> upside_down = (cv::Mat_<uchar>(2, 3) << 6, 5, 4, 3, 2, 1);
  EXPECT_EQ(cv::norm(r, upside_down, cv::NORM_INF), 0.0);
}

// A damaged JPEG is one line naming the file and libjpeg's reason, printed by nobody; a file that is neither PNG nor
// JPEG is refused by name; a CMYK JPEG is refused with its own line.
TEST(JpegReader, DamagedAndUnsupportedFilesAreOneLineErrors) {
  const auto dir = test::temp_dir();
  const std::string good = encode_jpeg(test_image(CV_8UC3, cv::Size(32, 16), 7, true), 90);
  write_bytes(dir / "header.jpg", good.substr(0, 40));  // cut inside the header
  write_bytes(dir / "garbage.jpg", std::string("\xFF\xD8\xFF", 3) + std::string(50, '\0'));  // no image after SOI
  for (const char* name : {"header.jpg", "garbage.jpg"}) {
    testing::internal::CaptureStderr();
    const std::string msg = test::error_message([&] { read_bgr_image(dir / name); });
    EXPECT_EQ(testing::internal::GetCapturedStderr(), "") << name;
    EXPECT_EQ(msg.rfind((dir / name).string() + ": not a readable JPEG image (libjpeg: ", 0), 0u) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
  }
  write_bytes(dir / "picture.bmp", "BM not an image we read");
  EXPECT_EQ(test::error_message([&] { read_bgr_image(dir / "picture.bmp"); }),
            (dir / "picture.bmp").string() + ": not a PNG or JPEG image (the two formats cvtocc reads)");
  // A CMYK JPEG, written by libjpeg.
  write_bytes(dir / "cmyk.jpg", encode_jpeg(cv::Mat(8, 8, CV_8UC4, cv::Scalar::all(100)), 75));
  EXPECT_EQ(test::error_message([&] { read_bgr_image(dir / "cmyk.jpg"); }),
            (dir / "cmyk.jpg").string() + ": a CMYK/YCCK JPEG (a print format); convert it to RGB or grey");
  // Cut inside the scan: libjpeg warns ("Premature end of JPEG file") and fills the rest, as cv::imread accepted.
  const size_t sos = good.find("\xFF\xDA", 0, 2);  // the start of scan: no table holds that pair
  ASSERT_NE(sos, std::string::npos);
  const size_t scan = sos + 2 + (static_cast<size_t>(static_cast<uint8_t>(good[sos + 2])) << 8 |
                                 static_cast<uint8_t>(good[sos + 3]));
  ASSERT_LT(scan + 8, good.size());
  write_bytes(dir / "short.jpg", good.substr(0, scan + (good.size() - scan) / 2));
  EXPECT_EQ(read_bgr_image(dir / "short.jpg").size(), cv::Size(32, 16));
}

#ifdef CVTOCC_TEST_HAVE_IMGCODECS

// The libpng decoder against OpenCV's on every kind of PNG OpenCV writes: 8- and 16-bit, grey, BGR and BGRA, random
// pixels, odd sizes.
TEST(PngReader, EqualsOpenCvOnEveryKindOfPng) {
  const auto dir = test::temp_dir();
  cv::RNG rng(7);
  int n = 0;
  for (int type : {CV_8UC1, CV_8UC3, CV_8UC4, CV_16UC1, CV_16UC3, CV_16UC4}) {
    for (const cv::Size size : {cv::Size(1, 1), cv::Size(37, 5), cv::Size(160, 96)}) {
      cv::Mat src(size, type);
      rng.fill(src, cv::RNG::UNIFORM, 0, CV_MAT_DEPTH(type) == CV_16U ? 65536 : 256);
      const auto file = dir / ("img" + std::to_string(n++) + ".png");
      ASSERT_TRUE(cv::imwrite(file.string(), src));
      ASSERT_TRUE(has_png_signature(file));
      const cv::Mat ours = read_png_bgr(file), ref = cv::imread(file.string(), cv::IMREAD_COLOR);
      ASSERT_EQ(ours.type(), CV_8UC3);
      ASSERT_EQ(ours.size(), ref.size());
      EXPECT_EQ(cv::norm(ours, ref, cv::NORM_INF), 0.0) << file << " type " << type;
    }
  }
}

// The encoder writes cv::imencode's bytes, byte for byte, with and without a compression level: so the synthetic
// generator's files and the pictures are what they were with imgcodecs.
TEST(PngWriter, WritesOpenCvsBytes) {
  int n = 0;
  for (int type : {CV_8UC1, CV_8UC3, CV_8UC4}) {
    for (const cv::Size size : {cv::Size(1, 1), cv::Size(37, 5), cv::Size(160, 96)}) {
      for (bool smooth : {false, true}) {
        const cv::Mat src = test_image(type, size, n++, smooth);
        for (int level : {-1, 0, 1, 6, 9}) {
          std::vector<uchar> ref;
          std::vector<int> params;
          if (level >= 0) params = {cv::IMWRITE_PNG_COMPRESSION, level};
          ASSERT_TRUE(cv::imencode(".png", src, ref, params));
          const std::string ours = encode_png(src, PngEncoding{level});
          EXPECT_TRUE(ours == std::string(ref.begin(), ref.end()))
              << "type " << type << " size " << size << " level " << level << ": " << ours.size() << " bytes against "
              << ref.size();
        }
      }
    }
  }
}

// The libjpeg decoder against OpenCV's on the JPEGs OpenCV writes: colour and grey, low and high quality, baseline
// and progressive, odd sizes; pixel for pixel.
TEST(JpegReader, EqualsOpenCvOnJpegsOpenCvWrites) {
  const auto dir = test::temp_dir();
  int n = 0;
  for (int type : {CV_8UC3, CV_8UC1}) {
    for (const cv::Size size : {cv::Size(1, 1), cv::Size(37, 5), cv::Size(161, 97)}) {
      for (int quality : {30, 95}) {
        for (int progressive : {0, 1}) {
          const cv::Mat src = test_image(type, size, n, n % 2 == 0);
          const auto file = dir / ("img" + std::to_string(n++) + ".jpg");
          ASSERT_TRUE(cv::imwrite(file.string(), src,
                                  {cv::IMWRITE_JPEG_QUALITY, quality, cv::IMWRITE_JPEG_PROGRESSIVE, progressive}));
          const cv::Mat ours = read_bgr_image(file), ref = cv::imread(file.string(), cv::IMREAD_COLOR);
          ASSERT_EQ(ours.type(), CV_8UC3);
          ASSERT_EQ(ours.size(), ref.size());
          EXPECT_EQ(cv::norm(ours, ref, cv::NORM_INF), 0.0) << file;
        }
      }
    }
  }
}

// The EXIF orientation, every value in both byte orders, applied as cv::imread applies it; and the cases where
// OpenCV's reading is its own: an XMP segment before the EXIF one (no orientation), a LONG orientation.
TEST(JpegReader, AppliesTheExifOrientationAsOpenCv) {
  const auto dir = test::temp_dir();
  std::vector<uchar> encoded;
  ASSERT_TRUE(cv::imencode(".jpg", test_image(CV_8UC3, cv::Size(40, 24), 9, true), encoded));
  const std::string jpeg(encoded.begin(), encoded.end());
  std::vector<std::pair<std::string, std::vector<std::string>>> cases;
  for (bool little : {true, false}) {
    for (int o = 1; o <= 8; ++o) {
      cases.push_back({"o" + std::to_string(o) + (little ? "ii" : "mm"), {exif_payload(o, little)}});
    }
  }
  const std::string xmp = std::string("http://ns.adobe.com/xap/1.0/\0", 29) + "<x:xmpmeta/>";
  cases.push_back({"xmp_first", {xmp, exif_payload(6, true)}});
  cases.push_back({"exif_first", {exif_payload(6, true), xmp}});
  cases.push_back({"long_ii", {exif_payload(6, true, true, 4)}});
  cases.push_back({"long_mm", {exif_payload(6, false, true, 4)}});
  for (const auto& [name, payloads] : cases) {
    const auto file = dir / (name + ".jpg");
    write_bytes(file, with_app1(jpeg, payloads));
    const cv::Mat ours = read_jpeg_bgr(file), ref = cv::imread(file.string(), cv::IMREAD_COLOR);
    ASSERT_EQ(ours.size(), ref.size()) << name;
    EXPECT_EQ(cv::norm(ours, ref, cv::NORM_INF), 0.0) << name;
  }
  EXPECT_EQ(read_jpeg_bgr(dir / "o6ii.jpg").size(), cv::Size(24, 40));  // turned: the cases are not all upright
  EXPECT_EQ(read_jpeg_bgr(dir / "xmp_first.jpg").size(), cv::Size(40, 24));
}

// A PNG's eXIf chunk turns the image as cv::imread turns it.
TEST(PngReader, AppliesTheExifOrientationAsOpenCv) {
  const auto dir = test::temp_dir();
  const std::string png = encode_png(test_image(CV_8UC3, cv::Size(40, 24), 11, false));
  for (bool little : {true, false}) {
    for (int o = 1; o <= 8; ++o) {
      const auto file = dir / ("o" + std::to_string(o) + (little ? "ii" : "mm") + ".png");
      write_bytes(file, with_exif_chunk(png, exif_payload(o, little, false)));
      const cv::Mat ours = read_png_bgr(file), ref = cv::imread(file.string(), cv::IMREAD_COLOR);
      ASSERT_EQ(ours.size(), ref.size()) << file;
      EXPECT_EQ(ours.size(), o >= 5 ? cv::Size(24, 40) : cv::Size(40, 24)) << file;
      EXPECT_EQ(cv::norm(ours, ref, cv::NORM_INF), 0.0) << file;
    }
  }
}

#endif  // CVTOCC_TEST_HAVE_IMGCODECS

}  // namespace
}  // namespace cvtocc
