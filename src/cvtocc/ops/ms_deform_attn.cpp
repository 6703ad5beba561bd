#include "cvtocc/ops/ms_deform_attn.h"

#include "cvtocc/core/precision.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/autograd.h>
#include <torch/nn/functional.h>

#include <cmath>

#include "cvtocc/ops/bilinear_taps.h"
#include "cvtocc/ops/op_dispatch.h"

namespace cvtocc::ops {

namespace {

void check_inputs(const torch::Tensor& value, const torch::Tensor& shapes, const torch::Tensor& starts,
                  const torch::Tensor& loc, const torch::Tensor& attn) {
  TORCH_CHECK(value.dim() == 4, "ms_deform_attn: expected value (B, S, H, D), got ", value.sizes());
  TORCH_CHECK(shapes.dim() == 2 && shapes.size(1) == 2 && shapes.scalar_type() == torch::kInt64,
              "ms_deform_attn: expected spatial_shapes (L, 2) int64, got ", shapes.sizes(), " ", shapes.scalar_type());
  const int64_t B = value.size(0), H = value.size(2), L = shapes.size(0);
  TORCH_CHECK(starts.dim() == 1 && starts.size(0) == L, "ms_deform_attn: expected level_start_index (", L, "), got ",
              starts.sizes());
  TORCH_CHECK(loc.dim() == 6 && loc.size(0) == B && loc.size(2) == H && loc.size(3) == L && loc.size(5) == 2,
              "ms_deform_attn: expected sampling_locations (", B, ", Q, ", H, ", ", L, ", P, 2), got ", loc.sizes());
  TORCH_CHECK(attn.dim() == 5 && attn.sizes() == loc.sizes().slice(0, 5),
              "ms_deform_attn: expected attention_weights ", loc.sizes().slice(0, 5), ", got ", attn.sizes());
  TORCH_CHECK(value.scalar_type() == loc.scalar_type() && value.scalar_type() == attn.scalar_type(),
              "ms_deform_attn: expected value, locations and weights of one dtype");
  const auto hw = shapes.to(torch::kCPU);
  TORCH_CHECK((hw.select(1, 0) * hw.select(1, 1)).sum().item<int64_t>() == value.size(1),
              "ms_deform_attn: the spatial shapes hold ", (hw.select(1, 0) * hw.select(1, 1)).sum().item<int64_t>(),
              " tokens, value has ", value.size(1));
}


struct Dims {
  int64_t B, S, H, D, Q, L, P;
};

template <class T>
void forward_kernel(const T* value, const int64_t* shapes, const int64_t* starts, const T* loc, const T* attn, T* out,
                    const Dims& d) {
  // value (B, S, H, D) contiguous; out (B, Q, H, D).
  at::parallel_for(0, d.B * d.Q, 16, [&](int64_t a, int64_t b) {
    for (int64_t bq = a; bq < b; ++bq) {
      const int64_t bi = bq / d.Q;
      for (int64_t h = 0; h < d.H; ++h) {
        T* o = out + (bq * d.H + h) * d.D;
        for (int64_t c = 0; c < d.D; ++c) o[c] = 0;
        for (int64_t l = 0; l < d.L; ++l) {
          const int64_t hl = shapes[2 * l], wl = shapes[2 * l + 1];
          const T* v = value + ((bi * d.S + starts[l]) * d.H + h) * d.D;  // token 0 of level l, head h
          for (int64_t p = 0; p < d.P; ++p) {
            const int64_t n = (((bq * d.H + h) * d.L + l) * d.P + p);
            const T wgt = attn[n];
            const BilinearTaps<T> t(loc[2 * n + 1] * static_cast<T>(hl) - T(0.5), loc[2 * n] * static_cast<T>(wl) - T(0.5), hl, wl);
            for (int k = 0; k < 4; ++k) {
              if (!t.ok[k]) continue;
              const T s = wgt * t.w[k];
              const T* vk = v + t.idx[k] * d.H * d.D;
              for (int64_t c = 0; c < d.D; ++c) o[c] += s * vk[c];
            }
          }
        }
      }
    }
  });
}

template <class T>
void backward_kernel(const T* value, const int64_t* shapes, const int64_t* starts, const T* loc, const T* attn,
                     const T* grad_out, T* grad_value, T* grad_loc, T* grad_attn, const Dims& d) {
  // Each (batch, head) owns a disjoint slice of grad_value: no two threads write the same element.
  at::parallel_for(0, d.B * d.H, 1, [&](int64_t a, int64_t b) {
    for (int64_t bh = a; bh < b; ++bh) {
      const int64_t bi = bh / d.H, h = bh % d.H;
      for (int64_t q = 0; q < d.Q; ++q) {
        const int64_t bq = bi * d.Q + q;
        const T* g = grad_out + (bq * d.H + h) * d.D;
        for (int64_t l = 0; l < d.L; ++l) {
          const int64_t hl = shapes[2 * l], wl = shapes[2 * l + 1];
          const int64_t base = (bi * d.S + starts[l]) * d.H + h;
          for (int64_t p = 0; p < d.P; ++p) {
            const int64_t n = (((bq * d.H + h) * d.L + l) * d.P + p);
            const T wgt = attn[n];
            const BilinearTaps<T> t(loc[2 * n + 1] * static_cast<T>(hl) - T(0.5), loc[2 * n] * static_cast<T>(wl) - T(0.5), hl, wl);
            // g·v at each corner (0 outside the map).
            T gv[4] = {0, 0, 0, 0};
            for (int k = 0; k < 4; ++k) {
              if (!t.ok[k]) continue;
              const T* vk = value + (base + t.idx[k] * d.H) * d.D;
              T* gk = grad_value + (base + t.idx[k] * d.H) * d.D;
              const T s = wgt * t.w[k];
              T acc = 0;
              for (int64_t c = 0; c < d.D; ++c) {
                acc += g[c] * vk[c];
                gk[c] += s * g[c];
              }
              gv[k] = acc;
            }
            grad_attn[n] = t.w[0] * gv[0] + t.w[1] * gv[1] + t.w[2] * gv[2] + t.w[3] * gv[3];
            // d sample / d lx and d ly, times d(x)/d(loc_x) = W_l and d(y)/d(loc_y) = H_l.
            const T dlx = (1 - t.ly) * (gv[1] - gv[0]) + t.ly * (gv[3] - gv[2]);
            const T dly = (1 - t.lx) * (gv[2] - gv[0]) + t.lx * (gv[3] - gv[1]);
            grad_loc[2 * n] = wgt * dlx * static_cast<T>(wl);
            grad_loc[2 * n + 1] = wgt * dly * static_cast<T>(hl);
          }
        }
      }
    }
  });
}

Dims dims_of(const torch::Tensor& value, const torch::Tensor& loc) {
  return {value.size(0), value.size(1), value.size(2), value.size(3), loc.size(1), loc.size(3), loc.size(4)};
}

class MsDeformAttnFunction : public torch::autograd::Function<MsDeformAttnFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& value,
                               const torch::Tensor& shapes, const torch::Tensor& starts, const torch::Tensor& loc,
                               const torch::Tensor& attn) {
    const auto v = value.contiguous(), l = loc.contiguous(), w = attn.contiguous();
    const auto s = shapes.to(torch::kCPU).contiguous(), st = starts.to(torch::kCPU).contiguous();
    ctx->save_for_backward({v, s, st, l, w});
    const Dims d = dims_of(v, l);
    auto out = torch::empty({d.B, d.Q, d.H, d.D}, v.options());
    AT_DISPATCH_FLOATING_TYPES(v.scalar_type(), "ms_deform_attn_forward", [&] {
      forward_kernel<scalar_t>(v.data_ptr<scalar_t>(), s.data_ptr<int64_t>(), st.data_ptr<int64_t>(),
                               l.data_ptr<scalar_t>(), w.data_ptr<scalar_t>(), out.data_ptr<scalar_t>(), d);
    });
    return out.view({d.B, d.Q, d.H * d.D});
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto &v = saved[0], &s = saved[1], &st = saved[2], &l = saved[3], &w = saved[4];
    const Dims d = dims_of(v, l);
    const auto g = grads[0].contiguous();
    auto gv = torch::zeros_like(v), gl = torch::zeros_like(l), gw = torch::zeros_like(w);
    AT_DISPATCH_FLOATING_TYPES(v.scalar_type(), "ms_deform_attn_backward", [&] {
      backward_kernel<scalar_t>(v.data_ptr<scalar_t>(), s.data_ptr<int64_t>(), st.data_ptr<int64_t>(),
                                l.data_ptr<scalar_t>(), w.data_ptr<scalar_t>(), g.data_ptr<scalar_t>(),
                                gv.data_ptr<scalar_t>(), gl.data_ptr<scalar_t>(), gw.data_ptr<scalar_t>(), d);
    });
    return {gv, torch::Tensor(), torch::Tensor(), gl, gw};
  }
};

}  // namespace

