#include "cvtocc/data/png_writer.h"

#include <png.h>
#include <zlib.h>

#include <csetjmp>
#include <cstdio>
#include <vector>

#include "cvtocc/core/error.h"

namespace cvtocc {

namespace {

struct PngWriteState {
  std::jmp_buf jump;
  char message[256] = {0};
  std::string* out = nullptr;
};

void on_png_write_error(png_structp png, png_const_charp msg) {
  auto* s = static_cast<PngWriteState*>(png_get_error_ptr(png));
  std::snprintf(s->message, sizeof s->message, "%s", msg ? msg : "unknown error");
  std::longjmp(s->jump, 1);
}

void on_png_write_warning(png_structp, png_const_charp) {}

void append_bytes(png_structp png, png_bytep data, png_size_t length) {
  auto* s = static_cast<PngWriteState*>(png_get_io_ptr(png));
  s->out->append(reinterpret_cast<const char*>(data), length);
}

void no_flush(png_structp) {}

struct PngWriteGuard {
  png_structp png = nullptr;
  png_infop info = nullptr;
  ~PngWriteGuard() {
    if (png) png_destroy_write_struct(&png, info ? &info : nullptr);
  }
};

// The libpng calls of OpenCV 4's PngEncoder::write for an 8-bit image, in its order. No C++ object lives in this
// frame, so the longjmp of an error skips no destructor.
bool write_image(png_structp png, png_infop info, PngWriteState* state, png_bytep* rows, png_uint_32 width,
                 png_uint_32 height, int color_type, int level) {
  if (setjmp(state->jump)) return false;
  png_set_write_fn(png, state, append_bytes, no_flush);
  int strategy = Z_RLE;
  if (level >= 0) {
    png_set_compression_level(png, level);
    strategy = Z_DEFAULT_STRATEGY;
  } else {
    png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_FILTER_SUB);
    png_set_compression_level(png, Z_BEST_SPEED);
  }
  png_set_compression_strategy(png, strategy);
  png_set_IHDR(png, info, width, height, 8, color_type, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  png_write_info(png, info);
  png_set_bgr(png);
  png_write_image(png, rows);
  png_write_end(png, info);
  return true;
}

}  // namespace

std::string encode_png(const cv::Mat& image, PngEncoding encoding) {
  CVTOCC_INTERNAL_CHECK(image.depth() == CV_8U && (image.channels() == 1 || image.channels() == 3 || image.channels() == 4),
                        "encode_png: expected an 8-bit image with 1, 3 or 4 channels, got type ", image.type());
  CVTOCC_INTERNAL_CHECK(!image.empty() && image.dims == 2, "encode_png: expected a non-empty 2-D image");
  CVTOCC_INTERNAL_CHECK(encoding.level >= -1 && encoding.level <= 9, "encode_png: level ", encoding.level,
                        " is not -1 or 0-9");
  const int color_type = image.channels() == 1   ? PNG_COLOR_TYPE_GRAY
                         : image.channels() == 3 ? PNG_COLOR_TYPE_RGB
                                                 : PNG_COLOR_TYPE_RGBA;
  std::string out;
  PngWriteState state;
  state.out = &out;
  PngWriteGuard guard;
  guard.png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &state, on_png_write_error, on_png_write_warning);
  if (guard.png) guard.info = png_create_info_struct(guard.png);
  CVTOCC_INTERNAL_CHECK(guard.png && guard.info, "encode_png: libpng could not start");
  std::vector<png_bytep> rows(static_cast<size_t>(image.rows));
  for (int y = 0; y < image.rows; ++y) rows[static_cast<size_t>(y)] = const_cast<png_bytep>(image.ptr<png_byte>(y));
  const bool ok = write_image(guard.png, guard.info, &state, rows.data(), static_cast<png_uint_32>(image.cols),
                              static_cast<png_uint_32>(image.rows), color_type, encoding.level);
  CVTOCC_INTERNAL_CHECK(ok, "encode_png: libpng: ", state.message);
  return out;
}

}  // namespace cvtocc
