#include "cvtocc/ops/conv3d_depth_slices.h"

#include <algorithm>

#include <ATen/ATen.h>

namespace cvtocc::ops {

torch::Tensor conv3d_depth_slices(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                  const std::array<int64_t, 3>& padding) {
  TORCH_CHECK(x.dim() == 5 && weight.dim() == 5, "conv3d_depth_slices: expected 5-D input and weight, got ",
              x.sizes(), " and ", weight.sizes());
  TORCH_CHECK(x.size(1) == weight.size(1), "conv3d_depth_slices: input has ", x.size(1), " channels, weight expects ",
              weight.size(1));
  const int64_t N = x.size(0), C = x.size(1), D = x.size(2), H = x.size(3), W = x.size(4);
  const int64_t O = weight.size(0), kd = weight.size(2), pd = padding[0];
  const int64_t Dout = D + 2 * pd - kd + 1;
  TORCH_CHECK(Dout >= 1, "conv3d_depth_slices: depth ", D, " too small for kernel ", kd, " with padding ", pd);
  // (N·D, C, H, W): every depth slice is one image of the 2-D batch.
  auto slices = x.permute({0, 2, 1, 3, 4}).reshape({N * D, C, H, W});
  // (kd·O, C, kh, kw): the kernel's depth slices stacked along the output channels.
  auto stacked = weight.permute({2, 0, 1, 3, 4}).reshape({kd * O, C, weight.size(3), weight.size(4)});
  auto partial = at::conv2d(slices, stacked, {}, {1, 1}, {padding[1], padding[2]});
  const int64_t Ho = partial.size(2), Wo = partial.size(3);
  auto parts = partial.view({N, D, kd, O, Ho, Wo});
  // Output depth z reads input depth z + dz − pd; the sum over dz is built from shifted, zero-padded slices.
  torch::Tensor out;
  for (int64_t dz = 0; dz < kd; ++dz) {
    const int64_t shift = dz - pd;  // input depth = output depth + shift
    const int64_t lo = std::max<int64_t>(0, -shift), hi = std::min<int64_t>(Dout, D - shift);
    if (hi <= lo) continue;
    auto piece = parts.select(2, dz).slice(1, lo + shift, hi + shift);  // (N, hi − lo, O, Ho, Wo)
    if (lo > 0 || hi < Dout) piece = at::constant_pad_nd(piece, {0, 0, 0, 0, 0, 0, lo, Dout - hi});
    out = out.defined() ? out + piece : piece;
  }
  if (!out.defined()) out = at::zeros({N, Dout, O, Ho, Wo}, partial.options());
  out = out.permute({0, 2, 1, 3, 4});
  if (bias.defined()) out = out + bias.view({1, O, 1, 1, 1});
  return out.contiguous();
}

torch::Tensor conv3d_reference(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                               const std::array<int64_t, 3>& padding) {
  return at::conv3d(x, weight, bias, {1, 1, 1}, {padding[0], padding[1], padding[2]});
}

}  // namespace cvtocc::ops
