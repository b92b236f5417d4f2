// A small deterministic random generator (SplitMix64). The standard library's
// distributions are implementation-defined, so the simulator draws its own to
// keep sessions byte-identical for a seed on every platform.
#pragma once

#include <cmath>
#include <cstdint>

namespace hazmap::sim {

class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(seed) {}
  // A generator for a sub-stream (e.g. one frame), independent of draw order.
  static Rng For(uint64_t seed, uint64_t stream, uint64_t index = 0) {
    Rng r(seed ^ (0x9E3779B97F4A7C15ull * (stream + 1)) ^ (0xBF58476D1CE4E5B9ull * (index + 1)));
    r.Next();
    return r;
  }

  uint64_t Next() {
    uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  // Uniform in [0, 1).
  double Uniform() { return double(Next() >> 11) * 0x1.0p-53; }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // Uniform integer in [0, n).
  uint64_t Index(uint64_t n) { return n ? Next() % n : 0; }
  bool Chance(double p) { return Uniform() < p; }
  // Standard normal (Box-Muller; one value per call, deterministic).
  double Normal() {
    const double u1 = 1.0 - Uniform();  // (0, 1]
    const double u2 = Uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
  }
  double Normal(double mean, double sigma) { return mean + sigma * Normal(); }

 private:
  uint64_t state_;
};

}  // namespace hazmap::sim
