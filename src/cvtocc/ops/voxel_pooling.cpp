#include "cvtocc/ops/voxel_pooling.h"

#include "cvtocc/core/precision.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/autograd.h>

#include "cvtocc/ops/op_dispatch.h"

namespace cvtocc::ops {

namespace {

void check_inputs(const torch::Tensor& depth, const torch::Tensor& features, const torch::Tensor& index,
                  int64_t num_voxels) {
  TORCH_CHECK(depth.dim() == 4, "voxel_pooling: expected depth (N, D, H, W), got ", depth.sizes());
  TORCH_CHECK(features.dim() == 4 && features.size(0) == depth.size(0) && features.size(1) == depth.size(2) &&
                  features.size(2) == depth.size(3),
              "voxel_pooling: expected features (", depth.size(0), ", ", depth.size(2), ", ", depth.size(3),
              ", C) for depth ", depth.sizes(), ", got ", features.sizes());
  TORCH_CHECK(index.sizes() == depth.sizes() && index.scalar_type() == torch::kInt64,
              "voxel_pooling: expected voxel_index ", depth.sizes(), " int64, got ", index.sizes(), " ",
              index.scalar_type());
  TORCH_CHECK(depth.scalar_type() == features.scalar_type() && at::isFloatingType(depth.scalar_type()),
              "voxel_pooling: expected floating depth and features of one dtype, got ", depth.scalar_type(), " and ",
              features.scalar_type());
  TORCH_CHECK(depth.device() == features.device() && depth.device() == index.device(),
              "voxel_pooling: depth, features and voxel_index on different devices");
  TORCH_CHECK(num_voxels > 0, "voxel_pooling: num_voxels must be positive, got ", num_voxels);
  if (index.numel() > 0) {
    const auto lo = index.min().item<int64_t>(), hi = index.max().item<int64_t>();
    TORCH_CHECK(lo >= -1 && hi < num_voxels, "voxel_pooling: voxel_index holds values in [", lo, ", ", hi,
                "], expected [-1, ", num_voxels, ")");
  }
}

struct Dims {
  int64_t N, D, H, W, C;
  int64_t pixel_of(int64_t point) const {  // point = ((n·D + d)·H + h)·W + w -> (n·H + h)·W + w
    const int64_t hw = point % (H * W), n = point / (D * H * W);
    return n * H * W + hw;
  }
};

Dims dims_of(const torch::Tensor& depth, const torch::Tensor& features) {
  return {depth.size(0), depth.size(1), depth.size(2), depth.size(3), features.size(3)};
}

// Each thread owns a block of channels of every voxel: no two threads write one element, and every voxel sums
// its points in point order (the reference's index_add_ order).
template <class T>
void forward_kernel(const T* depth, const T* feat, const int64_t* index, T* out, const Dims& d) {
  const int64_t points = d.N * d.D * d.H * d.W;
  const int64_t grain = 16;
  at::parallel_for(0, d.C, grain, [&](int64_t c0, int64_t c1) {
    for (int64_t p = 0; p < points; ++p) {
      const int64_t v = index[p];
      if (v < 0) continue;
      const T wgt = depth[p];
      const T* f = feat + d.pixel_of(p) * d.C;
      T* o = out + v * d.C;
      for (int64_t c = c0; c < c1; ++c) o[c] += wgt * f[c];
    }
  });
}

// d out(v, c) / d depth(p) = features(pixel(p), c) for v = index(p): one dot product per point.
template <class T>
void depth_grad_kernel(const T* feat, const int64_t* index, const T* grad_out, T* grad_depth, const Dims& d) {
  const int64_t points = d.N * d.D * d.H * d.W;
  at::parallel_for(0, points, 2048, [&](int64_t a, int64_t b) {
    for (int64_t p = a; p < b; ++p) {
      const int64_t v = index[p];
      if (v < 0) {
        grad_depth[p] = 0;
        continue;
      }
      const T* f = feat + d.pixel_of(p) * d.C;
      const T* g = grad_out + v * d.C;
      T acc = 0;
      for (int64_t c = 0; c < d.C; ++c) acc += g[c] * f[c];
      grad_depth[p] = acc;
    }
  });
}

// d out(v, c) / d features(pixel, c) = depth(p) for the D points p of the pixel: each pixel owns its row.
template <class T>
void feature_grad_kernel(const T* depth, const int64_t* index, const T* grad_out, T* grad_feat, const Dims& d) {
  const int64_t pixels = d.N * d.H * d.W, hw = d.H * d.W;
  at::parallel_for(0, pixels, 64, [&](int64_t a, int64_t b) {
    for (int64_t px = a; px < b; ++px) {
      const int64_t n = px / hw, r = px % hw;
      T* gf = grad_feat + px * d.C;
      for (int64_t c = 0; c < d.C; ++c) gf[c] = 0;
      for (int64_t k = 0; k < d.D; ++k) {
        const int64_t p = (n * d.D + k) * hw + r;
        const int64_t v = index[p];
        if (v < 0) continue;
        const T wgt = depth[p];
        const T* g = grad_out + v * d.C;
        for (int64_t c = 0; c < d.C; ++c) gf[c] += wgt * g[c];
      }
    }
  });
}

class VoxelPoolingFunction : public torch::autograd::Function<VoxelPoolingFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& depth,
                               const torch::Tensor& features, const torch::Tensor& index, int64_t num_voxels) {
    const auto dp = depth.contiguous(), ft = features.contiguous(), ix = index.contiguous();
    ctx->save_for_backward({dp, ft, ix});
    const Dims d = dims_of(dp, ft);
    auto out = torch::zeros({num_voxels, d.C}, dp.options());
    AT_DISPATCH_FLOATING_TYPES(dp.scalar_type(), "voxel_pooling_forward", [&] {
      forward_kernel<scalar_t>(dp.data_ptr<scalar_t>(), ft.data_ptr<scalar_t>(), ix.data_ptr<int64_t>(),
                               out.data_ptr<scalar_t>(), d);
    });
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    TORCH_CHECK(!torch::GradMode::is_enabled(),
                "voxel_pooling: differentiable once; its backward cannot build a graph (create_graph)");
    const auto saved = ctx->get_saved_variables();
    const auto &dp = saved[0], &ft = saved[1], &ix = saved[2];
    const Dims d = dims_of(dp, ft);
    const auto g = grads[0].contiguous();
    torch::Tensor gd, gf;
    AT_DISPATCH_FLOATING_TYPES(dp.scalar_type(), "voxel_pooling_backward", [&] {
      if (ctx->needs_input_grad(0)) {
        gd = torch::empty_like(dp);
        depth_grad_kernel<scalar_t>(ft.data_ptr<scalar_t>(), ix.data_ptr<int64_t>(), g.data_ptr<scalar_t>(),
                                    gd.data_ptr<scalar_t>(), d);
      }
      if (ctx->needs_input_grad(1)) {
        gf = torch::empty_like(ft);
        feature_grad_kernel<scalar_t>(dp.data_ptr<scalar_t>(), ix.data_ptr<int64_t>(), g.data_ptr<scalar_t>(),
                                      gf.data_ptr<scalar_t>(), d);
      }
    });
    return {gd, gf, torch::Tensor(), torch::Tensor()};
  }
};

}  // namespace

