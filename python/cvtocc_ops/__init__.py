"""cvtocc's custom ops for PyTorch: the same C++ sources as the cvtocc library, each op with its autograd.

    import torch, cvtocc_ops
    out = cvtocc_ops.ms_deform_attn(value, spatial_shapes, level_start_index, locations, weights)

Every op has the C++ op's name and arguments and a `<name>_reference` beside it (the plain ATen formulation the
C++ tests compare against). Bad shapes raise RuntimeError with the op's message. Build it first:
`make python` (or `python3 python/setup.py build_ext --inplace`), then put `python/` on PYTHONPATH.
"""
try:
    from . import _ops
except ImportError as e:  # not built, or built against another PyTorch
    raise ImportError(
        "cvtocc_ops: the compiled extension is missing or does not load (" + str(e) + "); build it with "
        "`make python` (python3 python/setup.py build_ext --inplace) against this Python's torch"
    ) from e

from ._ops import (  # noqa: E402  (the extension must load first)
    conv3d_depth_slices,
    conv3d_depth_slices_reference,
    cost_volume_conv,
    cost_volume_conv_reference,
    cost_volume_sample,
    cost_volume_sample_reference,
    modulated_deform_conv2d,
    modulated_deform_conv2d_reference,
    ms_deform_attn,
    ms_deform_attn_reference,
    stereo_correlation,
    stereo_correlation_reference,
    voxel_pooling,
    voxel_pooling_reference,
)

__all__ = [
    "conv3d_depth_slices",
    "conv3d_depth_slices_reference",
    "cost_volume_conv",
    "cost_volume_conv_reference",
    "cost_volume_sample",
    "cost_volume_sample_reference",
    "modulated_deform_conv2d",
    "modulated_deform_conv2d_reference",
    "ms_deform_attn",
    "ms_deform_attn_reference",
    "stereo_correlation",
    "stereo_correlation_reference",
    "voxel_pooling",
    "voxel_pooling_reference",
]
