#include "cvtocc/ops/cost_volume_sampling.h"

#include "cvtocc/core/precision.h"

#include "cvtocc/core/large_tensor.h"
#include "cvtocc/ops/grid_arguments.h"
#include "cvtocc/ops/op_dispatch.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/autograd.h>
#include <torch/nn/functional.h>

#include <algorithm>
#include <cmath>
#include <cstring>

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
  bool strict_range = true;         // SampleMask::StrictRange
};

Setup make_setup(const torch::Tensor& volumes, const torch::Tensor& mats, const std::vector<double>& scales,
                 const VoxelGrid& grid, int64_t slots, bool strict_range) {
  Setup s{volumes.size(0), volumes.size(1), volumes.size(2), volumes.size(3), volumes.size(4),
          static_cast<int64_t>(scales.size()), slots, {}, scales, {}, {}, {}, {}, {}, nullptr, strict_range};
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
  int64_t off[8];  ///< (z · H + y) · W + x of each corner, 0 where outside
  T w[8];          ///< weights, 0 where outside
};

/// The samples of one output row (t, scale, z, y; all x) computed together: each step is one plain loop over
/// the row, which the compiler vectorises (the divisions above all). ok[x] is false where the warped point is
/// not strictly inside the range (with the strict range mask) or no tap is inside the volume; such samples are
/// zero.
template <class T>
struct RowSamples {
  std::vector<double> q[3];
  std::vector<T> pos[3];
  std::vector<char> ok;
  std::vector<Trilinear<T>> taps;

  explicit RowSamples(int64_t W) : ok(static_cast<size_t>(W)), taps(static_cast<size_t>(W)) {
    for (int a = 0; a < 3; ++a) {
      q[a].resize(static_cast<size_t>(W));
      pos[a].resize(static_cast<size_t>(W));
    }
  }

