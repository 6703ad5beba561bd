"""Builds cvtocc_ops, cvtocc's custom ops as a PyTorch extension, from the C++ library's own op sources.

    python3 python/setup.py build_ext --inplace     # or: make python

The extension is built against the PyTorch of the Python that runs this (Debian's python3-torch here; PyTorch 2.x
on a GPU machine). Besides PyTorch it needs the headers of spdlog and fmt (the ops' one log line; both used
header-only): from the system, or from a prefix given as CVTOCC_DEPS_PREFIX (the GPU kit's, scripts/gpu-kit.sh),
whose usr/include is searched first.
"""
import os
import sys
from pathlib import Path

from setuptools import setup
from torch.utils.cpp_extension import BuildExtension, CppExtension

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
SRC = ROOT / "src"

# The ops and the few library files they use (the voxel grid, errors, large CPU tensors): no second copy of a kernel.
OP_SOURCES = [
    "cvtocc/ops/op_dispatch.cpp",
    "cvtocc/ops/ms_deform_attn.cpp",
    "cvtocc/ops/modulated_deform_conv.cpp",
    "cvtocc/ops/cost_volume_sampling.cpp",
    "cvtocc/ops/conv3d_depth_slices.cpp",
    "cvtocc/ops/cost_volume_conv.cpp",
    "cvtocc/ops/voxel_pooling.cpp",
    "cvtocc/ops/stereo_correlation.cpp",
    "cvtocc/core/error.cpp",
    "cvtocc/core/config.cpp",
    "cvtocc/core/large_tensor.cpp",
    "cvtocc/core/precision.cpp",
    "cvtocc/geometry/mat4.cpp",
    "cvtocc/geometry/voxel_grid.cpp",
]

include_dirs = [str(SRC)]
prefix = os.environ.get("CVTOCC_DEPS_PREFIX")
if prefix:
    if not (Path(prefix) / "usr" / "include" / "spdlog").is_dir():
        sys.exit(f"cvtocc_ops: CVTOCC_DEPS_PREFIX={prefix} has no usr/include/spdlog (unpack the GPU kit there first)")
    include_dirs.insert(0, str(Path(prefix) / "usr" / "include"))

for source in OP_SOURCES:
    if not (SRC / source).is_file():
        sys.exit(f"cvtocc_ops: {SRC / source} is missing (run from a cvtocc checkout)")

setup(
    name="cvtocc_ops",
    version="0.1.0",
    description="cvtocc's custom ops for PyTorch: the cost volume, deformable attention, DCNv2, LSS voxel pooling, "
    "stereo correlation",
    packages=["cvtocc_ops"],
    package_dir={"cvtocc_ops": str(HERE / "cvtocc_ops")},
    ext_modules=[
        CppExtension(
            name="cvtocc_ops._ops",
            sources=[str(HERE / "cvtocc_ops" / "bindings.cpp")] + [str(SRC / s) for s in OP_SOURCES],
            include_dirs=include_dirs,
            # spdlog and fmt header-only: the extension needs their headers alone, no library of theirs at run time
            # (a GPU machine gets the headers from the kit, whatever its own libraries' versions).
            define_macros=[("FMT_HEADER_ONLY", None)],
            # (-Wno-deprecated-declarations: LibTorch 1.13's headers use std::iterator, deprecated in C++17)
            extra_compile_args=["-std=c++17", "-O2", "-fopenmp", "-Wno-deprecated-declarations"],
            extra_link_args=["-fopenmp"],
        )
    ],
    cmdclass={"build_ext": BuildExtension},
)
