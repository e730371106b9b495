#pragma once
// Every random choice flows from one seed (DESIGN §3): components take an Rng& rather than
// making their own generators.
#include <cstdint>
#include <random>

namespace pirouette {

class Rng {
 public:
  explicit Rng(std::uint64_t seed) : engine_(seed) {}

  double uniform(double lo = 0.0, double hi = 1.0) {
    return std::uniform_real_distribution<double>(lo, hi)(engine_);
  }
  double normal(double mean = 0.0, double stddev = 1.0) {
    return std::normal_distribution<double>(mean, stddev)(engine_);
  }
 private:
  std::mt19937_64 engine_;
};

}  // namespace pirouette
