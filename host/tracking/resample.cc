#include "tracking/resample.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include "core/error.h"

namespace pirouette::tracking {
namespace {

// Normalised exp(−β·(D − min D)) into `weights`; returns the effective sample size.
double weigh(std::span<const float> divergences, float lowest, double beta, std::vector<double>& weights) {
  weights.resize(divergences.size());
  double total = 0;
  for (std::size_t i = 0; i < divergences.size(); ++i) {
    weights[i] = std::isfinite(divergences[i]) ? std::exp(-beta * (divergences[i] - lowest)) : 0.0;
    total += weights[i];
  }
  for (double& w : weights) w /= total;
  return effectiveSampleSize(weights);
}

}  // namespace

double effectiveSampleSize(std::span<const double> weights) {
  double squares = 0;
  for (const double w : weights) squares += w * w;
  return squares > 0 ? 1.0 / squares : 0.0;
}

double temperedWeights(std::span<const float> divergences, double survival, double max_beta, std::vector<double>& weights) {
  if (divergences.empty()) throw Error("no particles to weigh");
  float lowest = INFINITY;
  for (const float d : divergences) {
    if (std::isfinite(d)) lowest = std::min(lowest, d);
  }
  if (!std::isfinite(lowest)) throw Error("every particle's divergence is infinite or NaN");
  const double target = survival * static_cast<double>(divergences.size());
  if (weigh(divergences, lowest, max_beta, weights) >= target) return max_beta;
  double lo = 0, hi = max_beta;  // ESS falls as β grows
  for (int i = 0; i < 40; ++i) {
    const double mid = 0.5 * (lo + hi);
    (weigh(divergences, lowest, mid, weights) > target ? lo : hi) = mid;
  }
  weigh(divergences, lowest, lo, weights);
  return lo;
}

std::vector<int> systematicResample(std::span<const double> weights, int count, Rng& rng) {
  const double total = std::accumulate(weights.begin(), weights.end(), 0.0);
  if (weights.empty() || !(total > 0)) throw Error("resampling needs positive weights");
  std::vector<int> picks(count);
  const double step = total / count;
  double position = rng.uniform() * step, cumulative = weights[0];
  std::size_t i = 0;
  for (int n = 0; n < count; ++n, position += step) {
    while (position > cumulative && i + 1 < weights.size()) cumulative += weights[++i];
    picks[n] = static_cast<int>(i);
  }
  return picks;
}

}  // namespace pirouette::tracking
