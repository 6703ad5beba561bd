#include "cvtocc/ops/conv3d_depth_slices.h"

#include "cvtocc/core/autocast_state.h"

#include <algorithm>
#include <type_traits>
#include <vector>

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
// (the order of the reference's sum of padded slices, so the bits agree). `in_t` is the partial's type, `out_t`
// the sum's: the same, except that bfloat16 partials (a convolution under autocast) are summed in float32.
template <typename in_t, typename out_t>
void shift_sum_forward(const in_t* partial, out_t* out, const ShiftGeometry& g) {
  at::parallel_for(0, g.N * g.O * g.Dout, 1, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int64_t z = row % g.Dout, o = (row / g.Dout) % g.O, n = row / (g.Dout * g.O);
      out_t* dst = out + row * g.plane;
      std::fill(dst, dst + g.plane, out_t(0));
      for (int64_t dz = 0; dz < g.kd; ++dz) {
        const int64_t zi = z + dz - g.pd;
        if (zi < 0 || zi >= g.D) continue;
        const in_t* src = partial + ((n * g.D + zi) * g.kd * g.O + dz * g.O + o) * g.plane;
        for (int64_t i = 0; i < g.plane; ++i) dst[i] += static_cast<out_t>(src[i]);
      }
    }
  });
}

// The adjoint: grad_partial[n·D + zi, dz·O + o] = grad_out[n, o, zi − dz + pd] where that depth exists, else 0
// (in the partial's type).
template <typename in_t, typename out_t>
void shift_sum_backward(const out_t* grad_out, in_t* grad_partial, const ShiftGeometry& g) {
  at::parallel_for(0, g.N * g.D * g.kd * g.O, 1, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int64_t o = row % g.O, dz = (row / g.O) % g.kd, zi = (row / (g.O * g.kd)) % g.D, n = row / (g.O * g.kd * g.D);
      in_t* dst = grad_partial + row * g.plane;
      const int64_t z = zi - dz + g.pd;
      if (z < 0 || z >= g.Dout) {
        std::fill(dst, dst + g.plane, in_t(0));
      } else {
        const out_t* src = grad_out + ((n * g.O + o) * g.Dout + z) * g.plane;
        for (int64_t i = 0; i < g.plane; ++i) dst[i] = static_cast<in_t>(src[i]);
      }
    }
  });
}

// The same two maps for a channels-last partial, (N·D, plane, kd·O) in memory, the 2-D convolution's output when
// its input is channels-last. The output and its gradient stay NCDHW (N, O, Dout, plane): TemporalNet's norms and
// residual adds ran slower on channels-last 3-D volumes at its widths (docs/performance.md §6). Each task
// takes a tile of positions of one depth; per position the kd·O channel values are read (forward) or written
// (backward) as one run of memory, and the NCDHW side is walked along O runs. The sums are taken in the same dz
// order as above (the same bits).
constexpr int64_t kShiftTile = 256;

template <typename in_t, typename out_t>
void shift_sum_forward_channels_last(const in_t* partial, out_t* out, const ShiftGeometry& g) {
  const int64_t tiles = (g.plane + kShiftTile - 1) / kShiftTile, kdO = g.kd * g.O;
  at::parallel_for(0, g.N * g.Dout * tiles, 1, [&](int64_t begin, int64_t end) {
    std::vector<out_t> acc(static_cast<size_t>(g.O));
    for (int64_t row = begin; row < end; ++row) {
      const int64_t t = row % tiles, z = (row / tiles) % g.Dout, n = row / (tiles * g.Dout);
      const int64_t p0 = t * kShiftTile, len = std::min(kShiftTile, g.plane - p0);
      out_t* dst = out + (n * g.O * g.Dout + z) * g.plane + p0;  // channel o at dst + o · Dout · plane
      for (int64_t j = 0; j < len; ++j) {
        std::fill(acc.begin(), acc.end(), out_t(0));
        for (int64_t dz = 0; dz < g.kd; ++dz) {
          const int64_t zi = z + dz - g.pd;
          if (zi < 0 || zi >= g.D) continue;
          const in_t* src = partial + ((n * g.D + zi) * g.plane + p0 + j) * kdO + dz * g.O;
          for (int64_t o = 0; o < g.O; ++o) acc[static_cast<size_t>(o)] += static_cast<out_t>(src[o]);
        }
        for (int64_t o = 0; o < g.O; ++o) dst[o * g.Dout * g.plane + j] = acc[static_cast<size_t>(o)];
      }
    }
  });
}