torch::Tensor voxel_pooling(const torch::Tensor& depth_in, const torch::Tensor& features_in,
                            const torch::Tensor& voxel_index, int64_t num_voxels) {
  // A float32 island (core/precision.h).
  const Float32Island island;
  const auto depth = float32_input(depth_in), features = float32_input(features_in);
  if (dispatch_op("voxel_pooling", depth.device()) == OpPath::Reference) {
    return voxel_pooling_reference(depth, features, voxel_index, num_voxels);  // it checks its inputs
  }
  check_inputs(depth, features, voxel_index, num_voxels);
  return VoxelPoolingFunction::apply(depth, features, voxel_index, num_voxels);
}

torch::Tensor voxel_pooling_reference(const torch::Tensor& depth, const torch::Tensor& features,
                                      const torch::Tensor& voxel_index, int64_t num_voxels) {
  check_inputs(depth, features, voxel_index, num_voxels);
  const int64_t C = features.size(3);
  // Points outside the grid get weight 0 and add an exact zero to voxel 0 (no data-dependent shapes: runs on any
  // device); then (N, D, H, W, 1) · (N, 1, H, W, C): every frustum point's weighted feature, summed per voxel.
  const auto weight = depth * (voxel_index >= 0).to(depth.scalar_type());
  const auto points = (weight.unsqueeze(-1) * features.unsqueeze(1)).reshape({-1, C});
  return torch::zeros({num_voxels, C}, points.options()).index_add(0, voxel_index.reshape({-1}).clamp_min(0), points);
}

}  // namespace cvtocc::ops
