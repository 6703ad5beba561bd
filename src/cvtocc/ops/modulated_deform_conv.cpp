#include "cvtocc/ops/modulated_deform_conv.h"

#include "cvtocc/core/autocast_state.h"
#include "cvtocc/core/precision.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/autograd.h>
#include <torch/nn/functional.h>

#include <algorithm>
#include <cmath>
#include <optional>
#include <vector>

#include "cvtocc/ops/bilinear_taps.h"
#include "cvtocc/ops/op_dispatch.h"

namespace cvtocc::ops {

namespace {

struct Geometry {
  int64_t N, C, H, W, kh, kw, Ho, Wo, stride, pad, dil;
  int64_t K() const { return kh * kw; }
  int64_t L() const { return Ho * Wo; }
};

Geometry geometry_of(const torch::Tensor& input, int64_t kh, int64_t kw, const DeformConvOptions& o) {
  Geometry g{input.size(0), input.size(1), input.size(2), input.size(3), kh, kw, 0, 0, o.stride, o.padding, o.dilation};
  g.Ho = (g.H + 2 * g.pad - g.dil * (kh - 1) - 1) / g.stride + 1;
  g.Wo = (g.W + 2 * g.pad - g.dil * (kw - 1) - 1) / g.stride + 1;
  return g;
}

void check(const torch::Tensor& input, const torch::Tensor& offset, const torch::Tensor& mask, const Geometry& g) {
  TORCH_CHECK(input.dim() == 4, "modulated_deform_conv2d: expected input (N, C, H, W), got ", input.sizes());
  TORCH_CHECK(g.Ho > 0 && g.Wo > 0, "modulated_deform_conv2d: empty output for input ", input.sizes());
  TORCH_CHECK(offset.sizes() == at::IntArrayRef({g.N, 2 * g.K(), g.Ho, g.Wo}),
              "modulated_deform_conv2d: expected offset (", g.N, ", ", 2 * g.K(), ", ", g.Ho, ", ", g.Wo, "), got ",
              offset.sizes());
  TORCH_CHECK(mask.sizes() == at::IntArrayRef({g.N, g.K(), g.Ho, g.Wo}), "modulated_deform_conv2d: expected mask (",
              g.N, ", ", g.K(), ", ", g.Ho, ", ", g.Wo, "), got ", mask.sizes());
  TORCH_CHECK(input.scalar_type() == offset.scalar_type() && input.scalar_type() == mask.scalar_type(),
              "modulated_deform_conv2d: expected input, offset and mask of one dtype");
}


template <class T>
void tap_position(const Geometry& g, const T* off, int64_t k, int64_t l, T& y, T& x) {
  const int64_t i = k / g.kw, j = k % g.kw, oy = l / g.Wo, ox = l % g.Wo;
  y = static_cast<T>(oy * g.stride - g.pad + i * g.dil) + off[(2 * k) * g.L() + l];
  x = static_cast<T>(ox * g.stride - g.pad + j * g.dil) + off[(2 * k + 1) * g.L() + l];
}

template <class T>
void im2col_kernel(const T* in, const T* offset, const T* mask, T* col, const Geometry& g) {
  const int64_t K = g.K(), L = g.L();
  // One task per (n, k): the bilinear taps of kernel point k at every output position do not depend on the
  // channel, so they are computed once and applied to all C channels (the same arithmetic per element as one
  // tap computation per channel, C times fewer of them).
  at::parallel_for(0, g.N * K, 1, [&](int64_t a, int64_t b) {
    std::vector<BilinearTaps<T>> taps;
    taps.reserve(static_cast<size_t>(L));
    for (int64_t nk = a; nk < b; ++nk) {
      const int64_t n = nk / K, k = nk % K;
      const T* off = offset + n * 2 * K * L;
      const T* m = mask + n * K * L + k * L;
      taps.clear();
      for (int64_t l = 0; l < L; ++l) {
        T y, xx;
        tap_position(g, off, k, l, y, xx);
        taps.emplace_back(y, xx, g.H, g.W);
      }
      for (int64_t c = 0; c < g.C; ++c) {
        const T* x = in + (n * g.C + c) * g.H * g.W;
        T* out = col + ((n * g.C + c) * K + k) * L;
        for (int64_t l = 0; l < L; ++l) {
          const BilinearTaps<T>& t = taps[static_cast<size_t>(l)];
          T v = 0;
          for (int q = 0; q < 4; ++q)
            if (t.ok[q]) v += t.w[q] * x[t.idx[q]];
          out[l] = m[l] * v;
        }
      }
    }
  });
}

// The inference path's columns, for a channels-last input (N, H, W, C in memory): one row per output position
// (n, l) and column k·C + c, so that a position's kernel point reads each bilinear corner as one contiguous run
// of C channels and the GEMM's output (N·L, C_out) is the channels-last output itself. Each element is the same
// arithmetic as im2col_kernel's (the corners summed in order, then the mask; w0·x0 for 0 + w0·x0).
template <class T>
void im2col_channels_last_kernel(const T* in, const T* offset, const T* mask, T* col, const Geometry& g,
                                 int64_t begin, int64_t end) {
  const int64_t K = g.K(), L = g.L(), C = g.C;
  // col holds the rows [begin, end).
  at::parallel_for(begin, end, 16, [&](int64_t a, int64_t b) {
    for (int64_t nl = a; nl < b; ++nl) {
      const int64_t n = nl / L, l = nl % L;
      const T* off = offset + n * 2 * K * L;
      const T* m = mask + n * K * L;
      const T* x = in + n * g.H * g.W * C;
      for (int64_t k = 0; k < K; ++k) {
        T y, xx;
        tap_position(g, off, k, l, y, xx);
        const BilinearTaps<T> t(y, xx, g.H, g.W);
        T* __restrict__ out = col + ((nl - begin) * K + k) * C;
        const T mk = m[k * L + l];
        if (t.ok[0] && t.ok[1] && t.ok[2] && t.ok[3]) {  // inside the image: one pass over the channels
          const T *__restrict__ c0 = x + t.idx[0] * C, *__restrict__ c1 = x + t.idx[1] * C;
          const T *__restrict__ c2 = x + t.idx[2] * C, *__restrict__ c3 = x + t.idx[3] * C;
          const T w0 = t.w[0], w1 = t.w[1], w2 = t.w[2], w3 = t.w[3];
          for (int64_t c = 0; c < C; ++c) out[c] = mk * (w0 * c0[c] + w1 * c1[c] + w2 * c2[c] + w3 * c3[c]);
          continue;
        }
        std::fill(out, out + C, T(0));
        for (int q = 0; q < 4; ++q) {
          if (!t.ok[q]) continue;
          const T w = t.w[q];
          const T* __restrict__ corner = x + t.idx[q] * C;
          for (int64_t c = 0; c < C; ++c) out[c] += w * corner[c];
        }
        for (int64_t c = 0; c < C; ++c) out[c] = mk * out[c];
      }
    }
  });
}

template <class T>
void im2col_backward_kernel(const T* in, const T* offset, const T* mask, const T* grad_col, T* grad_in, T* grad_offset,
                            T* grad_mask, const Geometry& g) {
  const int64_t K = g.K(), L = g.L();
  // Pass 1: the input gradient; each (n, c) owns its channel of grad_in.
  at::parallel_for(0, g.N * g.C, 1, [&](int64_t a, int64_t b) {
    for (int64_t nc = a; nc < b; ++nc) {
      const int64_t n = nc / g.C, c = nc % g.C;
      T* gx = grad_in + nc * g.H * g.W;
      const T* off = offset + n * 2 * K * L;
      const T* m = mask + n * K * L;
      for (int64_t k = 0; k < K; ++k) {
        const T* gc = grad_col + ((n * g.C + c) * K + k) * L;
        for (int64_t l = 0; l < L; ++l) {
          T y, xx;
          tap_position(g, off, k, l, y, xx);
          const BilinearTaps<T> t(y, xx, g.H, g.W);
          const T s = gc[l] * m[k * L + l];
          for (int q = 0; q < 4; ++q)
            if (t.ok[q]) gx[t.idx[q]] += s * t.w[q];
        }
      }
    }
  });
  // Pass 2: offset and mask gradients; each (n, k) owns its rows.
  at::parallel_for(0, g.N * K, 1, [&](int64_t a, int64_t b) {
    for (int64_t nk = a; nk < b; ++nk) {
      const int64_t n = nk / K, k = nk % K;
      const T* off = offset + n * 2 * K * L;
      const T* m = mask + n * K * L;
      for (int64_t l = 0; l < L; ++l) {
        T y, xx;
        tap_position(g, off, k, l, y, xx);
        const BilinearTaps<T> t(y, xx, g.H, g.W);
        T gm = 0, gy = 0, gxo = 0;
        for (int64_t c = 0; c < g.C; ++c) {
          const T* x = in + (n * g.C + c) * g.H * g.W;
          const T gc = grad_col[((n * g.C + c) * K + k) * L + l];
          const T v00 = t.ok[0] ? x[t.idx[0]] : 0, v01 = t.ok[1] ? x[t.idx[1]] : 0;
          const T v10 = t.ok[2] ? x[t.idx[2]] : 0, v11 = t.ok[3] ? x[t.idx[3]] : 0;
          gm += gc * (t.w[0] * v00 + t.w[1] * v01 + t.w[2] * v10 + t.w[3] * v11);
          gy += gc * ((1 - t.lx) * (v10 - v00) + t.lx * (v11 - v01));
          gxo += gc * ((1 - t.ly) * (v01 - v00) + t.ly * (v11 - v10));
        }
        const T mk = m[k * L + l];
        grad_mask[n * K * L + k * L + l] = gm;
        grad_offset[n * 2 * K * L + (2 * k) * L + l] = mk * gy;
        grad_offset[n * 2 * K * L + (2 * k + 1) * L + l] = mk * gxo;
      }
    }
  });
}

class DeformIm2col : public torch::autograd::Function<DeformIm2col> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& input,
                               const torch::Tensor& offset, const torch::Tensor& mask, int64_t kh, int64_t kw,
                               int64_t stride, int64_t pad, int64_t dil) {
    const auto x = input.contiguous(), o = offset.contiguous(), m = mask.contiguous();
    const Geometry g = geometry_of(x, kh, kw, {stride, pad, dil});
    ctx->save_for_backward({x, o, m});
    ctx->saved_data["geometry"] = std::vector<int64_t>{kh, kw, stride, pad, dil};
    auto col = torch::empty({g.N, g.C * g.K(), g.L()}, x.options());
    AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "deform_im2col", [&] {
      im2col_kernel<scalar_t>(x.data_ptr<scalar_t>(), o.data_ptr<scalar_t>(), m.data_ptr<scalar_t>(),
                              col.data_ptr<scalar_t>(), g);
    });
    return col;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto& x = saved[0];
    const auto& o = saved[1];
    const auto& m = saved[2];
    const auto p = ctx->saved_data["geometry"].toIntVector();
    const Geometry g = geometry_of(x, p[0], p[1], {p[2], p[3], p[4]});
    const auto gc = grads[0].contiguous();
    auto gx = torch::zeros_like(x), go = torch::zeros_like(o), gm = torch::zeros_like(m);
    AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "deform_im2col_backward", [&] {
      im2col_backward_kernel<scalar_t>(x.data_ptr<scalar_t>(), o.data_ptr<scalar_t>(), m.data_ptr<scalar_t>(),
                                       gc.data_ptr<scalar_t>(), gx.data_ptr<scalar_t>(), go.data_ptr<scalar_t>(),
                                       gm.data_ptr<scalar_t>(), g);
    });
    return {gx, go, gm, torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

torch::Tensor columns_to_output(const torch::Tensor& col, const torch::Tensor& weight, const torch::Tensor& bias,
                                int64_t N, int64_t Ho, int64_t Wo) {
  // (C_out, C·K) @ (N, C·K, L) -> (N, C_out, L)
  auto out = torch::matmul(weight.reshape({weight.size(0), -1}), col);
  if (bias.defined()) out = out + bias.view({1, -1, 1});
  return out.view({N, weight.size(0), Ho, Wo});
}

/// Inference on a channels-last input: columns by position (im2col_channels_last_kernel), one GEMM against the
/// weight reordered to (C_out, kh, kw, C), the output channels-last. No autograd node: only without a gradient.
/// `gemm_type`: the GEMM's operands in this type (autocast's, bfloat16), the output float32; none: the input's.
torch::Tensor channels_last_forward(const torch::Tensor& input, const torch::Tensor& offset, const torch::Tensor& mask,
                                    const torch::Tensor& weight, const torch::Tensor& bias, const Geometry& g,
                                    std::optional<c10::ScalarType> gemm_type = std::nullopt) {
  const auto x = input.contiguous(at::MemoryFormat::ChannelsLast), o = offset.contiguous(), m = mask.contiguous();
  const int64_t rows = g.N * g.L(), row_elems = g.K() * g.C, c_out = weight.size(0);
  TORCH_CHECK(row_elems > 0, "modulated_deform_conv2d: empty kernel or no input channels: weight ", weight.sizes());
  // The columns a block of positions at a time, so that the GEMM reads them from the cache they were written to.
  const int64_t block = std::max<int64_t>(64, (int64_t{16} << 20) / (row_elems * x.element_size()));
  auto col = torch::empty({std::min(block, rows), row_elems}, x.options());
  // (K·C, C_out); in the GEMM's type the cast comes first, so that the reordering copy moves half the bytes.
  const auto w = (gemm_type ? weight.to(*gemm_type) : weight).permute({0, 2, 3, 1}).reshape({c_out, -1}).t();
  auto out = torch::empty({rows, c_out}, x.options());
  for (int64_t r = 0; r < rows; r += block) {
    const int64_t n = std::min(block, rows - r);
    auto cols = col.narrow(0, 0, n);
    AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "deform_im2col_channels_last", [&] {
      im2col_channels_last_kernel<scalar_t>(x.data_ptr<scalar_t>(), o.data_ptr<scalar_t>(), m.data_ptr<scalar_t>(),
                                            cols.data_ptr<scalar_t>(), g, r, r + n);
    });
    auto dst = out.narrow(0, r, n);
    if (gemm_type) {
      dst.copy_(torch::mm(cols.to(*gemm_type), w));
      if (bias.defined()) dst.add_(bias);
    } else if (bias.defined()) {
      torch::addmm_out(dst, bias, cols, w);
    } else {
      torch::mm_out(dst, cols, w);
    }
  }
  return out.view({g.N, g.Ho, g.Wo, c_out}).permute({0, 3, 1, 2});
}

