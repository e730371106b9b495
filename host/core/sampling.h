#pragma once
// Small sampling helpers shared by the behaviour model's synthesis and the tracker's
// propagation (both traverse the same automaton).
#include <algorithm>
#include <cmath>
#include <span>

#include <Eigen/Core>

#include "core/random.h"

namespace pirouette {

inline Eigen::VectorXd standardNormal(Eigen::Index size, Rng& rng) {
  Eigen::VectorXd z(size);
  for (Eigen::Index i = 0; i < size; ++i) z[i] = rng.normal();
  return z;
}

// An index drawn with probability ∝ exp(log_weights[i]), computed without overflow.
inline int drawFromLogWeights(std::span<const double> log_weights, Rng& rng) {
  const double top = *std::max_element(log_weights.begin(), log_weights.end());
  double total = 0.0;
  for (const double w : log_weights) total += std::exp(w - top);
  double u = rng.uniform() * total;
  for (std::size_t k = 0; k < log_weights.size(); ++k) {
    u -= std::exp(log_weights[k] - top);
    if (u <= 0) return static_cast<int>(k);
  }
  return static_cast<int>(log_weights.size()) - 1;
}

}  // namespace pirouette