template <typename in_t, typename out_t>
void shift_sum_backward_channels_last(const out_t* grad_out, in_t* grad_partial, const ShiftGeometry& g) {
  const int64_t tiles = (g.plane + kShiftTile - 1) / kShiftTile, kdO = g.kd * g.O;
  at::parallel_for(0, g.N * g.D * tiles, 1, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int64_t t = row % tiles, zi = (row / tiles) % g.D, n = row / (tiles * g.D);
      const int64_t p0 = t * kShiftTile, len = std::min(kShiftTile, g.plane - p0);
      for (int64_t j = 0; j < len; ++j) {
        in_t* dst = grad_partial + ((n * g.D + zi) * g.plane + p0 + j) * kdO;
        for (int64_t dz = 0; dz < g.kd; ++dz) {
          const int64_t z = zi - dz + g.pd;
          in_t* d = dst + dz * g.O;
          if (z < 0 || z >= g.Dout) {
            std::fill(d, d + g.O, in_t(0));
            continue;
          }
          const out_t* src = grad_out + (n * g.O * g.Dout + z) * g.plane + p0 + j;  // channel o at + o · Dout · plane
          for (int64_t o = 0; o < g.O; ++o) d[o] = static_cast<in_t>(src[o * g.Dout * g.plane]);
        }
      }
    }
  });
}

bool is_channels_last_2d(const torch::Tensor& t) {
  return t.dim() == 4 && !t.is_contiguous() && t.is_contiguous(at::MemoryFormat::ChannelsLast);
}

ShiftGeometry geometry_of(const torch::autograd::AutogradContext* ctx) {
  const auto v = ctx->saved_data.at("geometry").toIntVector();
  return {v[0], v[1], v[2], v[3], v[4], v[5], v[6]};
}

class DepthShiftSum : public torch::autograd::Function<DepthShiftSum> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& partial, int64_t N,
                               int64_t D, int64_t kd, int64_t O, int64_t pd, int64_t Dout) {
    const bool channels_last = is_channels_last_2d(partial);
    const auto p = channels_last ? partial : partial.contiguous();
    const int64_t Ho = p.size(2), Wo = p.size(3);
    const ShiftGeometry g{N, D, kd, O, pd, Dout, Ho * Wo};
    ctx->saved_data["geometry"] = std::vector<int64_t>{N, D, kd, O, pd, Dout, Ho * Wo};
    ctx->saved_data["hw"] = std::vector<int64_t>{Ho, Wo};
    ctx->saved_data["channels_last"] = channels_last;
    // bfloat16 partials (a convolution under autocast) are summed into float32: the op is a float32 island.
    const bool reduced = p.scalar_type() == at::kBFloat16;
    auto out = at::empty({N, O, Dout, Ho, Wo}, p.options().dtype(reduced ? at::kFloat : p.scalar_type()));
    AT_DISPATCH_FLOATING_TYPES_AND(at::kBFloat16, p.scalar_type(), "depth_shift_sum", [&] {
      using out_t = std::conditional_t<std::is_same_v<scalar_t, at::BFloat16>, float, scalar_t>;
      if (channels_last) {
        shift_sum_forward_channels_last(p.data_ptr<scalar_t>(), out.data_ptr<out_t>(), g);
      } else {
        shift_sum_forward(p.data_ptr<scalar_t>(), out.data_ptr<out_t>(), g);
      }
    });
    ctx->saved_data["partial_type"] = static_cast<int64_t>(p.scalar_type());
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    TORCH_CHECK(!torch::GradMode::is_enabled(),
                "depth_shift_sum: no double backward (its backward is not differentiable); use depth_shift_sum_reference");
    const ShiftGeometry g = geometry_of(ctx);
    const auto hw = ctx->saved_data.at("hw").toIntVector();
    const auto grad_out = grads[0].contiguous();
    // The gradient in the partial's layout: the 2-D convolution's backward then takes it without a copy.
    const bool channels_last = ctx->saved_data.at("channels_last").toBool();
    const auto partial_type = static_cast<at::ScalarType>(ctx->saved_data.at("partial_type").toInt());
    auto grad_partial = at::empty({g.N * g.D, g.kd * g.O, hw[0], hw[1]},
                                  grad_out.options().dtype(partial_type).memory_format(
                                      channels_last ? at::MemoryFormat::ChannelsLast : at::MemoryFormat::Contiguous));
    AT_DISPATCH_FLOATING_TYPES_AND(at::kBFloat16, partial_type, "depth_shift_sum_backward", [&] {
      using out_t = std::conditional_t<std::is_same_v<scalar_t, at::BFloat16>, float, scalar_t>;
      const auto go = grad_out.scalar_type() == c10::CppTypeToScalarType<out_t>::value
                          ? grad_out
                          : grad_out.to(c10::CppTypeToScalarType<out_t>::value);
      if (channels_last) {
        shift_sum_backward_channels_last(go.data_ptr<out_t>(), grad_partial.data_ptr<scalar_t>(), g);
      } else {
        shift_sum_backward(go.data_ptr<out_t>(), grad_partial.data_ptr<scalar_t>(), g);
      }
    });
    return {grad_partial, {}, {}, {}, {}, {}, {}};
  }
};

