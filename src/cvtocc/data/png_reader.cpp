#include "cvtocc/data/png_reader.h"

#include <png.h>

#include <cerrno>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

#include "cvtocc/core/error.h"
#include "cvtocc/data/exif_orientation.h"

namespace cvtocc {

namespace {

// libpng reports errors by calling error_fn, which must not return: it longjmps back into the phase that is
// running (read_header or read_pixels).
struct PngDiagnostics {
  std::jmp_buf jump;
  char message[256] = {0};
};

void on_png_error(png_structp png, png_const_charp msg) {
  auto* d = static_cast<PngDiagnostics*>(png_get_error_ptr(png));
  std::snprintf(d->message, sizeof d->message, "%s", msg ? msg : "unknown error");
  std::longjmp(d->jump, 1);
}

void on_png_warning(png_structp, png_const_charp) {}  // benign chunk warnings: neither printed nor fatal

struct FileCloser {
  std::FILE* f;
  ~FileCloser() {
    if (f) std::fclose(f);
  }
};

}  // namespace

bool has_png_signature(const std::filesystem::path& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return false;
  FileCloser closer{f};
  unsigned char sig[8];
  return std::fread(sig, 1, 8, f) == 8 && png_sig_cmp(sig, 0, 8) == 0;
}

namespace {

// The two libpng phases. Each returns false with diag->message set when libpng reports an error; neither has a
// C++ object in its frame, so the longjmp back into it skips no destructor and reads no clobbered local.
bool read_header(png_structp png, png_infop info, std::FILE* f, PngDiagnostics* diag, png_uint_32* width,
                 png_uint_32* height) {
  if (setjmp(diag->jump)) return false;
  png_init_io(png, f);
  png_read_info(png, info);
  int depth = 0, color = 0;
  png_get_IHDR(png, info, width, height, &depth, &color, nullptr, nullptr, nullptr);
  // The transformations of OpenCV's PNG decoder for IMREAD_COLOR.
  if (depth == 16) png_set_strip_16(png);
  if (color == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(png);
  if ((color & PNG_COLOR_MASK_COLOR) == 0 && depth < 8) png_set_expand_gray_1_2_4_to_8(png);
  if (png_get_valid(png, info, PNG_INFO_tRNS)) png_set_tRNS_to_alpha(png);
  png_set_strip_alpha(png);
  if ((color & PNG_COLOR_MASK_COLOR) == 0) png_set_gray_to_rgb(png);
  png_set_bgr(png);
  png_set_interlace_handling(png);
  png_read_update_info(png, info);
  if (png_get_rowbytes(png, info) != static_cast<png_size_t>(*width) * 3) {
    png_error(png, "unexpected row layout after the colour transformations");
  }
  return true;
}

// The pixels, then the chunks after them (an eXIf chunk may follow the image data) into end_info.
bool read_pixels(png_structp png, png_infop end_info, png_bytep* rows, PngDiagnostics* diag) {
  if (setjmp(diag->jump)) return false;
  png_read_image(png, rows);
  png_read_end(png, end_info);
  return true;
}

// The EXIF orientation of an eXIf chunk before or after the image data, as OpenCV's PNG decoder reads it.
int png_orientation(png_structp png, png_infop info, png_infop end_info) {
#ifdef PNG_eXIf_SUPPORTED
  png_uint_32 size = 0;
  png_bytep exif = nullptr;
  if (png_get_valid(png, info, PNG_INFO_eXIf)) {
    png_get_eXIf_1(png, info, &size, &exif);
  } else if (png_get_valid(png, end_info, PNG_INFO_eXIf)) {
    png_get_eXIf_1(png, end_info, &size, &exif);
  }
  if (exif != nullptr && size > 0) return exif_orientation_of_tiff(exif, size);
#endif
  return 1;
}

// Destroys the read and info structs on every path out of read_png_bgr.
struct PngReadGuard {
  png_structp png = nullptr;
  png_infop info = nullptr;
  png_infop end_info = nullptr;
  ~PngReadGuard() {
    if (png) png_destroy_read_struct(&png, info ? &info : nullptr, end_info ? &end_info : nullptr);
  }
};

}  // namespace

cv::Mat read_png_bgr(const std::filesystem::path& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) throw input_error(path.string(), ": cannot open: ", std::strerror(errno));
  FileCloser closer{f};
  PngDiagnostics diag;
  PngReadGuard guard;
  guard.png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &diag, on_png_error, on_png_warning);
  if (guard.png) guard.info = png_create_info_struct(guard.png);
  if (guard.info) guard.end_info = png_create_info_struct(guard.png);
  if (!guard.png || !guard.info || !guard.end_info) {
    throw input_error(path.string(), ": cannot decode: libpng could not start");
  }
  const auto fail = [&] {
    return input_error(path.string(), ": not a readable PNG image (libpng: ", diag.message, ")");
  };
  png_uint_32 width = 0, height = 0;
  if (!read_header(guard.png, guard.info, f, &diag, &width, &height)) throw fail();
  cv::Mat out(static_cast<int>(height), static_cast<int>(width), CV_8UC3);
  std::vector<png_bytep> rows(height);
  for (png_uint_32 y = 0; y < height; ++y) rows[y] = out.ptr<png_byte>(static_cast<int>(y));
  if (!read_pixels(guard.png, guard.end_info, rows.data(), &diag)) throw fail();
  apply_exif_orientation(out, png_orientation(guard.png, guard.info, guard.end_info));
  return out;
}

}  // namespace cvtocc