  void compute(const Setup& s, int64_t t, double scale, int64_t z, int64_t h) {
    const int64_t W = s.W;
    // The voxel centres of the row moved along their lines of sight, p_s = o + s · (p − o), about the ego
    // origin (o = 0: exactly s · p) or about each voxel's own origin (the paper's camera centre), then warped.
    const double* m = &s.m[static_cast<size_t>(t) * 16];
    const double* cx = s.centre[0].data();
    const double cy = s.centre[1][static_cast<size_t>(h)], cz = s.centre[2][static_cast<size_t>(z)];
    double* qa[3] = {q[0].data(), q[1].data(), q[2].data()};
    if (s.origins) {
      const double* o = s.origins + (z * s.H + h) * s.W * 3;
      for (int64_t w = 0; w < W; ++w) {
        const double* ow = o + w * 3;
        const double p0 = ow[0] + scale * (cx[w] - ow[0]), p1 = ow[1] + scale * (cy - ow[1]),
                     p2 = ow[2] + scale * (cz - ow[2]);
        for (int r = 0; r < 3; ++r) qa[r][w] = m[r * 4] * p0 + m[r * 4 + 1] * p1 + m[r * 4 + 2] * p2 + m[r * 4 + 3];
      }
    } else {
      const double p1 = scale * cy, p2 = scale * cz;
      for (int r = 0; r < 3; ++r) {
        const double m0 = m[r * 4], m1 = m[r * 4 + 1], m2 = m[r * 4 + 2], m3 = m[r * 4 + 3];
        double* qr = qa[r];
        for (int64_t w = 0; w < W; ++w) qr[w] = m0 * (scale * cx[w]) + m1 * p1 + m2 * p2 + m3;
      }
    }
    // Strict in-range mask (PaddingOnly: every sample passes here; the taps below still test the volume).
    char* okp = ok.data();
    if (s.strict_range) {
      for (int64_t w = 0; w < W; ++w) {
        okp[w] = s.lo[0] < qa[0][w] && qa[0][w] < s.hi[0] && s.lo[1] < qa[1][w] && qa[1][w] < s.hi[1] &&
                 s.lo[2] < qa[2][w] && qa[2][w] < s.hi[2];
      }
    } else {
      std::fill(okp, okp + W, char(1));
    }
    // Normalise in the feature dtype, then grid_sample's unnormalisation: ((g + 1) · size − 1) / 2.
    const int64_t size[3] = {s.W, s.H, s.Z};
    for (int a = 0; a < 3; ++a) {
      const T centre = static_cast<T>(s.cx[a]), half = static_cast<T>(s.half[a]), n = static_cast<T>(size[a]);
      const double* qr = qa[a];
      T* pr = pos[a].data();
      for (int64_t w = 0; w < W; ++w) {
        const T g = (static_cast<T>(qr[w]) - centre) / half;
        pr[w] = ((g + T(1)) * n - T(1)) / T(2);
      }
      if (!s.strict_range) {
        // Without the range mask a position may be anywhere (or NaN, from a bad pose): only those within one
        // voxel of the volume have a tap inside it, and only those may reach the integer conversion below.
        for (int64_t w = 0; w < W; ++w) okp[w] = okp[w] && pr[w] > T(-1) && pr[w] < n;
      }
    }
    for (int64_t w = 0; w < W; ++w) {
      if (!okp[w]) continue;
      const T px = pos[0][static_cast<size_t>(w)], py = pos[1][static_cast<size_t>(w)],
              pz = pos[2][static_cast<size_t>(w)];
      const T fx = std::floor(px), fy = std::floor(py), fz = std::floor(pz);
      const int64_t x0 = static_cast<int64_t>(fx), y0 = static_cast<int64_t>(fy), z0 = static_cast<int64_t>(fz);
      const T lx = px - fx, ly = py - fy, lz = pz - fz;
      Trilinear<T>& tri = taps[static_cast<size_t>(w)];
      const T wx[2] = {1 - lx, lx}, wy[2] = {1 - ly, ly}, wz[2] = {1 - lz, lz};
      const int64_t base = (z0 * s.H + y0) * s.W + x0;
      const int64_t step[2][2][2] = {{{0, 1}, {s.W, s.W + 1}}, {{s.H * s.W, s.H * s.W + 1}, {s.H * s.W + s.W, s.H * s.W + s.W + 1}}};
      bool any = true;
      if (x0 >= 0 && x0 + 1 < s.W && y0 >= 0 && y0 + 1 < s.H && z0 >= 0 && z0 + 1 < s.Z) {
        // All eight corners inside the volume (the common case): no per-corner tests.
        int n = 0;
        for (int dz = 0; dz < 2; ++dz)
          for (int dy = 0; dy < 2; ++dy)
            for (int dx = 0; dx < 2; ++dx, ++n) {
              tri.w[n] = wx[dx] * wy[dy] * wz[dz];
              tri.off[n] = base + step[dz][dy][dx];
            }
      } else {
        any = false;
        int n = 0;
        for (int dz = 0; dz < 2; ++dz)
          for (int dy = 0; dy < 2; ++dy)
            for (int dx = 0; dx < 2; ++dx, ++n) {
              const int64_t xi = x0 + dx, yi = y0 + dy, zi = z0 + dz;
              const bool in = xi >= 0 && xi < s.W && yi >= 0 && yi < s.H && zi >= 0 && zi < s.Z;
              tri.w[n] = in ? wx[dx] * wy[dy] * wz[dz] : T(0);
              tri.off[n] = in ? base + step[dz][dy][dx] : 0;
              any |= in;
            }
      }
      okp[w] = any;
    }
  }
};

/// A 16-byte SIMD vector of T (GCC/Clang vector extension: SSE on x86-64, NEON on ARM, plain code elsewhere).
template <class T>
struct Lanes;
template <>
struct Lanes<float> {
  typedef float type __attribute__((vector_size(16)));
};
template <>
struct Lanes<double> {
  typedef double type __attribute__((vector_size(16)));
};

