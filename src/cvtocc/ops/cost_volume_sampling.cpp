#include "cvtocc/ops/cost_volume_sampling.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/autograd.h>
#include <torch/nn/functional.h>

#include <cmath>

namespace cvtocc::ops {

namespace {

void check(const torch::Tensor& volumes, const torch::Tensor& m, const std::vector<double>& scales,
           const VoxelGrid& grid, int64_t slots, const torch::Tensor& origins) {
  TORCH_CHECK(volumes.dim() == 5, "cost_volume_sample: expected volumes (T, C, Z, H, W), got ", volumes.sizes());
  TORCH_CHECK(volumes.size(2) == grid.size_z() && volumes.size(3) == grid.size_y() && volumes.size(4) == grid.size_x(),
              "cost_volume_sample: expected volumes of (Z, H, W) = (", grid.size_z(), ", ", grid.size_y(), ", ",
              grid.size_x(), "), got ", volumes.sizes());
  TORCH_CHECK(m.dim() == 3 && m.size(0) == volumes.size(0) && m.size(1) == 4 && m.size(2) == 4,
              "cost_volume_sample: expected curr_to_frame (", volumes.size(0), ", 4, 4), got ", m.sizes());
  TORCH_CHECK(!scales.empty(), "cost_volume_sample: expected at least one scale");
  TORCH_CHECK(slots >= volumes.size(0), "cost_volume_sample: ", volumes.size(0), " frames do not fit ", slots, " slots");
  TORCH_CHECK(!origins.defined() || origins.sizes() == at::IntArrayRef({grid.size_z(), grid.size_y(), grid.size_x(), 3}),
              "cost_volume_sample: expected origins (Z, H, W, 3) = (", grid.size_z(), ", ", grid.size_y(), ", ",
              grid.size_x(), ", 3), got ", origins.sizes());
}

struct Setup {
  int64_t T, C, Z, H, W, S, slots;
  std::vector<double> m;       // T x 16 row-major
  std::vector<double> scales;
  double lo[3], hi[3];         // range
  double cx[3], half[3];       // normalisation
  std::vector<double> centre[3];  // voxel centres per axis (x, y, z), as VoxelGrid::axis_centres
  const double* origins = nullptr;  // (Z, H, W, 3) line-of-sight origins, or none (the ego origin)
};

Setup make_setup(const torch::Tensor& volumes, const torch::Tensor& mats, const std::vector<double>& scales,
                 const VoxelGrid& grid, int64_t slots) {
  Setup s{volumes.size(0), volumes.size(1), volumes.size(2), volumes.size(3), volumes.size(4),
          static_cast<int64_t>(scales.size()), slots, {}, scales, {}, {}, {}, {}, {}};
  const auto m = mats.to(torch::kCPU, torch::kFloat64).contiguous();
  s.m.assign(m.data_ptr<double>(), m.data_ptr<double>() + m.numel());
  const Vec3 c = grid.range_centre(), h = grid.half_extent();
  for (int a = 0; a < 3; ++a) {
    s.lo[a] = grid.range()[a];
    s.hi[a] = grid.range()[a + 3];
    const auto axis = grid.axis_centres(a).contiguous();
    s.centre[a].assign(axis.data_ptr<double>(), axis.data_ptr<double>() + axis.numel());
  }
  s.cx[0] = c.x, s.cx[1] = c.y, s.cx[2] = c.z;
  s.half[0] = h.x, s.half[1] = h.y, s.half[2] = h.z;
  return s;
}

/// The trilinear taps of one sample, following grid_sample(align_corners = false) in the feature dtype.
template <class T>
struct Trilinear {
  int64_t off[8];
  T w[8];
  bool any = false;
};

template <class T>
bool sample_point(const Setup& s, int64_t t, double scale, int64_t z, int64_t h, int64_t w, Trilinear<T>& tri) {
  // The voxel centre of (x = w, y = h, z) moved along its line of sight, p_s = o + s · (p − o), about the ego
  // origin (o = 0: exactly s · p) or about the voxel's own origin (the paper's camera centre), then warped.
  const double c[3] = {s.centre[0][static_cast<size_t>(w)], s.centre[1][static_cast<size_t>(h)],
                       s.centre[2][static_cast<size_t>(z)]};
  double p[3];
  if (s.origins) {
    const double* o = s.origins + ((z * s.H + h) * s.W + w) * 3;
    for (int a = 0; a < 3; ++a) p[a] = o[a] + scale * (c[a] - o[a]);
  } else {
    for (int a = 0; a < 3; ++a) p[a] = scale * c[a];
  }
  const double* m = &s.m[static_cast<size_t>(t) * 16];
  double q[3];
  for (int r = 0; r < 3; ++r) q[r] = m[r * 4] * p[0] + m[r * 4 + 1] * p[1] + m[r * 4 + 2] * p[2] + m[r * 4 + 3];
  for (int a = 0; a < 3; ++a) {
    if (!(s.lo[a] < q[a] && q[a] < s.hi[a])) return false;  // strict in-range mask
  }
  // Normalise in the feature dtype, then grid_sample's unnormalisation: ((g + 1) · size − 1) / 2.
  const int64_t size[3] = {s.W, s.H, s.Z};
  T pos[3];
  for (int a = 0; a < 3; ++a) {
    const T g = (static_cast<T>(q[a]) - static_cast<T>(s.cx[a])) / static_cast<T>(s.half[a]);
    pos[a] = ((g + T(1)) * static_cast<T>(size[a]) - T(1)) / T(2);
  }
  const T fx = std::floor(pos[0]), fy = std::floor(pos[1]), fz = std::floor(pos[2]);
  const int64_t x0 = static_cast<int64_t>(fx), y0 = static_cast<int64_t>(fy), z0 = static_cast<int64_t>(fz);
  const T lx = pos[0] - fx, ly = pos[1] - fy, lz = pos[2] - fz;
  int n = 0;
  for (int dz = 0; dz < 2; ++dz)
    for (int dy = 0; dy < 2; ++dy)
      for (int dx = 0; dx < 2; ++dx, ++n) {
        const int64_t xi = x0 + dx, yi = y0 + dy, zi = z0 + dz;
        const bool in = xi >= 0 && xi < s.W && yi >= 0 && yi < s.H && zi >= 0 && zi < s.Z;
        tri.w[n] = in ? (dx ? lx : 1 - lx) * (dy ? ly : 1 - ly) * (dz ? lz : 1 - lz) : T(0);
        tri.off[n] = in ? (zi * s.H + yi) * s.W + xi : 0;
        tri.any |= in;
      }
  return tri.any;
}

template <class T>
void forward_kernel(const T* vol, T* out, const Setup& s) {
  // Frame by frame: a channels-last copy of the frame's volume (Z, H, W, C) makes each trilinear tap one
  // contiguous run of C features. One task per (scale, z, y) row computes the row's W taps, accumulates the
  // W x C samples in a small buffer, and writes them as C contiguous output rows (TemporalNet's layout).
  const int64_t plane = s.Z * s.H * s.W, pad = s.slots - s.T, rows = s.Z * s.H, C = s.C;
  std::vector<T> last(static_cast<size_t>(plane * C));
  for (int64_t t = 0; t < s.T; ++t) {
    const T* v = vol + t * C * plane;
    at::parallel_for(0, plane, 4096, [&](int64_t a, int64_t b) {
      for (int64_t i = a; i < b; ++i)
        for (int64_t c = 0; c < C; ++c) last[static_cast<size_t>(i * C + c)] = v[c * plane + i];
    });
    at::parallel_for(0, s.S * rows, 1, [&](int64_t a, int64_t b) {
      std::vector<T> acc(static_cast<size_t>(s.W * C));
      std::vector<char> ok(static_cast<size_t>(s.W));
      for (int64_t task = a; task < b; ++task) {
        const int64_t si = task / rows, zh = task % rows, z = zh / s.H, h = zh % s.H;
        bool any = false;
        for (int64_t w = 0; w < s.W; ++w) {
          Trilinear<T> tri;
          ok[static_cast<size_t>(w)] = sample_point(s, t, s.scales[static_cast<size_t>(si)], z, h, w, tri);
          T* dst = acc.data() + w * C;
          std::fill(dst, dst + C, T(0));
          if (!ok[static_cast<size_t>(w)]) continue;
          any = true;
          for (int n = 0; n < 8; ++n) {
            if (tri.w[n] == T(0)) continue;
            const T wn = tri.w[n];
            const T* src = last.data() + tri.off[n] * C;
            for (int64_t c = 0; c < C; ++c) dst[c] += wn * src[c];
          }
        }
        if (!any) continue;  // the row stays zero
        T* o = out + (((pad + t) * s.S + si) * C) * plane + zh * s.W;
        for (int64_t c = 0; c < C; ++c) {
          T* oc = o + c * plane;
          for (int64_t w = 0; w < s.W; ++w) oc[w] = acc[static_cast<size_t>(w * C + c)];
        }
      }
    });
  }
}

template <class T>
void backward_kernel(const T* grad_out, T* grad_vol, const Setup& s) {
  const int64_t plane = s.Z * s.H * s.W, pad = s.slots - s.T;
  // Each (frame, channel) owns its slice of grad_vol.
  at::parallel_for(0, s.T * s.C, 1, [&](int64_t a, int64_t b) {
    for (int64_t tc = a; tc < b; ++tc) {
      const int64_t t = tc / s.C, c = tc % s.C;
      T* gv = grad_vol + tc * plane;
      for (int64_t si = 0; si < s.S; ++si) {
        const T* g = grad_out + (((pad + t) * s.S + si) * s.C + c) * plane;
        for (int64_t z = 0; z < s.Z; ++z)
          for (int64_t h = 0; h < s.H; ++h)
            for (int64_t w = 0; w < s.W; ++w) {
              Trilinear<T> tri;
              if (!sample_point(s, t, s.scales[static_cast<size_t>(si)], z, h, w, tri)) continue;
              const T go = g[(z * s.H + h) * s.W + w];
              for (int n = 0; n < 8; ++n) gv[tri.off[n]] += tri.w[n] * go;
            }
      }
    }
  });
}

class CostVolumeSampleFunction : public torch::autograd::Function<CostVolumeSampleFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& volumes,
                               const torch::Tensor& mats, const torch::Tensor& origins, std::vector<double> scales,
                               std::vector<double> range, std::vector<double> voxel, int64_t slots) {
    GridConfig gc;
    std::copy(range.begin(), range.end(), gc.point_cloud_range.begin());
    std::copy(voxel.begin(), voxel.end(), gc.voxel_size.begin());
    const VoxelGrid grid(gc);
    const auto v = volumes.contiguous();
    Setup s = make_setup(v, mats, scales, grid, slots);
    const auto o = origins.to(torch::kCPU, torch::kFloat64).contiguous();
    if (o.numel() > 0) s.origins = o.data_ptr<double>();
    ctx->save_for_backward({mats, o});
    ctx->saved_data["scales"] = scales;
    ctx->saved_data["range"] = range;
    ctx->saved_data["voxel"] = voxel;
    ctx->saved_data["slots"] = slots;
    ctx->saved_data["shape"] = v.sizes().vec();
    auto out = torch::zeros({slots * s.S * s.C, s.Z, s.H, s.W}, v.options());
    AT_DISPATCH_FLOATING_TYPES(v.scalar_type(), "cost_volume_sample", [&] {
      forward_kernel<scalar_t>(v.data_ptr<scalar_t>(), out.data_ptr<scalar_t>(), s);
    });
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto& mats = saved[0];
    const auto& origins = saved[1];
    const auto scales = ctx->saved_data["scales"].toDoubleVector();
    const auto range = ctx->saved_data["range"].toDoubleVector();
    const auto voxel = ctx->saved_data["voxel"].toDoubleVector();
    const int64_t slots = ctx->saved_data["slots"].toInt();
    const auto shape = ctx->saved_data["shape"].toIntVector();
    GridConfig gc;
    std::copy(range.begin(), range.end(), gc.point_cloud_range.begin());
    std::copy(voxel.begin(), voxel.end(), gc.voxel_size.begin());
    const VoxelGrid grid(gc);
    const auto g = grads[0].contiguous();
    auto gv = torch::zeros(shape, g.options());
    Setup s = make_setup(gv, mats, scales, grid, slots);
    if (origins.numel() > 0) s.origins = origins.data_ptr<double>();
    AT_DISPATCH_FLOATING_TYPES(g.scalar_type(), "cost_volume_sample_backward", [&] {
      backward_kernel<scalar_t>(g.data_ptr<scalar_t>(), gv.data_ptr<scalar_t>(), s);
    });
    return {gv, torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

}  // namespace

torch::Tensor cost_volume_sample(const torch::Tensor& volumes, const torch::Tensor& curr_to_frame,
                                 const std::vector<double>& scales, const VoxelGrid& grid, int64_t slots,
                                 const torch::Tensor& origins) {
  check(volumes, curr_to_frame, scales, grid, slots, origins);
  TORCH_CHECK(volumes.device().is_cpu(), "cost_volume_sample: this build has the CPU kernel only; use "
              "cost_volume_sample_reference for ", volumes.device(), " tensors");
  std::vector<double> range(grid.range().begin(), grid.range().end());
  std::vector<double> voxel(grid.voxel_size().begin(), grid.voxel_size().end());
  // autograd::Function wants defined tensors: "no origins" travels as an empty one.
  const auto o = origins.defined() ? origins : torch::empty({0}, torch::kFloat64);
  return CostVolumeSampleFunction::apply(volumes, curr_to_frame, o, scales, range, voxel, slots);
}

torch::Tensor cost_volume_sample_reference(const torch::Tensor& volumes, const torch::Tensor& curr_to_frame,
                                           const std::vector<double>& scales, const VoxelGrid& grid, int64_t slots,
                                           const torch::Tensor& origins) {
  check(volumes, curr_to_frame, scales, grid, slots, origins);
  namespace F = torch::nn::functional;
  const int64_t T = volumes.size(0), C = volumes.size(1), Z = grid.size_z(), H = grid.size_y(), W = grid.size_x();
  const int64_t S = static_cast<int64_t>(scales.size());
  const auto dev = volumes.device();
  // Reference grid in float64, meshed (w, h, z) as the official code does, scaled: (S, W, H, Z, 3).
  const auto centres = grid.centres().to(dev);  // (X, Y, Z, 3) = (w, h, z, 3)
  const auto sc = torch::tensor(scales, torch::TensorOptions().dtype(torch::kFloat64).device(dev)).view({S, 1, 1, 1, 1});
  torch::Tensor pts;
  if (origins.defined()) {
    const auto o = origins.to(dev, torch::kFloat64).permute({2, 1, 0, 3}).unsqueeze(0);  // (1, W, H, Z, 3)
    pts = o + sc * (centres.unsqueeze(0) - o);
  } else {
    pts = sc * centres.unsqueeze(0);
  }
  const auto homo = torch::cat({pts, torch::ones_like(pts.narrow(-1, 0, 1))}, -1);  // (S, W, H, Z, 4)
  const Vec3 c = grid.range_centre(), h = grid.half_extent();
  const auto fopt = volumes.options();
  const auto bias = torch::tensor({c.x, c.y, c.z}, fopt), half = torch::tensor({h.x, h.y, h.z}, fopt);
  const auto lo = torch::tensor({grid.range()[0], grid.range()[1], grid.range()[2]}, torch::TensorOptions().dtype(torch::kFloat64).device(dev));
  const auto hi = torch::tensor({grid.range()[3], grid.range()[4], grid.range()[5]}, torch::TensorOptions().dtype(torch::kFloat64).device(dev));
  std::vector<torch::Tensor> frames;
  for (int64_t t = 0; t < T; ++t) {
    const auto m = curr_to_frame[t].to(dev, torch::kFloat64);
    const auto q = torch::matmul(homo, m.t()).narrow(-1, 0, 3);          // (S, W, H, Z, 3)
    const auto in_range = ((q > lo) & (q < hi)).all(-1);                 // (S, W, H, Z)
    const auto g = (q.to(volumes.scalar_type()) - bias) / half;          // normalised (x, y, z)
    // grid_sample wants (N, D, H, W, 3) = (S, Z, H, W, 3) with the last dim (x, y, z).
    const auto grid5 = g.permute({0, 3, 2, 1, 4});
    const auto feats = volumes[t].unsqueeze(0).expand({S, C, Z, H, W});  // repeated per scale
    auto sampled = F::grid_sample(feats, grid5, F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(false));  // (S, C, Z, H, W)
    sampled = sampled * in_range.permute({0, 3, 2, 1}).unsqueeze(1).to(sampled.scalar_type());
    frames.push_back(sampled);
  }
  auto out = torch::stack(frames);  // (T, S, C, Z, H, W)
  if (slots > T) out = torch::cat({torch::zeros({slots - T, S, C, Z, H, W}, out.options()), out});
  return out.reshape({slots * S * C, Z, H, W});
}

}  // namespace cvtocc::ops
