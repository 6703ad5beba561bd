#!/usr/bin/env bash
# Builds cvtocc_ops against the PyTorch of $PYTHON (default: Debian's /usr/bin/python3 with python3-torch) and runs
# its tests (python/tests). ctest runs it as python.ops; `make python` runs the build alone.
#   python/build_and_test.sh [--build-only]
# Exit 77 (ctest: skipped) when that Python has no torch: the C++ build and its tests do not need it.
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
PYTHON=${PYTHON:-/usr/bin/python3}
if ! PY=$(command -v "$PYTHON"); then
  echo "cvtocc_ops: no Python '$PYTHON' here: skipped" >&2
  exit 77
fi
PYTHON=$PY
if [[ $("$PYTHON" -c "import importlib.util as u; print(int(u.find_spec('torch') is not None))" 2>/dev/null) != 1 ]]; then
  echo "cvtocc_ops: $PYTHON has no torch (Debian: python3-torch; scripts/install-deps.sh installs it): skipped" >&2
  exit 77
fi
"$PYTHON" -c "import torch" || { echo "cvtocc_ops: $PYTHON has torch, but it does not import (above)" >&2; exit 1; }
# The object files go to BUILD_TEMP (default build/python, ignored); ccache where it is installed.
BUILD_TEMP=${BUILD_TEMP:-$HERE/../build/python}
export MAX_JOBS=${MAX_JOBS:-$(nproc 2>/dev/null || echo 2)}
if [[ -d /usr/lib/ccache && -z "${CXX:-}" ]]; then export PATH="/usr/lib/ccache:$PATH"; fi  # Debian's ccache c++
cd "$HERE"
mkdir -p "$BUILD_TEMP"
"$PYTHON" setup.py -q build_ext --inplace --build-temp "$BUILD_TEMP" > "$BUILD_TEMP/build.log" 2>&1 ||
  { tail -40 "$BUILD_TEMP/build.log" >&2; echo "cvtocc_ops: the build failed (log: $BUILD_TEMP/build.log)" >&2; exit 1; }
echo "cvtocc_ops: built $(ls "$HERE"/cvtocc_ops/_ops*.so)"
[[ "${1:-}" == "--build-only" ]] && exit 0
PYTHONPATH="$HERE${PYTHONPATH:+:$PYTHONPATH}" OMP_NUM_THREADS=${OMP_NUM_THREADS:-2} \
  "$PYTHON" -m unittest discover -s "$HERE/tests" -t "$HERE/tests"