/// NV · lanes channels c0 ... of one sample: the taps' weighted sum in the order grid_sample adds them (so that
/// the result is bit-identical; no fused multiply-add), kept in registers and stored into a (C, W) row buffer
/// at column w.
template <class T, int NV>
inline void sample_channel_block(const Trilinear<T>& tri, const T* frame, int64_t C, int64_t c0, T* rows,
                                 int64_t W, int64_t w) {
  using V = typename Lanes<T>::type;
  constexpr int L = static_cast<int>(16 / sizeof(T));
  V sum[NV] = {};
  for (int n = 0; n < 8; ++n) {
    const T wn = tri.w[n];
    if (wn == T(0)) continue;
    const T* src = frame + tri.off[n] * C + c0;
    for (int k = 0; k < NV; ++k) {
      V x;
      std::memcpy(&x, src + k * L, sizeof(V));
      sum[k] += wn * x;
    }
  }
  for (int k = 0; k < NV; ++k)
    for (int l = 0; l < L; ++l) rows[(c0 + k * L + l) * W + w] = sum[k][l];
}

/// One channel c of one sample, the same sum in scalar code (the channels a block does not cover).
template <class T>
inline void sample_channel(const Trilinear<T>& tri, const T* frame, int64_t C, int64_t c, T* rows, int64_t W,
                           int64_t w) {
  T sum = T(0);
  for (int n = 0; n < 8; ++n) {
    if (tri.w[n] == T(0)) continue;
    sum += tri.w[n] * frame[tri.off[n] * C + c];
  }
  rows[c * W + w] = sum;
}

template <class T>
void forward_kernel(const T* vol, T* out, const Setup& s) {
  // Frame by frame: a channels-last copy of the frame's volume (Z, H, W, C) makes each trilinear tap one
  // contiguous run of C features. One task per (scale, z, y) row computes the row's W taps, sums each sample's
  // channels in registers into a (C, W) buffer, and copies it out as C contiguous output rows (TemporalNet's
  // layout).
  const int64_t plane = s.Z * s.H * s.W, pad = s.slots - s.T, rows = s.Z * s.H, C = s.C, W = s.W;
  // `out` comes zero-filled: the missing-history slots stay zero, every row of a real frame is written below.
  std::vector<T> last(static_cast<size_t>(plane * C));
  for (int64_t t = 0; t < s.T; ++t) {
    const T* v = vol + t * C * plane;
    at::parallel_for(0, plane, 4096, [&](int64_t a, int64_t b) {
      for (int64_t i = a; i < b; ++i)
        for (int64_t c = 0; c < C; ++c) last[static_cast<size_t>(i * C + c)] = v[c * plane + i];
    });
    at::parallel_for(0, s.S * rows, 1, [&](int64_t a, int64_t b) {
      std::vector<T> buf(static_cast<size_t>(C * W));
      T* row_buf = buf.data();
      RowSamples<T> row(W);
      for (int64_t task = a; task < b; ++task) {
        const int64_t si = task / rows, zh = task % rows, z = zh / s.H, h = zh % s.H;
        row.compute(s, t, s.scales[static_cast<size_t>(si)], z, h);
        for (int64_t w = 0; w < W; ++w) {
          if (!row.ok[static_cast<size_t>(w)]) {
            for (int64_t c = 0; c < C; ++c) row_buf[c * W + w] = T(0);
            continue;
          }
          const Trilinear<T>& tri = row.taps[static_cast<size_t>(w)];
          constexpr int64_t lanes = 16 / static_cast<int64_t>(sizeof(T));
          int64_t c0 = 0;
          for (; c0 + 4 * lanes <= C; c0 += 4 * lanes) sample_channel_block<T, 4>(tri, last.data(), C, c0, row_buf, W, w);
          for (; c0 + lanes <= C; c0 += lanes) sample_channel_block<T, 1>(tri, last.data(), C, c0, row_buf, W, w);
          for (; c0 < C; ++c0) sample_channel(tri, last.data(), C, c0, row_buf, W, w);
        }
        T* o = out + (((pad + t) * s.S + si) * C) * plane + zh * W;
        for (int64_t c = 0; c < C; ++c) std::copy(row_buf + c * W, row_buf + (c + 1) * W, o + c * plane);
      }
    });
  }
}

