"""Builds cvtocc_ops, cvtocc's custom ops as a PyTorch extension, from the C++ library's own op sources.

    python3 python/setup.py build_ext --inplace     # or: make python

The extension is built against the PyTorch of the Python that runs this (Debian's python3-torch here; PyTorch 2.x
on a GPU machine). Besides PyTorch it needs spdlog and fmt (the ops' one log line): from the system, or from a
prefix given as CVTOCC_DEPS_PREFIX (the GPU kit's, scripts/gpu-kit.sh), whose usr/include and usr/lib/<multiarch>
are searched first.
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
    "cvtocc/geometry/mat4.cpp",
    "cvtocc/geometry/voxel_grid.cpp",
]

include_dirs = [str(SRC)]
library_dirs = []
prefix = os.environ.get("CVTOCC_DEPS_PREFIX")
if prefix:
    p = Path(prefix)
    include_dirs.insert(0, str(p / "usr" / "include"))
    for lib in (p / "usr" / "lib").glob("*-linux-gnu"):
        library_dirs.append(str(lib))
    library_dirs.append(str(p / "usr" / "lib"))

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
            library_dirs=library_dirs,
            runtime_library_dirs=library_dirs,
            libraries=["spdlog", "fmt"],
            define_macros=[("SPDLOG_SHARED_LIB", None), ("SPDLOG_COMPILED_LIB", None)],  # as spdlog's CMake target
            # (-Wno-deprecated-declarations: LibTorch 1.13's headers use std::iterator, deprecated in C++17)
            extra_compile_args=["-std=c++17", "-O2", "-fopenmp", "-Wno-deprecated-declarations"],
            extra_link_args=["-fopenmp"],
        )
    ],
    cmdclass={"build_ext": BuildExtension},
)
