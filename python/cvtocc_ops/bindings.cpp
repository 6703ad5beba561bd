// cvtocc's custom ops for PyTorch (issue 38): the same sources as the C++ library (src/cvtocc/ops), bound with
// pybind11 under the C++ ops' names and signatures. Each op's gradient is its C++ autograd function's, so a tensor
// the op returns backpropagates from Python as from C++; a refusal (TORCH_CHECK, cvtocc::Error) reaches Python as
// a RuntimeError with the op's message. The voxel grid of the cost-volume ops is given as its point-cloud range
// (6 floats) and voxel size (3 floats); the sample mask as "strict_range" (the cost volume) or "padding_only"
// (WarpConcat's official mask).
#include <torch/extension.h>

#include <array>
#include <string>
#include <vector>

#include "cvtocc/core/error.h"
#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/ops/conv3d_depth_slices.h"
#include "cvtocc/ops/cost_volume_conv.h"
#include "cvtocc/ops/cost_volume_sampling.h"
#include "cvtocc/ops/modulated_deform_conv.h"
#include "cvtocc/ops/ms_deform_attn.h"
#include "cvtocc/ops/stereo_correlation.h"
#include "cvtocc/ops/voxel_pooling.h"

namespace py = pybind11;
using cvtocc::ops::SampleMask;
using cvtocc::VoxelGrid;