template <class T>
void backward_kernel(const T* grad_out, T* grad_vol, const Setup& s) {
  const int64_t plane = s.Z * s.H * s.W, pad = s.slots - s.T, C = s.C, W = s.W;
  // Each task owns the grad_vol slices of one frame's block of channels (deterministic, no atomics) and computes
  // the taps of each row once for the whole block. Blocks are small enough to give every thread work. The
  // block's gradient is accumulated channels-last, so that each tap adds one contiguous run of `width` values,
  // in the same order per element as a plain loop over the samples, then transposed into grad_vol.
  const int64_t want = 4 * static_cast<int64_t>(at::get_num_threads());
  const int64_t wanted = std::max<int64_t>(1, std::min<int64_t>(C, (want + s.T - 1) / s.T));
  const int64_t width = std::max<int64_t>(1, (C + wanted - 1) / wanted);
  const int64_t blocks = (C + width - 1) / width;  // every block holds at least one channel
  at::parallel_for(0, s.T * blocks, 1, [&](int64_t a, int64_t b) {
    RowSamples<T> row(W);
    std::vector<T> acc, go(static_cast<size_t>(width));
    for (int64_t task = a; task < b; ++task) {
      const int64_t t = task / blocks, c_begin = (task % blocks) * width, c_end = std::min(C, c_begin + width);
      const int64_t n_c = c_end - c_begin;
      acc.assign(static_cast<size_t>(plane * n_c), T(0));
      T* ac = acc.data();
      for (int64_t si = 0; si < s.S; ++si) {
        const T* g = grad_out + (((pad + t) * s.S + si) * C + c_begin) * plane;
        for (int64_t z = 0; z < s.Z; ++z)
          for (int64_t h = 0; h < s.H; ++h) {
            row.compute(s, t, s.scales[static_cast<size_t>(si)], z, h);
            const int64_t base = (z * s.H + h) * W;
            for (int64_t w = 0; w < W; ++w) {
              if (!row.ok[static_cast<size_t>(w)]) continue;
              for (int64_t k = 0; k < n_c; ++k) go[static_cast<size_t>(k)] = g[k * plane + base + w];
              const Trilinear<T>& tri = row.taps[static_cast<size_t>(w)];
              for (int n = 0; n < 8; ++n) {
                const T wn = tri.w[n];
                if (wn == T(0)) continue;
                T* dst = ac + tri.off[n] * n_c;
                for (int64_t k = 0; k < n_c; ++k) dst[k] += wn * go[static_cast<size_t>(k)];
              }
            }
          }
      }
      T* gv = grad_vol + (t * C + c_begin) * plane;
      for (int64_t k = 0; k < n_c; ++k)
        for (int64_t i = 0; i < plane; ++i) gv[k * plane + i] = ac[i * n_c + k];
    }
  });
}

