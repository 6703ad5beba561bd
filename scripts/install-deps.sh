#!/usr/bin/env bash
# Installs what cvtocc needs to build, test and run, from Debian's packages by name.
# Idempotent: only packages that are not installed yet are passed to apt-get.
set -euo pipefail

packages=(
  # toolchain
  g++ cmake make pkg-config ccache git
  # LibTorch 1.13 (CPU, oneDNN) and a fast BLAS for its matrix products (the reference BLAS is ~50x slower)
  libtorch-dev libopenblas0-pthread
  # image I/O and resizing
  libopencv-dev
  # configs, CLI, manifests/reports, logs
  libyaml-cpp-dev libcli11-dev nlohmann-json3-dev libspdlog-dev libfmt-dev
  # npz (zip) members; PNG images decoded with our own error handler (one line, not libpng's stderr)
  zlib1g-dev libpng-dev
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  # tools/ converters and their tests
  python3 python3-numpy
  # tools/pth_to_safetensors.py (reads official .pth checkpoints; its test converts a small one)
  python3-torch
)

missing=()
for p in "${packages[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  [[ "$status" == "install ok installed" ]] || missing+=("$p")
done

if ((${#missing[@]} == 0)); then
  echo "install-deps: all ${#packages[@]} packages present"
  exit 0
fi

echo "install-deps: installing ${missing[*]}"
SUDO=""
if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
