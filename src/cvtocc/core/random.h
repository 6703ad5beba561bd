// A small, platform-independent random generator. std::mt19937 is portable but the std distributions are
// not (their algorithms are implementation-defined), so everything that must give the same bytes on every
// machine (temporal queues, the synthetic world) draws through this class.
#pragma once

#include <cstdint>
#include <vector>

namespace cvtocc {

/// SplitMix64-seeded xoshiro256**.
class Rng {
 public:
  explicit Rng(uint64_t seed = 0);
  /// Independent stream for (seed, a, b, ...): the same inputs give the same stream.
  static Rng derive(uint64_t seed, uint64_t a, uint64_t b = 0, uint64_t c = 0);

  uint64_t next_u64();
  /// Uniform in [0, n) without modulo bias; n > 0.
  uint64_t below(uint64_t n);
  /// Uniform integer in [lo, hi] inclusive.
  int64_t uniform_int(int64_t lo, int64_t hi);
  /// Uniform in [0, 1) with 53 random bits.
  double uniform();
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  /// Standard normal (Box-Muller).
  double normal();
  bool bernoulli(double p) { return uniform() < p; }
  /// Fisher-Yates.
  template <class T>
  void shuffle(std::vector<T>& v) {
    for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[below(i)]);
  }

  /// The full state, for checkpoints.
  std::vector<uint64_t> state() const { return {s_[0], s_[1], s_[2], s_[3]}; }
  void set_state(const std::vector<uint64_t>& s);

 private:
  uint64_t s_[4];
};

}  // namespace cvtocc
