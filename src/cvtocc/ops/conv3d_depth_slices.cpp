#include "cvtocc/ops/conv3d_depth_slices.h"

#include <algorithm>

#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <torch/autograd.h>

namespace cvtocc::ops {

namespace {

// The depth geometry of one shifted sum: partial (N·D, kd·O, plane) -> out (N, O, Dout, plane).
struct ShiftGeometry {
  int64_t N, D, kd, O, pd, Dout, plane;
};

// out[n, o, z] = Σ_dz partial[n·D + z + dz − pd, dz·O + o] over the input depths inside [0, D), in dz order
// (the order of the reference's sum of padded slices, so the bits agree).
template <typename scalar_t>
void shift_sum_forward(const scalar_t* partial, scalar_t* out, const ShiftGeometry& g) {
  at::parallel_for(0, g.N * g.O * g.Dout, 1, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int64_t z = row % g.Dout, o = (row / g.Dout) % g.O, n = row / (g.Dout * g.O);
      scalar_t* dst = out + row * g.plane;
      std::fill(dst, dst + g.plane, scalar_t(0));
      for (int64_t dz = 0; dz < g.kd; ++dz) {
        const int64_t zi = z + dz - g.pd;
        if (zi < 0 || zi >= g.D) continue;
        const scalar_t* src = partial + ((n * g.D + zi) * g.kd * g.O + dz * g.O + o) * g.plane;
        for (int64_t i = 0; i < g.plane; ++i) dst[i] += src[i];
      }
    }
  });
}

// The adjoint: grad_partial[n·D + zi, dz·O + o] = grad_out[n, o, zi − dz + pd] where that depth exists, else 0.
template <typename scalar_t>
void shift_sum_backward(const scalar_t* grad_out, scalar_t* grad_partial, const ShiftGeometry& g) {
  at::parallel_for(0, g.N * g.D * g.kd * g.O, 1, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int64_t o = row % g.O, dz = (row / g.O) % g.kd, zi = (row / (g.O * g.kd)) % g.D, n = row / (g.O * g.kd * g.D);
      scalar_t* dst = grad_partial + row * g.plane;
      const int64_t z = zi - dz + g.pd;
      if (z < 0 || z >= g.Dout) {
        std::fill(dst, dst + g.plane, scalar_t(0));
      } else {
        const scalar_t* src = grad_out + ((n * g.O + o) * g.Dout + z) * g.plane;
        std::copy(src, src + g.plane, dst);
      }
    }
  });
}

ShiftGeometry geometry_of(const torch::autograd::AutogradContext* ctx) {
  const auto v = ctx->saved_data.at("geometry").toIntVector();
  return {v[0], v[1], v[2], v[3], v[4], v[5], v[6]};
}

class DepthShiftSum : public torch::autograd::Function<DepthShiftSum> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& partial, int64_t N,
                               int64_t D, int64_t kd, int64_t O, int64_t pd, int64_t Dout) {
    const auto p = partial.contiguous();
    const int64_t Ho = p.size(2), Wo = p.size(3);
    const ShiftGeometry g{N, D, kd, O, pd, Dout, Ho * Wo};
    ctx->saved_data["geometry"] = std::vector<int64_t>{N, D, kd, O, pd, Dout, Ho * Wo};
    ctx->saved_data["hw"] = std::vector<int64_t>{Ho, Wo};
    auto out = at::empty({N, O, Dout, Ho, Wo}, p.options());
    AT_DISPATCH_FLOATING_TYPES(p.scalar_type(), "depth_shift_sum", [&] {
      shift_sum_forward(p.data_ptr<scalar_t>(), out.data_ptr<scalar_t>(), g);
    });
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    TORCH_CHECK(!torch::GradMode::is_enabled(),
                "depth_shift_sum: no double backward (its backward is not differentiable); use depth_shift_sum_reference");
    const ShiftGeometry g = geometry_of(ctx);
    const auto hw = ctx->saved_data.at("hw").toIntVector();
    const auto grad_out = grads[0].contiguous();
    auto grad_partial = at::empty({g.N * g.D, g.kd * g.O, hw[0], hw[1]}, grad_out.options());
    AT_DISPATCH_FLOATING_TYPES(grad_out.scalar_type(), "depth_shift_sum_backward", [&] {
      shift_sum_backward(grad_out.data_ptr<scalar_t>(), grad_partial.data_ptr<scalar_t>(), g);
    });
    return {grad_partial, {}, {}, {}, {}, {}, {}};
  }
};

}  // namespace

torch::Tensor depth_shift_sum(const torch::Tensor& partial, int64_t N, int64_t D, int64_t kd, int64_t O, int64_t pd,
                              int64_t Dout) {
  TORCH_CHECK(partial.dim() == 4 && partial.size(0) == N * D && partial.size(1) == kd * O,
              "depth_shift_sum: expected partial (", N * D, ", ", kd * O, ", h, w), got ", partial.sizes());
  TORCH_CHECK(partial.device().is_cpu(), "depth_shift_sum: CPU tensors only, got ", partial.device());
  return DepthShiftSum::apply(partial, N, D, kd, O, pd, Dout);
}

torch::Tensor depth_shift_sum_reference(const torch::Tensor& partial, int64_t N, int64_t D, int64_t kd, int64_t O,
                                        int64_t pd, int64_t Dout) {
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
  return out.permute({0, 2, 1, 3, 4}).contiguous();
}

torch::Tensor conv3d_depth_slices(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                                  const std::array<int64_t, 3>& padding, bool fused_sum) {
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
  auto out = fused_sum && partial.device().is_cpu() ? depth_shift_sum(partial, N, D, kd, O, pd, Dout)
                                       : depth_shift_sum_reference(partial, N, D, kd, O, pd, Dout);
  if (bias.defined()) out = out + bias.view({1, O, 1, 1, 1});
  return out;
}

torch::Tensor conv3d_reference(const torch::Tensor& x, const torch::Tensor& weight, const torch::Tensor& bias,
                               const std::array<int64_t, 3>& padding) {
  return at::conv3d(x, weight, bias, {1, 1, 1}, {padding[0], padding[1], padding[2]});
}

}  // namespace cvtocc::ops
