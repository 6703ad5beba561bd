// The four bilinear taps of a sample at pixel coordinates (y, x) with pixel centres on integers, zero outside
// the map: shared by the deformable-attention and deformable-convolution kernels. Corner order:
// (y0, x0), (y0, x0 + 1), (y0 + 1, x0), (y0 + 1, x0 + 1); ly, lx are the fractional parts.
#pragma once

#include <cmath>
#include <cstdint>

namespace cvtocc::ops {

template <class T>
struct BilinearTaps {
  int64_t idx[4];  ///< y · W + x of each corner (0 where outside)
  T w[4];          ///< bilinear weights
  bool ok[4];      ///< corner inside the map
  T ly, lx;

  BilinearTaps(T y, T x, int64_t H, int64_t W) {
    const T fy = std::floor(y), fx = std::floor(x);
    const int64_t y0 = static_cast<int64_t>(fy), x0 = static_cast<int64_t>(fx);
    ly = y - fy;
    lx = x - fx;
    const int64_t ys[4] = {y0, y0, y0 + 1, y0 + 1}, xs[4] = {x0, x0 + 1, x0, x0 + 1};
    const T ws[4] = {(1 - ly) * (1 - lx), (1 - ly) * lx, ly * (1 - lx), ly * lx};
    for (int k = 0; k < 4; ++k) {
      ok[k] = ys[k] >= 0 && ys[k] < H && xs[k] >= 0 && xs[k] < W;
      idx[k] = ok[k] ? ys[k] * W + xs[k] : 0;
      w[k] = ws[k];
    }
  }
};

}  // namespace cvtocc::ops
