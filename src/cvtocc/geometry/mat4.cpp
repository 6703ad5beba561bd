#include "cvtocc/geometry/mat4.h"

#include <cmath>
#include <iomanip>
#include <sstream>
#include <utility>

#include "cvtocc/core/error.h"

namespace cvtocc {

double Vec3::norm() const { return std::sqrt(dot(*this)); }

std::ostream& operator<<(std::ostream& out, const Vec3& v) {
  return out << "(" << v.x << ", " << v.y << ", " << v.z << ")";
}

Mat4::Mat4() : m_{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1} {}

Mat4 Mat4::from_row_major(const std::array<double, 16>& m) {
  Mat4 out;
  out.m_ = m;
  return out;
}

Mat4 Mat4::from_3x3(const std::array<double, 9>& m) {
  Mat4 out;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out(r, c) = m[r * 3 + c];
  return out;
}

Mat4 Mat4::from_tensor(const torch::Tensor& t) {
  TORCH_CHECK(t.dim() == 2 && ((t.size(0) == 4 && t.size(1) == 4) || (t.size(0) == 3 && t.size(1) == 3)),
              "Mat4::from_tensor: expected a (4, 4) or (3, 3) tensor, got ", t.sizes());
  const auto d = t.to(torch::kCPU, torch::kFloat64).contiguous();
  const double* p = d.data_ptr<double>();
  if (t.size(0) == 3) {
    std::array<double, 9> m{};
    std::copy(p, p + 9, m.begin());
    return from_3x3(m);
  }
  std::array<double, 16> m{};
  std::copy(p, p + 16, m.begin());
  return from_row_major(m);
}

Mat4 Mat4::diagonal(double a, double b, double c, double d) {
  Mat4 out;
  out(0, 0) = a;
  out(1, 1) = b;
  out(2, 2) = c;
  out(3, 3) = d;
  return out;
}

Mat4 Mat4::operator*(const Mat4& o) const {
  Mat4 out;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) {
      double s = 0;
      for (int k = 0; k < 4; ++k) s += (*this)(r, k) * o(k, c);
      out(r, c) = s;
    }
  }
  return out;
}

Mat4 Mat4::inverse() const {
  double a[4][8];
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) {
      a[r][c] = (*this)(r, c);
      a[r][c + 4] = r == c ? 1.0 : 0.0;
    }
  }
  double scale = 0;
  for (double v : m_) scale = std::max(scale, std::abs(v));
  for (int col = 0; col < 4; ++col) {
    int pivot = col;
    for (int r = col + 1; r < 4; ++r) {
      if (std::abs(a[r][col]) > std::abs(a[pivot][col])) pivot = r;
    }
    if (!(std::abs(a[pivot][col]) > 1e-12 * std::max(scale, 1e-300))) {
      throw input_error("matrix is singular and cannot be inverted: ", to_string());
    }
    if (pivot != col) std::swap(a[pivot], a[col]);
    const double inv = 1.0 / a[col][col];
    for (double& v : a[col]) v *= inv;
    for (int r = 0; r < 4; ++r) {
      if (r == col) continue;
      const double f = a[r][col];
      if (f == 0) continue;
      for (int c = 0; c < 8; ++c) a[r][c] -= f * a[col][c];
    }
  }
  Mat4 out;
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) out(r, c) = a[r][c + 4];
  return out;
}

Vec4 Mat4::apply(const Vec3& p) const {
  const auto& m = m_;
  return {m[0] * p.x + m[1] * p.y + m[2] * p.z + m[3], m[4] * p.x + m[5] * p.y + m[6] * p.z + m[7],
          m[8] * p.x + m[9] * p.y + m[10] * p.z + m[11], m[12] * p.x + m[13] * p.y + m[14] * p.z + m[15]};
}

Vec3 Mat4::apply_affine(const Vec3& p) const {
  const Vec4 h = apply(p);
  return {h.x, h.y, h.z};
}

torch::Tensor Mat4::to_tensor() const {
  return torch::from_blob(const_cast<double*>(m_.data()), {4, 4}, torch::kFloat64).clone();
}

double Mat4::max_abs_diff(const Mat4& o) const {
  double d = 0;
  for (int i = 0; i < 16; ++i) d = std::max(d, std::abs(m_[i] - o.m_[i]));
  return d;
}

std::string Mat4::to_string() const {
  std::ostringstream out;
  out << std::setprecision(10) << "[";
  for (int r = 0; r < 4; ++r) {
    out << (r ? ", [" : "[");
    for (int c = 0; c < 4; ++c) out << (c ? ", " : "") << (*this)(r, c);
    out << "]";
  }
  out << "]";
  return out.str();
}

}  // namespace cvtocc