bool channels_last_input(const torch::Tensor& input) {
  return input.is_contiguous(at::MemoryFormat::ChannelsLast) && !input.is_contiguous();
}

}  // namespace

torch::Tensor modulated_deform_im2col(const torch::Tensor& input, const torch::Tensor& offset, const torch::Tensor& mask,
                                      int64_t kernel_h, int64_t kernel_w, const DeformConvOptions& opts) {
  const Geometry g = geometry_of(input, kernel_h, kernel_w, opts);
  check(input, offset, mask, g);
  TORCH_CHECK(input.device().is_cpu(), "modulated_deform_conv2d: the direct kernel runs on the CPU; use the "
              "reference for ", input.device(), " tensors");
  return DeformIm2col::apply(input, offset, mask, kernel_h, kernel_w, opts.stride, opts.padding, opts.dilation);
}

torch::Tensor modulated_deform_conv2d(const torch::Tensor& input_in, const torch::Tensor& offset_in,
                                      const torch::Tensor& mask_in, const torch::Tensor& weight_in,
                                      const torch::Tensor& bias_in, const DeformConvOptions& opts) {
  // The sampling (im2col) is a float32 island (core/precision.h); under autocast the GEMM after it multiplies in
  // autocast's type like any other matrix product.
  // Autocast casts float32 operands only (a float64 one stays float64), and so does this GEMM.
  const auto autocast_type = active_autocast_type(input_in.device());
  const auto gemm_type = weight_in.scalar_type() == at::kFloat ? autocast_type : std::nullopt;
  const auto weight = float32_input(weight_in), bias = float32_input(bias_in);
  torch::Tensor col;
  Geometry g{};
  {
    const Float32Island island;
    const auto input = float32_input(input_in), offset = float32_input(offset_in), mask = float32_input(mask_in);
    TORCH_CHECK(weight.dim() == 4 && weight.size(1) == input.size(1),
                "modulated_deform_conv2d: expected weight (C_out, ", input.size(1), ", kh, kw), got ", weight.sizes());
    if (dispatch_op("modulated_deform_conv2d", input.device()) == OpPath::Reference) {
      return modulated_deform_conv2d_reference(input, offset, mask, weight, bias, opts);
    }
    g = geometry_of(input, weight.size(2), weight.size(3), opts);
    if (!torch::GradMode::is_enabled() && channels_last_input(input) && input.device().is_cpu()) {
      check(input, offset, mask, g);
      return channels_last_forward(input, offset, mask, weight, bias, g, gemm_type);
    }
    col = modulated_deform_im2col(input, offset, mask, weight.size(2), weight.size(3), opts);
  }
  return columns_to_output(col, weight, bias, g.N, g.Ho, g.Wo);
}

