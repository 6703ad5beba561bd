#!/usr/bin/env bash
# Rehearses the GPU kit on a machine without a GPU (issue 38): scripts/gpu-check.sh with the CPU as the device under
# test and a fresh build folder, run in a private mount namespace where this machine's copies of the kit's
# development files are hidden (overlays on /usr/include, /usr/lib/<multiarch> and /usr/share with those files
# deleted in the overlay only), so that the build can take its C++ headers, link libraries and CMake packages from
# nowhere but the kit's prefix. Hidden: every file of the kit's -dev packages that this machine has, and every file
# of this machine's other OpenCV -dev packages (libopencv-dev's CMake package would otherwise point at the system's
# headers). Nothing outside the namespace changes. Needs root (unshare -m, overlayfs) and a kit (scripts/gpu-kit.sh).
#   scripts/gpu-kit-rehearsal.sh [--jobs N] [--keep-build]
# Its log and figures go to OUT (default work_dirs/gpu-kit-rehearsal); the build folder is OUT/build.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
KIT=$(realpath -m "${GPU_KIT:-$ROOT/work_dirs/gpu-kit}")
OUT=$(realpath -m "${OUT:-$ROOT/work_dirs/gpu-kit-rehearsal}")
JOBS=2
FRESH=1
while [[ $# -gt 0 ]]; do
  case "$1" in
    --jobs) JOBS=$2; shift 2 ;;
    --keep-build) FRESH=0; shift ;;  # reuse OUT/build, made by an earlier rehearsal (the same hidden files)
    *) echo "gpu-kit-rehearsal: unknown option '$1' (expected --jobs N or --keep-build)" >&2; exit 2 ;;
  esac
done
[[ $(id -u) -eq 0 ]] || { echo "gpu-kit-rehearsal: needs root (a private mount namespace with overlays)" >&2; exit 2; }
compgen -G "$KIT/*.deb" > /dev/null || { echo "gpu-kit-rehearsal: no kit in $KIT (scripts/gpu-kit.sh makes one)" >&2; exit 2; }
MULTIARCH=$(gcc -print-multiarch)
mkdir -p "$OUT"
HIDE=$OUT/hidden.txt
{
  for deb in "$KIT"/*-dev_*.deb; do dpkg-deb -c "$deb" | awk '$1 !~ /^d/ {print $6}' | sed 's|^\./|/|'; done
  for pkg in $(dpkg-query -W -f '${Package}\n' 'libopencv*-dev' 2> /dev/null); do
    dpkg-query -W -f '${Status}\n' "$pkg" 2> /dev/null | grep -q 'install ok installed' && dpkg -L "$pkg"
  done
} | grep -E "^/usr/(include|lib/$MULTIARCH|share)/" | sort -u | while read -r p; do
  [[ -e "$p" || -L "$p" ]] && [[ ! -d "$p" || -L "$p" ]] && echo "$p"
done > "$HIDE"
echo "gpu-kit-rehearsal: hiding $(wc -l < "$HIDE") of this machine's files (listed in $HIDE); building in $OUT/build"
[[ $FRESH -eq 1 ]] && rm -rf "$OUT/build"
exec unshare -m bash -c '
  set -euo pipefail
  mount --make-rprivate /
  layers=$(mktemp -d)
  mount -t tmpfs cvtocc-rehearsal "$layers"
  for dir in /usr/include "/usr/lib/'"$MULTIARCH"'" /usr/share; do
    name=$(echo "$dir" | tr / _)
    mkdir -p "$layers/$name.upper" "$layers/$name.work"
    mount -t overlay overlay -o "lowerdir=$dir,upperdir=$layers/$name.upper,workdir=$layers/$name.work" "$dir"
  done
  xargs -d "\n" rm -f < "'"$HIDE"'"
  for probe in /usr/include/opencv4/opencv2/core.hpp /usr/include/yaml-cpp/yaml.h /usr/include/png.h; do
    if [[ -e $probe ]]; then echo "gpu-kit-rehearsal: $probe is still visible" >&2; exit 1; fi
  done
  GPU_CHECK_DEVICE=cpu GPU_CHECK_BUILD="'"$OUT/build"'" OUT="'"$OUT"'" GPU_KIT="'"$KIT"'" \
    PYTHON=${PYTHON:-/usr/bin/python3} "'"$ROOT/scripts/gpu-check.sh"'" --jobs '"$JOBS"'
'
