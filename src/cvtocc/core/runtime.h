// Process-wide runtime set-up and the build report behind `cvtocc --version`.
#pragma once

#include <string>

namespace cvtocc {

/// Sets LibTorch's intra-op thread count. n <= 0 means all cores (Debian's LibTorch starts with one).
/// Returns the count in effect.
int set_num_threads(int n);

/// Keeps freed memory in glibc's heap instead of returning it to the system after every tensor: large
/// allocations below 32 MiB come from the heap (M_MMAP_THRESHOLD), the heap keeps up to 2 GiB free at its top
/// (M_TRIM_THRESHOLD) and grows 256 MiB at a time (M_TOP_PAD). Tensor-sized blocks are otherwise mapped and
/// unmapped on every use, and their page faults dominate CPU time on a virtual machine (paper-scale
/// forward on the 2-core VM: 65 s -> 48 s). The CLI calls it first thing; embedders may. False where not glibc.
bool keep_freed_memory_in_heap();

/// Cores visible to this process.
int hardware_threads();

/// The distinct threads one at::parallel_for over 64 items actually ran on, in code compiled as cvtocc's own
/// kernels are. ATen's parallel_for is a header template: with the OpenMP backend it runs serially in code
/// compiled without OpenMP, which this detects (the build requires OpenMP for that reason).
int parallel_for_threads();

/// What a bug report needs to know about this build and this machine.
struct BuildInfo {
  std::string version;          ///< cvtocc version (CMake project version)
  std::string commit;           ///< `git describe` of the source tree at build time
  std::string build_type;       ///< Release, Debug, ...
  std::string torch_version;    ///< LibTorch version the binary was compiled against
  bool cuda_build = false;      ///< compiled against a LibTorch with CUDA
  bool cuda_available = false;  ///< a CUDA device is usable now
  int cuda_devices = 0;
  int threads = 0;              ///< intra-op threads in effect
  int parallel_threads = 0;     ///< threads a parallel_for in cvtocc's kernels runs on (parallel_for_threads)
  std::string blas;             ///< the BLAS library actually loaded (OpenBLAS config string or path)
};

BuildInfo build_info();
/// Multi-line "key: value" text of build_info().
std::string build_report();

/// The git commit recorded at build time (generated file).
const char* build_commit();

}  // namespace cvtocc

namespace cvtocc {

/// Peak resident set size of this process in bytes (VmHWM), 0 where /proc is unavailable.
int64_t peak_rss_bytes();
/// Current resident set size in bytes (VmRSS), 0 where /proc is unavailable.
int64_t current_rss_bytes();
/// Resets the peak to the current RSS (Linux /proc/self/clear_refs "5"); false where unsupported.
bool reset_peak_rss();

}  // namespace cvtocc