// Batched transposition: in (B, R, S) -> out (B, S, R), both contiguous, the type converted on the way. Tiles of
// kTransposeTile x kTransposeTile keep both sides in the cache: ATen's copy of a permuted view walks one side
// with a stride of R or S elements and ran the TemporalNet inputs at a fifth of memory speed.
constexpr int64_t kTransposeTile = 32;

template <typename in_t, typename out_t>
void transpose_batched(const in_t* in, out_t* out, int64_t B, int64_t R, int64_t S) {
  const int64_t tr = (R + kTransposeTile - 1) / kTransposeTile, ts = (S + kTransposeTile - 1) / kTransposeTile;
  at::parallel_for(0, B * tr * ts, 1, [&](int64_t begin, int64_t end) {
    for (int64_t task = begin; task < end; ++task) {
      const int64_t s0 = (task % ts) * kTransposeTile, r0 = ((task / ts) % tr) * kTransposeTile, b = task / (ts * tr);
      const int64_t r1 = std::min(R, r0 + kTransposeTile), s1 = std::min(S, s0 + kTransposeTile);
      const in_t* src = in + b * R * S;
      out_t* dst = out + b * R * S;
      for (int64_t s = s0; s < s1; ++s) {
        for (int64_t r = r0; r < r1; ++r) dst[s * R + r] = static_cast<out_t>(src[r * S + s]);
      }
    }
  });
}

// out = in transposed as (B, R, S) -> (B, S, R) in `type`.
torch::Tensor transpose_to(const torch::Tensor& in, int64_t B, int64_t R, int64_t S, c10::ScalarType type,
                           c10::IntArrayRef out_sizes) {
  const auto src = in.contiguous();
  auto out = at::empty(out_sizes, src.options().dtype(type));
  AT_DISPATCH_FLOATING_TYPES_AND(at::kBFloat16, src.scalar_type(), "transpose_in", [&] {
    using in_t = scalar_t;
    AT_DISPATCH_FLOATING_TYPES_AND(at::kBFloat16, type, "transpose_out", [&] {
      transpose_batched(src.data_ptr<in_t>(), out.data_ptr<scalar_t>(), B, R, S);
    });
  });
  return out;
}

class ChannelsLastSlices : public torch::autograd::Function<ChannelsLastSlices> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x, int64_t type) {
    const int64_t N = x.size(0), C = x.size(1), D = x.size(2), H = x.size(3), W = x.size(4);
    ctx->saved_data["sizes"] = x.sizes().vec();
    ctx->saved_data["type"] = static_cast<int64_t>(x.scalar_type());
    const auto out = transpose_to(x, N, C, D * H * W, static_cast<c10::ScalarType>(type), {N, D, H, W, C});
    return out.view({N * D, H, W, C}).permute({0, 3, 1, 2});
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    TORCH_CHECK(!torch::GradMode::is_enabled(),
                "channels_last_slices: no double backward (its backward is not differentiable); use "
                "channels_last_slices_reference");
    const auto sizes = ctx->saved_data.at("sizes").toIntVector();
    const int64_t N = sizes[0], C = sizes[1], V = sizes[2] * sizes[3] * sizes[4];
    const auto type = static_cast<c10::ScalarType>(ctx->saved_data.at("type").toInt());
    // The gradient (N·D, C, H, W) as (N, V, C) in memory: channels-last, as the convolution's backward gives it.
    const auto g = grads[0].permute({0, 2, 3, 1}).contiguous();
    return {transpose_to(g, N, V, C, type, sizes), {}};
  }
};

}  // namespace

