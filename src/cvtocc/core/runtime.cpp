#include "cvtocc/core/runtime.h"

#include <dlfcn.h>
#include <link.h>
#if defined(__GLIBC__)
#include <malloc.h>
#endif

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <sstream>
#include <thread>
#include <vector>

#include <ATen/Parallel.h>
#include <torch/cuda.h>
#include <torch/version.h>

#include "cvtocc/core/build_config.h"

namespace cvtocc {

bool keep_freed_memory_in_heap() {
#if defined(__GLIBC__)
  return mallopt(M_MMAP_THRESHOLD, 32 << 20) == 1 && mallopt(M_TRIM_THRESHOLD, std::numeric_limits<int>::max()) == 1 &&
         mallopt(M_TOP_PAD, 256 << 20) == 1;
#else
  return false;
#endif
}

int hardware_threads() {
  const unsigned n = std::thread::hardware_concurrency();
  return n == 0 ? 1 : static_cast<int>(n);
}

int set_num_threads(int n) {
  const int count = n > 0 ? n : hardware_threads();
  at::set_num_threads(count);
  return at::get_num_threads();
}

int parallel_for_threads() {
  std::vector<int> seen(64, -1);
  at::parallel_for(0, 64, 1, [&](int64_t a, int64_t b) {
    for (int64_t i = a; i < b; ++i) seen[static_cast<size_t>(i)] = at::get_thread_num();
  });
  std::sort(seen.begin(), seen.end());
  return static_cast<int>(std::unique(seen.begin(), seen.end()) - seen.begin());
}

namespace {

int collect_blas(struct dl_phdr_info* info, size_t, void* data) {
  auto* found = static_cast<std::vector<std::string>*>(data);
  const std::string name = info->dlpi_name ? info->dlpi_name : "";
  if (name.find("blas") != std::string::npos || name.find("mkl") != std::string::npos) {
    char* real = ::realpath(name.c_str(), nullptr);
    found->push_back(real ? real : name);
    std::free(real);
  }
  return 0;
}

std::string detect_blas() {
  std::ostringstream out;
  // OpenBLAS reports its build (core type, threading) when it is the loaded BLAS.
  using ConfigFn = char* (*)();
  if (auto fn = reinterpret_cast<ConfigFn>(::dlsym(RTLD_DEFAULT, "openblas_get_config"))) {
    out << fn();
    using ThreadsFn = int (*)();
    if (auto threads = reinterpret_cast<ThreadsFn>(::dlsym(RTLD_DEFAULT, "openblas_get_num_threads"))) {
      out << ", " << threads() << " threads";
    }
  }
  std::vector<std::string> libs;
  dl_iterate_phdr(collect_blas, &libs);
  for (const auto& lib : libs) out << (out.tellp() > 0 ? "; " : "") << lib;
  std::string text = out.str();
  if (text.empty()) {
    // A LibTorch that links its BLAS statically (MKL in PyTorch's own builds) loads no separate library.
    const std::string config = at::show_config();
    const auto pos = config.find("BLAS_INFO=");
    text = pos == std::string::npos ? "unknown"
                                    : "built-in " + config.substr(pos + 10, config.find_first_of(",\n", pos) - pos - 10);
  }
  const std::string lower = text;
  if (lower.find("libblas.so") != std::string::npos && lower.find("openblas") == std::string::npos) {
    text += " (reference BLAS: install libopenblas0-pthread, matrix products are ~50x slower without it)";
  }
  return text;
}

}  // namespace

BuildInfo build_info() {
  BuildInfo info;
  info.version = CVTOCC_VERSION_STRING;
  info.commit = build_commit();
  info.build_type = CVTOCC_BUILD_TYPE;
  info.torch_version = TORCH_VERSION;
  info.cuda_build = std::string(CVTOCC_CUDA_BUILD_FLAG) == "ON";
  info.cuda_available = torch::cuda::is_available();
  info.cuda_devices = info.cuda_available ? static_cast<int>(torch::cuda::device_count()) : 0;
  info.threads = at::get_num_threads();
  info.parallel_threads = parallel_for_threads();
  info.blas = detect_blas();
  return info;
}

std::string build_report() {
  const BuildInfo info = build_info();
  std::ostringstream out;
  out << "cvtocc " << info.version << " (commit " << info.commit << ", " << info.build_type << ")\n"
      << "LibTorch: " << info.torch_version << (info.cuda_build ? " with CUDA" : " CPU") << "\n"
      << "CUDA available: " << (info.cuda_available ? "yes" : "no");
  if (info.cuda_available) out << " (" << info.cuda_devices << " device(s))";
  out << "\n"
      << "threads: " << info.threads << " of " << hardware_threads() << " cores (kernels' parallel_for runs on "
      << info.parallel_threads << ")\n"
      << "BLAS: " << info.blas << "\n";
  return out.str();
}

}  // namespace cvtocc

namespace cvtocc {

namespace {
int64_t proc_status_kib(const char* key) {
  std::FILE* f = std::fopen("/proc/self/status", "r");
  if (!f) return 0;
  char line[256];
  int64_t kib = 0;
  const size_t n = std::strlen(key);
  while (std::fgets(line, sizeof line, f)) {
    if (std::strncmp(line, key, n) == 0) {
      kib = std::atoll(line + n);
      break;
    }
  }
  std::fclose(f);
  return kib;
}
}  // namespace

int64_t peak_rss_bytes() { return proc_status_kib("VmHWM:") * 1024; }
int64_t current_rss_bytes() { return proc_status_kib("VmRSS:") * 1024; }

bool reset_peak_rss() {
  std::FILE* f = std::fopen("/proc/self/clear_refs", "w");
  if (!f) return false;
  const bool ok = std::fputs("5", f) >= 0;
  return std::fclose(f) == 0 && ok;
}

}  // namespace cvtocc