class CostVolumeSampleFunction : public torch::autograd::Function<CostVolumeSampleFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& volumes,
                               const torch::Tensor& mats, const torch::Tensor& origins, std::vector<double> scales,
                               std::vector<double> range, std::vector<double> voxel, int64_t slots,
                               bool strict_range) {
    const VoxelGrid grid = detail::grid_from_arguments(range, voxel);
    const auto v = volumes.contiguous();
    Setup s = make_setup(v, mats, scales, grid, slots, strict_range);
    const auto o = origins.to(torch::kCPU, torch::kFloat64).contiguous();
    if (o.numel() > 0) s.origins = o.data_ptr<double>();
    ctx->save_for_backward({mats, o});
    ctx->saved_data["scales"] = scales;
    ctx->saved_data["range"] = range;
    ctx->saved_data["voxel"] = voxel;
    ctx->saved_data["slots"] = slots;
    ctx->saved_data["strict_range"] = strict_range;
    ctx->saved_data["shape"] = v.sizes().vec();
    auto out = zeros_large_cpu({slots * s.S * s.C, s.Z, s.H, s.W}, v.scalar_type());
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
    const bool strict_range = ctx->saved_data["strict_range"].toBool();
    const auto shape = ctx->saved_data["shape"].toIntVector();
    const VoxelGrid grid = detail::grid_from_arguments(range, voxel);
    const auto g = grads[0].contiguous();
    auto gv = torch::zeros(shape, g.options());
    Setup s = make_setup(gv, mats, scales, grid, slots, strict_range);
    if (origins.numel() > 0) s.origins = origins.data_ptr<double>();
    AT_DISPATCH_FLOATING_TYPES(g.scalar_type(), "cost_volume_sample_backward", [&] {
      backward_kernel<scalar_t>(g.data_ptr<scalar_t>(), gv.data_ptr<scalar_t>(), s);
    });
    return {gv,
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor(),
            torch::Tensor()};
  }
};

}  // namespace

torch::Tensor cost_volume_sample(const torch::Tensor& volumes_in, const torch::Tensor& curr_to_frame,
                                 const std::vector<double>& scales, const VoxelGrid& grid, int64_t slots,
                                 const torch::Tensor& origins, SampleMask mask) {
  // A float32 island (core/precision.h): the sampling reads and writes float32 under autocast too.
  const Float32Island island;
  const auto volumes = float32_input(volumes_in);
  check(volumes, curr_to_frame, scales, grid, slots, origins);
  if (dispatch_op("cost_volume_sample", volumes.device()) == OpPath::Reference) {
    return cost_volume_sample_reference(volumes, curr_to_frame, scales, grid, slots, origins, mask);
  }
  const auto g = detail::grid_arguments(grid);
  // autograd::Function wants defined tensors: "no origins" travels as an empty one.
  const auto o = origins.defined() ? origins : torch::empty({0}, torch::kFloat64);
  return CostVolumeSampleFunction::apply(volumes, curr_to_frame, o, scales, g.range, g.voxel, slots,
                                         mask == SampleMask::StrictRange);
}

torch::Tensor cost_volume_sample_reference(const torch::Tensor& volumes, const torch::Tensor& curr_to_frame,
                                           const std::vector<double>& scales, const VoxelGrid& grid, int64_t slots,
                                           const torch::Tensor& origins, SampleMask mask) {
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
    const auto g = (q.to(volumes.scalar_type()) - bias) / half;          // normalised (x, y, z)
    // grid_sample wants (N, D, H, W, 3) = (S, Z, H, W, 3) with the last dim (x, y, z).
    const auto grid5 = g.permute({0, 3, 2, 1, 4});
    const auto feats = volumes[t].unsqueeze(0).expand({S, C, Z, H, W});  // repeated per scale
    auto sampled = F::grid_sample(feats, grid5, F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(false));  // (S, C, Z, H, W)
    if (mask == SampleMask::StrictRange) {
      const auto in_range = ((q > lo) & (q < hi)).all(-1);  // (S, W, H, Z)
      sampled = sampled * in_range.permute({0, 3, 2, 1}).unsqueeze(1).to(sampled.scalar_type());
    }
    frames.push_back(sampled);
  }
  auto out = torch::stack(frames);  // (T, S, C, Z, H, W)
  if (slots > T) out = torch::cat({torch::zeros({slots - T, S, C, Z, H, W}, out.options()), out});
  return out.reshape({slots * S * C, Z, H, W});
}

}  // namespace cvtocc::ops