torch::Tensor channels_last_slices(const torch::Tensor& x, c10::ScalarType type) {
  TORCH_CHECK(x.dim() == 5, "channels_last_slices: expected (N, C, D, H, W), got ", x.sizes());
  const bool supported = [](c10::ScalarType t) {
    return t == at::kFloat || t == at::kDouble || t == at::kBFloat16;
  }(x.scalar_type()) && (type == at::kFloat || type == at::kDouble || type == at::kBFloat16);
  if (!x.device().is_cpu() || !supported || x.is_contiguous(at::MemoryFormat::ChannelsLast3d)) {
    // Elsewhere, and for a channels-last 3-D input (the permuted view is then contiguous): ATen's copy.
    return channels_last_slices_reference(x, type);
  }
  return ChannelsLastSlices::apply(x, static_cast<int64_t>(type));
}

torch::Tensor channels_last_slices_reference(const torch::Tensor& x, c10::ScalarType type) {
  const int64_t N = x.size(0), C = x.size(1), D = x.size(2), H = x.size(3), W = x.size(4);
  return x.permute({0, 2, 3, 4, 1}).contiguous().to(type).view({N * D, H, W, C}).permute({0, 3, 1, 2});
}

torch::Tensor depth_shift_sum(const torch::Tensor& partial, int64_t N, int64_t D, int64_t kd, int64_t O, int64_t pd,
                              int64_t Dout) {
  TORCH_CHECK(partial.dim() == 4 && partial.size(0) == N * D && partial.size(1) == kd * O,
              "depth_shift_sum: expected partial (", N * D, ", ", kd * O, ", h, w), got ", partial.sizes());
  TORCH_CHECK(partial.device().is_cpu(), "depth_shift_sum: CPU tensors only, got ", partial.device());
  // Partial sums of a bfloat16 convolution (under autocast) are added in float32 by the kernel itself.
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
                                  const std::array<int64_t, 3>& padding, bool fused_sum, bool channels_last) {
  TORCH_CHECK(x.dim() == 5 && weight.dim() == 5, "conv3d_depth_slices: expected 5-D input and weight, got ",
              x.sizes(), " and ", weight.sizes());
  TORCH_CHECK(x.size(1) == weight.size(1), "conv3d_depth_slices: input has ", x.size(1), " channels, weight expects ",
              weight.size(1));
  const int64_t N = x.size(0), C = x.size(1), D = x.size(2), H = x.size(3), W = x.size(4);
  const int64_t O = weight.size(0), kd = weight.size(2), pd = padding[0];
  const int64_t Dout = D + 2 * pd - kd + 1;
  TORCH_CHECK(Dout >= 1, "conv3d_depth_slices: depth ", D, " too small for kernel ", kd, " with padding ", pd);
  // (N·D, C, H, W): every depth slice is one image of the 2-D batch.
  torch::Tensor slices;
  // (kd·O, C, kh, kw): the kernel's depth slices stacked along the output channels.
  auto stacked = weight.permute({2, 0, 1, 3, 4}).reshape({kd * O, C, weight.size(3), weight.size(4)});
  if (channels_last) {
    // The 2-D batch channels-last, (N·D, H, W, C) in memory: one copy, as the NCHW gather below is (none when x
    // is itself channels-last 3-D), and oneDNN's 2-D convolution runs it faster forward and backward
    // (docs/performance.md §6). The partial sums come out channels-last too, and the shifted sum reads them so.
    // Under autocast the same copy casts to its type (the convolution would cast the copy again otherwise).
    const auto type = active_autocast_type(x.device());
    // Autocast casts float32 operands only (a float64 one stays float64), and so does this copy.
    slices = channels_last_slices(x, type && x.scalar_type() == at::kFloat ? *type : x.scalar_type());
    stacked = stacked.contiguous(at::MemoryFormat::ChannelsLast);
  } else {
    slices = x.permute({0, 2, 1, 3, 4}).reshape({N * D, C, H, W});
  }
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