torch::Tensor ms_deform_attn(const torch::Tensor& value_in, const torch::Tensor& spatial_shapes,
                             const torch::Tensor& level_start_index, const torch::Tensor& sampling_locations_in,
                             const torch::Tensor& attention_weights_in) {
  // A float32 island (core/precision.h): bfloat16 projections under autocast are sampled in float32.
  const Float32Island island;
  const auto value = float32_input(value_in), sampling_locations = float32_input(sampling_locations_in),
             attention_weights = float32_input(attention_weights_in);
  check_inputs(value, spatial_shapes, level_start_index, sampling_locations, attention_weights);
  if (dispatch_op("ms_deform_attn", value.device()) == OpPath::Reference) {
    return ms_deform_attn_reference(value, spatial_shapes, level_start_index, sampling_locations, attention_weights);
  }
  return MsDeformAttnFunction::apply(value, spatial_shapes, level_start_index, sampling_locations, attention_weights);
}

torch::Tensor ms_deform_attn_reference(const torch::Tensor& value, const torch::Tensor& spatial_shapes,
                                       const torch::Tensor& level_start_index, const torch::Tensor& sampling_locations,
                                       const torch::Tensor& attention_weights) {
  check_inputs(value, spatial_shapes, level_start_index, sampling_locations, attention_weights);
  namespace F = torch::nn::functional;
  const int64_t B = value.size(0), H = value.size(2), D = value.size(3);
  const int64_t Q = sampling_locations.size(1), L = sampling_locations.size(3), P = sampling_locations.size(4);
  const auto shapes = spatial_shapes.to(torch::kCPU);
  const auto starts = level_start_index.to(torch::kCPU);
  const auto grids = sampling_locations * 2 - 1;  // [0, 1] -> [-1, 1]
  std::vector<torch::Tensor> sampled;
  for (int64_t l = 0; l < L; ++l) {
    const int64_t hl = shapes[l][0].item<int64_t>(), wl = shapes[l][1].item<int64_t>();
    const int64_t s0 = starts[l].item<int64_t>();
    // (B, h·w, H, D) -> (B·H, D, h, w)
    const auto v = value.narrow(1, s0, hl * wl).permute({0, 2, 3, 1}).reshape({B * H, D, hl, wl});
    // (B, Q, H, P, 2) -> (B·H, Q, P, 2)
    const auto g = grids.select(3, l).permute({0, 2, 1, 3, 4}).reshape({B * H, Q, P, 2});
    sampled.push_back(F::grid_sample(v, g, F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(false)));
  }
  // (B·H, D, Q, L, P) weighted by (B·H, 1, Q, L, P), summed over L and P -> (B, H, D, Q) -> (B, Q, H·D)
  const auto stacked = torch::stack(sampled, 3);
  const auto w = attention_weights.permute({0, 2, 1, 3, 4}).reshape({B * H, 1, Q, L, P});
  const auto out = (stacked * w).sum({3, 4}).view({B, H, D, Q});
  return out.permute({0, 3, 1, 2}).reshape({B, Q, H * D});
}

}  // namespace cvtocc::ops