namespace {

VoxelGrid grid_of(const std::vector<double>& point_cloud_range, const std::vector<double>& voxel_size) {
  if (point_cloud_range.size() != 6 || voxel_size.size() != 3) {
    throw cvtocc::usage_error("cvtocc_ops: point_cloud_range takes 6 numbers and voxel_size 3, got ",
                              point_cloud_range.size(), " and ", voxel_size.size());
  }
  cvtocc::GridConfig g;
  for (size_t i = 0; i < 6; ++i) g.point_cloud_range[i] = point_cloud_range[i];
  for (size_t i = 0; i < 3; ++i) g.voxel_size[i] = voxel_size[i];
  return VoxelGrid(g);
}

SampleMask mask_of(const std::string& mask) {
  if (mask == "strict_range") return SampleMask::StrictRange;
  if (mask == "padding_only") return SampleMask::PaddingOnly;
  throw cvtocc::usage_error("cvtocc_ops: mask '", mask, "' is not one of strict_range, padding_only");
}

cvtocc::ops::DeformConvOptions deform_options(int64_t stride, int64_t padding, int64_t dilation) {
  cvtocc::ops::DeformConvOptions o;
  o.stride = stride;
  o.padding = padding;
  o.dilation = dilation;
  return o;
}

std::array<int64_t, 3> padding3(const std::vector<int64_t>& p) {
  if (p.size() != 3) throw cvtocc::usage_error("cvtocc_ops: padding takes 3 numbers (depth, height, width), got ", p.size());
  return {p[0], p[1], p[2]};
}

}  // namespace

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.doc() = "cvtocc's custom ops (cost volume, deformable attention, DCNv2, LSS voxel pooling, stereo correlation)";
  // cvtocc's own errors are std::exceptions; pybind11 turns them into RuntimeError with their message. Every op runs
  // with the GIL released: they are long, and touch no Python object.
  namespace ops = cvtocc::ops;

  m.def("ms_deform_attn", &ops::ms_deform_attn, py::arg("value"), py::arg("spatial_shapes"),
        py::arg("level_start_index"), py::arg("sampling_locations"), py::arg("attention_weights"), py::call_guard<py::gil_scoped_release>(),
        "Multi-scale deformable attention sampling: value (B, S, H, D), spatial_shapes (L, 2) int64, "
        "level_start_index (L) int64, sampling_locations (B, Q, H, L, P, 2) in [0, 1], attention_weights "
        "(B, Q, H, L, P) -> (B, Q, H*D)");
  m.def("ms_deform_attn_reference", &ops::ms_deform_attn_reference, py::arg("value"), py::arg("spatial_shapes"),
        py::arg("level_start_index"), py::arg("sampling_locations"), py::arg("attention_weights"), py::call_guard<py::gil_scoped_release>());

  m.def(
      "modulated_deform_conv2d",
      [](const torch::Tensor& input, const torch::Tensor& offset, const torch::Tensor& mask,
         const torch::Tensor& weight, const c10::optional<torch::Tensor>& bias, int64_t stride, int64_t padding,
         int64_t dilation) {
        return ops::modulated_deform_conv2d(input, offset, mask, weight, bias.value_or(torch::Tensor()),
                                            deform_options(stride, padding, dilation));
      },
      py::arg("input"), py::arg("offset"), py::arg("mask"), py::arg("weight"), py::arg("bias") = py::none(),
      py::arg("stride") = 1, py::arg("padding") = 1, py::arg("dilation") = 1, py::call_guard<py::gil_scoped_release>(),
      "Modulated deformable convolution v2 (one group): input (N, C, H, W), offset (N, 2*kh*kw, Ho, Wo) as "
      "(dy, dx) per tap, mask (N, kh*kw, Ho, Wo), weight (O, C, kh, kw), bias (O) or None -> (N, O, Ho, Wo)");
  m.def(
      "modulated_deform_conv2d_reference",
      [](const torch::Tensor& input, const torch::Tensor& offset, const torch::Tensor& mask,
         const torch::Tensor& weight, const c10::optional<torch::Tensor>& bias, int64_t stride, int64_t padding,
         int64_t dilation) {
        return ops::modulated_deform_conv2d_reference(input, offset, mask, weight, bias.value_or(torch::Tensor()),
                                                      deform_options(stride, padding, dilation));
      },
      py::arg("input"), py::arg("offset"), py::arg("mask"), py::arg("weight"), py::arg("bias") = py::none(),
      py::arg("stride") = 1, py::arg("padding") = 1, py::arg("dilation") = 1, py::call_guard<py::gil_scoped_release>());

  const auto sample = [](bool reference) {
    return [reference](const torch::Tensor& volumes, const torch::Tensor& curr_to_frame,
                       const std::vector<double>& scales, const std::vector<double>& point_cloud_range,
                       const std::vector<double>& voxel_size, int64_t slots,
                       const c10::optional<torch::Tensor>& origins, const std::string& mask) {
      const auto grid = grid_of(point_cloud_range, voxel_size);
      const auto o = origins.value_or(torch::Tensor());
      return reference ? ops::cost_volume_sample_reference(volumes, curr_to_frame, scales, grid, slots, o, mask_of(mask))
                       : ops::cost_volume_sample(volumes, curr_to_frame, scales, grid, slots, o, mask_of(mask));
    };
  };
  m.def("cost_volume_sample", sample(false), py::arg("volumes"), py::arg("curr_to_frame"), py::arg("scales"),
        py::arg("point_cloud_range"), py::arg("voxel_size"), py::arg("slots"), py::arg("origins") = py::none(),
        py::arg("mask") = "strict_range", py::call_guard<py::gil_scoped_release>(),
        "The cost volume's sampling: volumes (T, C, Z, Y, X) oldest first, curr_to_frame (T, 4, 4) float64 "
        "(inv(P_k) P_t), the line-of-sight scales, the grid, slots >= T (missing history zero at the front), "
        "origins (Z, Y, X, 3) float64 or None (the ego origin) -> (slots*S*C, Z, Y, X), channel (t*S + s)*C + c");
  m.def("cost_volume_sample_reference", sample(true), py::arg("volumes"), py::arg("curr_to_frame"), py::arg("scales"),
        py::arg("point_cloud_range"), py::arg("voxel_size"), py::arg("slots"), py::arg("origins") = py::none(),
        py::arg("mask") = "strict_range", py::call_guard<py::gil_scoped_release>());

  const auto conv = [](bool reference) {
    return [reference](const std::vector<torch::Tensor>& frames, const torch::Tensor& curr_to_frame,
                       const std::vector<double>& scales, const std::vector<double>& point_cloud_range,
                       const std::vector<double>& voxel_size, int64_t slots, const torch::Tensor& weight,
                       const c10::optional<torch::Tensor>& bias, const c10::optional<torch::Tensor>& origins,
                       const std::string& mask, int64_t block_bytes) {
      const auto grid = grid_of(point_cloud_range, voxel_size);
      const auto o = origins.value_or(torch::Tensor());
      const auto b = bias.value_or(torch::Tensor());
      if (reference) return ops::cost_volume_conv_reference(frames, curr_to_frame, scales, grid, slots, o, mask_of(mask), weight, b);
      ops::CostVolumeConvOptions opts;
      if (block_bytes < 0) {
        throw cvtocc::usage_error("cost_volume_conv: block_bytes is 0 (the default) or positive, got ", block_bytes);
      }
      if (block_bytes > 0) opts.block_bytes = block_bytes;
      return ops::cost_volume_conv(frames, curr_to_frame, scales, grid, slots, o, mask_of(mask), weight, b, opts);
    };
  };
  m.def("cost_volume_conv", conv(false), py::arg("frames"), py::arg("curr_to_frame"), py::arg("scales"),
        py::arg("point_cloud_range"), py::arg("voxel_size"), py::arg("slots"), py::arg("weight"),
        py::arg("bias") = py::none(), py::arg("origins") = py::none(), py::arg("mask") = "strict_range",
        py::arg("block_bytes") = 0, py::call_guard<py::gil_scoped_release>(),
        "conv3d(cost_volume_sample(stack(frames), ...).unsqueeze(0), weight, bias) block by block, the cost volume "
        "never whole in memory: frames T tensors (C, Z, Y, X), weight (O, slots*S*C, k, k, k) odd k -> (1, O, Z, Y, X); "
        "block_bytes 0 = the inference default (48 MiB)");
  m.def("cost_volume_conv_reference", conv(true), py::arg("frames"), py::arg("curr_to_frame"), py::arg("scales"),
        py::arg("point_cloud_range"), py::arg("voxel_size"), py::arg("slots"), py::arg("weight"),
        py::arg("bias") = py::none(), py::arg("origins") = py::none(), py::arg("mask") = "strict_range",
        py::arg("block_bytes") = 0, py::call_guard<py::gil_scoped_release>());

  m.def("voxel_pooling", &ops::voxel_pooling, py::arg("depth"), py::arg("features"), py::arg("voxel_index"),
        py::arg("num_voxels"), py::call_guard<py::gil_scoped_release>(),
        "LSS voxel pooling: depth (N, D, H, W), features (N, H, W, C), voxel_index (N, D, H, W) int64 in "
        "[0, num_voxels) or -1 -> (num_voxels, C)");
  m.def("voxel_pooling_reference", &ops::voxel_pooling_reference, py::arg("depth"), py::arg("features"),
        py::arg("voxel_index"), py::arg("num_voxels"), py::call_guard<py::gil_scoped_release>());

  m.def("stereo_correlation", &ops::stereo_correlation, py::arg("cur"), py::arg("prev"), py::arg("grid"),
        py::arg("valid"), py::arg("groups"), py::call_guard<py::gil_scoped_release>(),
        "SOLOFusion's stereo cost: cur (N, C, H, W), prev (M, C, Hp, Wp) detached, grid (M, N, K, H, W, 2), "
        "valid (M, N, K, H, W) bool -> (N, G, K, H, W), the group correlations averaged over the cameras that see");
  m.def("stereo_correlation_reference", &ops::stereo_correlation_reference, py::arg("cur"), py::arg("prev"),
        py::arg("grid"), py::arg("valid"), py::arg("groups"), py::call_guard<py::gil_scoped_release>());

  m.def(
      "conv3d_depth_slices",
      [](const torch::Tensor& x, const torch::Tensor& weight, const c10::optional<torch::Tensor>& bias,
         const std::vector<int64_t>& padding, bool fused_sum) {
        return ops::conv3d_depth_slices(x, weight, bias.value_or(torch::Tensor()), padding3(padding), fused_sum);
      },
      py::arg("x"), py::arg("weight"), py::arg("bias") = py::none(), py::arg("padding") = std::vector<int64_t>{1, 1, 1},
      py::arg("fused_sum") = true, py::call_guard<py::gil_scoped_release>(),
      "A 3-D convolution (stride 1, dilation 1) as one 2-D convolution over the depth slices and a shifted sum: "
      "x (N, C, D, H, W), weight (O, C, kd, kh, kw), bias (O) or None, padding (pd, ph, pw)");
  m.def(
      "conv3d_depth_slices_reference",
      [](const torch::Tensor& x, const torch::Tensor& weight, const c10::optional<torch::Tensor>& bias,
         const std::vector<int64_t>& padding) {
        return ops::conv3d_reference(x, weight, bias.value_or(torch::Tensor()), padding3(padding));
      },
      py::arg("x"), py::arg("weight"), py::arg("bias") = py::none(), py::arg("padding") = std::vector<int64_t>{1, 1, 1},
      py::call_guard<py::gil_scoped_release>(), "torch's conv3d with the same arguments (the reference)");
}
