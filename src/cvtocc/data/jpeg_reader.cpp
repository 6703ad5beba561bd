#include "cvtocc/data/jpeg_reader.h"

#include <cerrno>
#include <csetjmp>
#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

// jpeglib.h needs FILE and size_t declared before it.
#include <jpeglib.h>
#include <spdlog/spdlog.h>

#include "cvtocc/core/error.h"
#include "cvtocc/data/exif_orientation.h"

namespace cvtocc {

namespace {

struct FileCloser {
  std::FILE* f;
  ~FileCloser() {
    if (f) std::fclose(f);
  }
};

// libjpeg reports a fatal error by calling error_exit, which must not return: it longjmps back into the phase that
// is running. Warnings (msg_level -1: corrupt but decodable data) are kept, the first of them, for one log line.
struct JpegDiagnostics {
  jpeg_error_mgr manager;  // first: libjpeg hands back a pointer to it
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX] = {0};
  char warning[JMSG_LENGTH_MAX] = {0};
  int warnings = 0;
};

void on_jpeg_error(j_common_ptr cinfo) {
  auto* d = reinterpret_cast<JpegDiagnostics*>(cinfo->err);
  (*cinfo->err->format_message)(cinfo, d->message);
  std::longjmp(d->jump, 1);
}

void on_jpeg_message(j_common_ptr cinfo, int msg_level) {
  if (msg_level >= 0) return;  // trace messages
  auto* d = reinterpret_cast<JpegDiagnostics*>(cinfo->err);
  if (d->warnings++ == 0) (*cinfo->err->format_message)(cinfo, d->warning);
}

constexpr unsigned kApp1 = JPEG_APP0 + 1;

// The two libjpeg phases. Each returns false with diag->message set when libjpeg reports an error; neither has a
// C++ object in its frame, so the longjmp back into it skips no destructor and reads no clobbered local.
bool read_header(jpeg_decompress_struct* cinfo, std::FILE* f, JpegDiagnostics* diag, int* components) {
  if (setjmp(diag->jump)) return false;
  jpeg_stdio_src(cinfo, f);
  jpeg_save_markers(cinfo, kApp1, 0xFFFF);
  jpeg_read_header(cinfo, TRUE);
  *components = cinfo->num_components;
  if (*components == 4) return true;  // refused by the caller, with its own message
  // OpenCV's decoder for IMREAD_COLOR: libjpeg-turbo's BGR output, grey included; every other setting the default.
  cinfo->out_color_space = JCS_EXT_BGR;
  cinfo->out_color_components = 3;
  jpeg_start_decompress(cinfo);
  return true;
}

bool read_pixels(jpeg_decompress_struct* cinfo, JpegDiagnostics* diag, unsigned char* pixels, size_t stride) {
  if (setjmp(diag->jump)) return false;
  while (cinfo->output_scanline < cinfo->output_height) {
    JSAMPROW row = pixels + stride * cinfo->output_scanline;
    jpeg_read_scanlines(cinfo, &row, 1);
  }
  jpeg_finish_decompress(cinfo);
  return true;
}

struct JpegGuard {
  jpeg_decompress_struct* cinfo;
  ~JpegGuard() { jpeg_destroy_decompress(cinfo); }
};

}  // namespace

bool has_jpeg_signature(const std::filesystem::path& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return false;
  FileCloser closer{f};
  unsigned char sig[3];
  return std::fread(sig, 1, 3, f) == 3 && sig[0] == 0xFF && sig[1] == 0xD8 && sig[2] == 0xFF;
}

cv::Mat read_jpeg_bgr(const std::filesystem::path& path) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) throw input_error(path.string(), ": cannot open: ", std::strerror(errno));
  FileCloser closer{f};
  jpeg_decompress_struct cinfo;
  JpegDiagnostics diag;
  cinfo.err = jpeg_std_error(&diag.manager);
  diag.manager.error_exit = on_jpeg_error;
  diag.manager.emit_message = on_jpeg_message;
  jpeg_create_decompress(&cinfo);  // cannot fail without memory, which libjpeg reports through error_exit
  JpegGuard guard{&cinfo};
  const auto fail = [&] {
    return input_error(path.string(), ": not a readable JPEG image (libjpeg: ", diag.message, ")");
  };
  int components = 0;
  if (!read_header(&cinfo, f, &diag, &components)) throw fail();
  if (components == 4) {
    throw input_error(path.string(), ": a CMYK/YCCK JPEG (a print format); convert it to RGB or grey");
  }
  // The saved markers live in libjpeg's image pool, which jpeg_finish_decompress frees: read them before the pixels.
  int orientation = 1;
  for (jpeg_saved_marker_ptr m = cinfo.marker_list; m != nullptr; m = m->next) {
    // OpenCV reads the first APP1 segment, whatever it holds (an XMP one first means no orientation).
    if (m->marker == kApp1) {
      orientation = exif_orientation_of_app1(m->data, m->data_length);
      break;
    }
  }
  cv::Mat out(static_cast<int>(cinfo.output_height), static_cast<int>(cinfo.output_width), CV_8UC3);
  if (!read_pixels(&cinfo, &diag, out.data, out.step[0])) throw fail();
  if (diag.warnings > 0) {
    spdlog::warn("{}: decoded with {} libjpeg warning(s), the first: {}", path.string(), diag.warnings, diag.warning);
  }
  apply_exif_orientation(out, orientation);
  return out;
}

}  // namespace cvtocc
