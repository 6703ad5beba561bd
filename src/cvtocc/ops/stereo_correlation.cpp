#include "cvtocc/ops/stereo_correlation.h"

#include "cvtocc/core/precision.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/autograd.h>
#include <torch/nn/functional/vision.h>

#include <vector>

#include "cvtocc/ops/bilinear_taps.h"
#include "cvtocc/ops/op_dispatch.h"

namespace cvtocc::ops {

namespace {

void check_inputs(const torch::Tensor& cur, const torch::Tensor& prev, const torch::Tensor& grid,
                  const torch::Tensor& valid, int64_t groups) {
  TORCH_CHECK(cur.dim() == 4, "stereo_correlation: expected cur (N, C, H, W), got ", cur.sizes());
  TORCH_CHECK(prev.dim() == 4 && prev.size(1) == cur.size(1),
              "stereo_correlation: expected prev (M, ", cur.size(1), ", Hp, Wp), got ", prev.sizes());
  const int64_t N = cur.size(0), H = cur.size(2), W = cur.size(3), M = prev.size(0);
  TORCH_CHECK(grid.dim() == 6 && grid.size(0) == M && grid.size(1) == N && grid.size(3) == H && grid.size(4) == W &&
                  grid.size(5) == 2,
              "stereo_correlation: expected grid (", M, ", ", N, ", K, ", H, ", ", W, ", 2), got ", grid.sizes());
  TORCH_CHECK(valid.sizes() == grid.sizes().slice(0, 5) && valid.scalar_type() == torch::kBool,
              "stereo_correlation: expected valid ", grid.sizes().slice(0, 5), " bool, got ", valid.sizes(), " ",
              valid.scalar_type());
  TORCH_CHECK(groups >= 1 && cur.size(1) % groups == 0, "stereo_correlation: ", cur.size(1),
              " channels do not split into ", groups, " groups");
  TORCH_CHECK(cur.scalar_type() == prev.scalar_type() && cur.scalar_type() == grid.scalar_type() &&
                  at::isFloatingType(cur.scalar_type()),
              "stereo_correlation: expected floating cur, prev and grid of one dtype");
  TORCH_CHECK(cur.device() == prev.device() && cur.device() == grid.device() && cur.device() == valid.device(),
              "stereo_correlation: inputs on different devices");
}

struct Dims {
  int64_t N, C, H, W, M, Hp, Wp, K, G;
};

Dims dims_of(const torch::Tensor& cur, const torch::Tensor& prev, const torch::Tensor& grid, int64_t groups) {
  return {cur.size(0), cur.size(1), cur.size(2), cur.size(3), prev.size(0), prev.size(2), prev.size(3), grid.size(2),
          groups};
}

// The bilinear sample of camera m's channels-last map at a grid point (align_corners = false, zeros outside)
// into s (C values).
template <class T>
void sample_point(const T* prev_m, T gx, T gy, const Dims& d, T* s) {
  const T x = ((gx + 1) * static_cast<T>(d.Wp) - 1) / 2, y = ((gy + 1) * static_cast<T>(d.Hp) - 1) / 2;
  for (int64_t c = 0; c < d.C; ++c) s[c] = 0;
  const BilinearTaps<T> t(y, x, d.Hp, d.Wp);
  for (int q = 0; q < 4; ++q) {
    if (!t.ok[q]) continue;
    const T* p = prev_m + t.idx[q] * d.C;
    const T wq = t.w[q];
    for (int64_t c = 0; c < d.C; ++c) s[c] += wq * p[c];
  }
}

// For current pixel (n, h, w) and hypothesis k: every earlier camera m that sees the point, its sample into s
// (C values) and then use(s); returns how many cameras saw it.
template <class T, class Use>
int64_t for_each_view(const T* prev, const T* grid, const bool* valid, const Dims& d, int64_t n, int64_t k, int64_t h,
                      int64_t w, T* s, Use&& use) {
  int64_t count = 0;
  for (int64_t m = 0; m < d.M; ++m) {
    const int64_t i = (((m * d.N + n) * d.K + k) * d.H + h) * d.W + w;
    if (!valid[i]) continue;
    ++count;
    sample_point(prev + m * d.Hp * d.Wp * d.C, grid[2 * i], grid[2 * i + 1], d, s);
    use(static_cast<const T*>(s));
  }
  return count;
}

// cur (N, H, W, C) and prev (M, Hp, Wp, C) channels-last; out (N, G, K, H, W). Each (n, h) row is one thread's.
template <class T>
void forward_kernel(const T* cur, const T* prev, const T* grid, const bool* valid, T* out, const Dims& d) {
  const int64_t cg = d.C / d.G;
  at::parallel_for(0, d.N * d.H, 1, [&](int64_t a, int64_t b) {
    std::vector<T> s(static_cast<size_t>(d.C)), acc(static_cast<size_t>(d.G));
    for (int64_t nh = a; nh < b; ++nh) {
      const int64_t n = nh / d.H, h = nh % d.H;
      for (int64_t w = 0; w < d.W; ++w) {
        const T* c = cur + (nh * d.W + w) * d.C;
        for (int64_t k = 0; k < d.K; ++k) {
          for (auto& v : acc) v = 0;
          const int64_t count = for_each_view(prev, grid, valid, d, n, k, h, w, s.data(), [&](const T* sm) {
            for (int64_t g = 0; g < d.G; ++g) {
              T dot = 0;
              for (int64_t j = g * cg; j < (g + 1) * cg; ++j) dot += c[j] * sm[j];
              acc[static_cast<size_t>(g)] += dot;
            }
          });
          const T norm = count > 0 ? static_cast<T>(count) : T(1);
          for (int64_t g = 0; g < d.G; ++g) {
            out[(((n * d.G + g) * d.K + k) * d.H + h) * d.W + w] = acc[static_cast<size_t>(g)] / norm;
          }
        }
      }
    }
  });
}

// grad_cur (N, H, W, C) = Σ_k grad_out(n, g(c), k, h, w) / count · Σ_m valid · sample_m(c).
template <class T>
void backward_kernel(const T* prev, const T* grid, const bool* valid, const T* grad_out, T* grad_cur, const Dims& d) {
  const int64_t cg = d.C / d.G;
  at::parallel_for(0, d.N * d.H, 1, [&](int64_t a, int64_t b) {
    std::vector<T> s(static_cast<size_t>(d.C)), sum(static_cast<size_t>(d.C));
    for (int64_t nh = a; nh < b; ++nh) {
      const int64_t n = nh / d.H, h = nh % d.H;
      for (int64_t w = 0; w < d.W; ++w) {
        T* gc = grad_cur + (nh * d.W + w) * d.C;
        for (int64_t c = 0; c < d.C; ++c) gc[c] = 0;
        for (int64_t k = 0; k < d.K; ++k) {
          for (auto& v : sum) v = 0;
          const int64_t count = for_each_view(prev, grid, valid, d, n, k, h, w, s.data(), [&](const T* sm) {
            for (int64_t c = 0; c < d.C; ++c) sum[static_cast<size_t>(c)] += sm[c];
          });
          if (count == 0) continue;
          for (int64_t g = 0; g < d.G; ++g) {
            const T go = grad_out[(((n * d.G + g) * d.K + k) * d.H + h) * d.W + w] / static_cast<T>(count);
            for (int64_t j = g * cg; j < (g + 1) * cg; ++j) gc[j] += go * sum[static_cast<size_t>(j)];
          }
        }
      }
    }
  });
}

class StereoCorrelationFunction : public torch::autograd::Function<StereoCorrelationFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& cur,
                               const torch::Tensor& prev, const torch::Tensor& grid, const torch::Tensor& valid,
                               int64_t groups) {
    const auto c = cur.permute({0, 2, 3, 1}).contiguous(), p = prev.permute({0, 2, 3, 1}).contiguous();
    const auto g = grid.contiguous(), v = valid.contiguous();
    ctx->save_for_backward({p, g, v});
    ctx->saved_data["groups"] = groups;
    ctx->saved_data["cur_sizes"] = cur.sizes().vec();
    const Dims d = dims_of(cur, prev, grid, groups);
    auto out = torch::empty({d.N, d.G, d.K, d.H, d.W}, cur.options());
    AT_DISPATCH_FLOATING_TYPES(cur.scalar_type(), "stereo_correlation_forward", [&] {
      forward_kernel<scalar_t>(c.data_ptr<scalar_t>(), p.data_ptr<scalar_t>(), g.data_ptr<scalar_t>(),
                               v.data_ptr<bool>(), out.data_ptr<scalar_t>(), d);
    });
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    TORCH_CHECK(!torch::GradMode::is_enabled(),
                "stereo_correlation: differentiable once; its backward cannot build a graph (create_graph)");
    const auto saved = ctx->get_saved_variables();
    const auto &p = saved[0], &g = saved[1], &v = saved[2];
    const int64_t groups = ctx->saved_data["groups"].toInt();
    const auto sizes = ctx->saved_data["cur_sizes"].toIntVector();
    const Dims d{sizes[0], sizes[1], sizes[2], sizes[3], p.size(0), p.size(1), p.size(2), g.size(2), groups};
    const auto go = grads[0].contiguous();
    auto gc = torch::empty({d.N, d.H, d.W, d.C}, go.options());
    AT_DISPATCH_FLOATING_TYPES(go.scalar_type(), "stereo_correlation_backward", [&] {
      backward_kernel<scalar_t>(p.data_ptr<scalar_t>(), g.data_ptr<scalar_t>(), v.data_ptr<bool>(),
                                go.data_ptr<scalar_t>(), gc.data_ptr<scalar_t>(), d);
    });
    return {gc.permute({0, 3, 1, 2}), torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

}  // namespace

torch::Tensor stereo_correlation(const torch::Tensor& cur_in, const torch::Tensor& prev_in,
                                 const torch::Tensor& grid_in, const torch::Tensor& valid, int64_t groups) {
  // A float32 island (core/precision.h): the features and the sampling grid in float32.
  const Float32Island island;
  const auto cur = float32_input(cur_in), prev = float32_input(prev_in), grid = float32_input(grid_in);
  TORCH_CHECK(!prev.requires_grad() && !grid.requires_grad(),
              "stereo_correlation: differentiable in cur only (the earlier features and the grid are detached)");
  if (dispatch_op("stereo_correlation", cur.device()) == OpPath::Reference) {
    return stereo_correlation_reference(cur, prev, grid, valid, groups);  // it checks its inputs
  }
  check_inputs(cur, prev, grid, valid, groups);
  return StereoCorrelationFunction::apply(cur, prev, grid, valid, groups);
}

torch::Tensor stereo_correlation_reference(const torch::Tensor& cur, const torch::Tensor& prev, const torch::Tensor& grid,
                                           const torch::Tensor& valid, int64_t groups) {
  check_inputs(cur, prev, grid, valid, groups);
  namespace F = torch::nn::functional;
  const int64_t N = cur.size(0), C = cur.size(1), H = cur.size(2), W = cur.size(3);
  const int64_t M = prev.size(0), K = grid.size(2), G = groups;
  const auto c = cur.view({N, G, C / G, 1, H, W});
  torch::Tensor sum, count;
  for (int64_t m = 0; m < M; ++m) {
    // (1, C, N·K·H, W): camera m's features at every point, then (N, G, C / G, K, H, W).
    const auto sampled = F::grid_sample(prev[m].unsqueeze(0), grid[m].reshape({1, N * K * H, W, 2}),
                                        F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(false));
    const auto p = sampled.view({C, N, K, H, W}).permute({1, 0, 2, 3, 4}).reshape({N, G, C / G, K, H, W});
    const auto v = valid[m].to(cur.scalar_type()).unsqueeze(1);  // (N, 1, K, H, W)
    const auto corr = (c * p).sum(2) * v;
    sum = sum.defined() ? sum + corr : corr;
    count = count.defined() ? count + v : v;
  }
  return sum / count.clamp_min(1.0);
}

}  // namespace cvtocc::ops
