// Platform-independent randomness. The standard library's distributions (and
// std::shuffle) are implementation-defined, so every draw that must be reproducible on
// any machine — splits, epoch orders, augmentation, rendering — goes through these.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <utility>
#include <vector>

namespace sq {

constexpr uint64_t kGoldenGamma = 0x9E3779B97F4A7C15ULL;

// splitmix64: a strong 64-bit mix, used to derive independent seeds from (seed, tags).
inline uint64_t splitmix64(uint64_t x) {
  x += kGoldenGamma;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

// Uniform in [0, 1) from the top 53 bits of one draw.
inline double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }
inline double uniform(std::mt19937_64& rng, double lo, double hi) { return lo + (hi - lo) * uniform01(rng); }

// Unbiased integer in [0, n), by rejection.
inline uint64_t draw_below(std::mt19937_64& rng, uint64_t n) {
  const uint64_t limit = std::numeric_limits<uint64_t>::max() - std::numeric_limits<uint64_t>::max() % n;
  uint64_t x;
  do {
    x = rng();
  } while (x >= limit);
  return x % n;
}

// Fisher-Yates with draw_below: the same permutation for a seed on every platform.
template <typename T>
void shuffle_in_place(std::vector<T>& v, std::mt19937_64& rng) {
  for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[draw_below(rng, i)]);
}

// Poisson(mean) by inversion, in pieces of mean <= 16 (a sum of Poissons is Poisson),
// so that exp(-mean) never underflows; the same count for a seed on every platform.
inline int64_t draw_poisson(std::mt19937_64& rng, double mean) {
  int64_t n = 0;
  while (mean > 0) {
    const double m = mean > 16 ? 16 : mean;
    mean -= m;
    double p = std::exp(-m), cdf = p;
    const double u = uniform01(rng);
    int64_t k = 0;
    while (u > cdf && k < 1000) {
      ++k;
      p *= m / static_cast<double>(k);
      cdf += p;
    }
    n += k;
  }
  return n;
}

}  // namespace sq
