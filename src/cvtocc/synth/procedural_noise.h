// Deterministic procedural noise for textures and placement (no global state, same values everywhere).
#pragma once

#include <cmath>
#include <cstdint>

namespace cvtocc::synth {

inline uint32_t hash_u32(uint32_t x) {
  x ^= x >> 16;
  x *= 0x7feb352dU;
  x ^= x >> 15;
  x *= 0x846ca68bU;
  x ^= x >> 16;
  return x;
}

/// Hash of an integer lattice point and a seed to [0, 1).
inline double lattice(int32_t x, int32_t y, int32_t z, uint32_t seed) {
  uint32_t h = hash_u32(static_cast<uint32_t>(x) * 0x8da6b343U ^ static_cast<uint32_t>(y) * 0xd8163841U ^
                        static_cast<uint32_t>(z) * 0xcb1ab31fU ^ seed * 0x9e3779b9U);
  return static_cast<double>(h >> 8) * (1.0 / 16777216.0);
}

/// Trilinear value noise in [0, 1) with a smoothstep fade; lattice spacing 1.
inline double value_noise(double x, double y, double z, uint32_t seed) {
  const double fx = std::floor(x), fy = std::floor(y), fz = std::floor(z);
  const int32_t ix = static_cast<int32_t>(fx), iy = static_cast<int32_t>(fy), iz = static_cast<int32_t>(fz);
  double tx = x - fx, ty = y - fy, tz = z - fz;
  tx = tx * tx * (3 - 2 * tx);
  ty = ty * ty * (3 - 2 * ty);
  tz = tz * tz * (3 - 2 * tz);
  auto lerp = [](double a, double b, double t) { return a + (b - a) * t; };
  const double c00 = lerp(lattice(ix, iy, iz, seed), lattice(ix + 1, iy, iz, seed), tx);
  const double c10 = lerp(lattice(ix, iy + 1, iz, seed), lattice(ix + 1, iy + 1, iz, seed), tx);
  const double c01 = lerp(lattice(ix, iy, iz + 1, seed), lattice(ix + 1, iy, iz + 1, seed), tx);
  const double c11 = lerp(lattice(ix, iy + 1, iz + 1, seed), lattice(ix + 1, iy + 1, iz + 1, seed), tx);
  return lerp(lerp(c00, c10, ty), lerp(c01, c11, ty), tz);
}

/// Two octaves: coarse variation plus fine grain (what makes points matchable across frames).
inline double detail_noise(double x, double y, double z, double scale, uint32_t seed) {
  return 0.6 * value_noise(x * scale, y * scale, z * scale, seed) +
         0.4 * value_noise(x * scale * 4.1, y * scale * 4.1, z * scale * 4.1, seed + 17);
}

}  // namespace cvtocc::synth
