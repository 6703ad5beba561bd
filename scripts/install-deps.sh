#!/usr/bin/env bash
# Installs what cvtocc needs to build, test and run, from Debian's packages by name.
# Idempotent: only packages that are not installed yet are passed to apt-get.
#   scripts/install-deps.sh                 what the build, the tests and the demo need
#   scripts/install-deps.sh --sanitizers    also clang with its sanitizer and libFuzzer runtimes and OpenMP
#                                           (make test-asan, make fuzz)
set -euo pipefail

packages=(
  # toolchain
  g++ cmake make pkg-config ccache git
  # LibTorch 1.13 (CPU, oneDNN) and a fast BLAS for its matrix products (the reference BLAS is ~50x slower),
  # the OpenMP build of OpenBLAS (see select_openmp_blas below)
  libtorch-dev libopenblas0-openmp
  # images: OpenCV's core and imgproc (the image type, resizing); libopencv-dev also brings its CMake package and
  # imgcodecs, the reference of the image codecs' tests (the library reads PNG with libpng and JPEG with libjpeg)
  libopencv-dev libjpeg-dev
  # configs, CLI, manifests/reports, logs
  libyaml-cpp-dev libcli11-dev nlohmann-json3-dev libspdlog-dev libfmt-dev
  # npz (zip) members; PNG images decoded with our own error handler (one line, not libpng's stderr)
  zlib1g-dev libpng-dev
  # c10d's Gloo headers: data-parallel training across processes (train --nproc, torchrun)
  libgloo-dev
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  # tools/ converters and their tests
  python3 python3-numpy
  # tools/pth_to_safetensors.py (reads official .pth checkpoints; its test converts a small one), and the ops as a
  # PyTorch extension (python/cvtocc_ops: built against python3-torch with its headers, pybind11 and setuptools)
  python3-torch python3-dev python3-setuptools pybind11-dev ninja-build
  # cvtocc view: three.js from the npm package pinned in src/cvtocc/viz/web/package.json (compiled into the
  # binary); the viewer's browser test drives Debian's Chromium with playwright-core from the same package
  nodejs chromium
)

if [[ "${1:-}" == "--sanitizers" ]]; then
  packages+=(clang libclang-rt-dev libomp-dev)
elif [[ -n "${1:-}" ]]; then
  echo "install-deps: unknown option '$1' (expected --sanitizers or nothing)" >&2
  exit 2
fi

SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi

# OpenBLAS built on OpenMP runs its matrix products on LibTorch's own OpenMP threads; the pthread build (which
# Debian prefers when both are installed) keeps a second pool of threads that spin in sched_yield beside
# LibTorch's, and on a 2-core machine the two fight for the cores (`cvtocc bench train` of the tiny CVT-Occ
# step, 2026-12-17: 0.63-0.74 s with the pthread build, 0.57 s with the OpenMP one). Points the libblas.so.3
# liblapack.so.3 and libopenblas.so.0 alternatives at the OpenMP build when they point elsewhere.
select_openmp_blas() {
  local multiarch lib alt target current
  multiarch=$(gcc -print-multiarch 2>/dev/null || echo x86_64-linux-gnu)
  for lib in libblas.so.3 liblapack.so.3 libopenblas.so.0; do
    alt="$lib-$multiarch"
    target="/usr/lib/$multiarch/openblas-openmp/$lib"
    [[ -e "$target" ]] || continue
    update-alternatives --query "$alt" > /dev/null 2>&1 || continue  # the group is not registered
    current=$(update-alternatives --query "$alt" 2>/dev/null | awk '/^Value:/ {print $2}' || true)
    if [[ "$current" != "$target" ]]; then
      echo "install-deps: $alt -> $target"
      $SUDO update-alternatives --set "$alt" "$target" > /dev/null
    fi
  done
}

# Node.js builds that bundle npm (NodeSource's) have no separate npm package.
command -v npm > /dev/null 2>&1 || packages+=(npm)

# three.js and the browser test's driver, at the versions package-lock.json pins (npm registry).
install_web_packages() {
  local web
  web="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/src/cvtocc/viz/web"
  if [[ -e "$web/node_modules/three/build/three.min.js" && -e "$web/node_modules/playwright-core/package.json" &&
        -e "$web/node_modules/pngjs/package.json" ]]; then
    return
  fi
  echo "install-deps: npm ci in $web"
  # Optional for the build (without three.js `cvtocc view` says how to get it, the browser test is off).
  if ! npm ci --prefix "$web" --no-audit --no-fund --loglevel=error; then
    echo "install-deps: warning: npm ci failed (no npm registry?): the viewer and its browser test are off" >&2
  fi
}

missing=()
for p in "${packages[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  [[ "$status" == "install ok installed" ]] || missing+=("$p")
done

if ((${#missing[@]} == 0)); then
  echo "install-deps: all ${#packages[@]} packages present"
  select_openmp_blas
  install_web_packages
  exit 0
fi

echo "install-deps: installing ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
select_openmp_blas
install_web_packages