torch::Tensor modulated_deform_conv2d_reference(const torch::Tensor& input, const torch::Tensor& offset,
                                                const torch::Tensor& mask, const torch::Tensor& weight,
                                                const torch::Tensor& bias, const DeformConvOptions& opts) {
  namespace F = torch::nn::functional;
  const Geometry g = geometry_of(input, weight.size(2), weight.size(3), opts);
  check(input, offset, mask, g);
  TORCH_CHECK(g.H > 1 && g.W > 1, "modulated_deform_conv2d_reference: needs H, W > 1");
  const auto opt = input.options();
  const auto oy = (torch::arange(g.Ho, opt) * g.stride - g.pad).view({1, g.Ho, 1});
  const auto ox = (torch::arange(g.Wo, opt) * g.stride - g.pad).view({1, 1, g.Wo});
  std::vector<torch::Tensor> taps;
  for (int64_t k = 0; k < g.K(); ++k) {
    const int64_t i = k / g.kw, j = k % g.kw;
    const auto y = oy + i * g.dil + offset.select(1, 2 * k);      // (N, Ho, Wo)
    const auto x = ox + j * g.dil + offset.select(1, 2 * k + 1);
    // Pixel centres on integers: align_corners = true normalisation.
    const auto grid = torch::stack({x / (g.W - 1) * 2 - 1, y / (g.H - 1) * 2 - 1}, -1);
    const auto s = F::grid_sample(input, grid, F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(true));
    taps.push_back(s * mask.select(1, k).unsqueeze(1));  // (N, C, Ho, Wo)
  }
  // (N, C, K, Ho, Wo) -> (N, C·K, L) with row c·K + k
  const auto col = torch::stack(taps, 2).reshape({g.N, g.C * g.K(), g.L()});
  return columns_to_output(col, weight, bias, g.N, g.Ho, g.Wo);
}

}  // namespace cvtocc::ops
