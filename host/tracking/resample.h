#pragma once
// Weights from divergences, and sample-importance resampling (SIR).
//
// The likelihood of a particle is exp(−β·D) with D = D_KL(F‖G) (paper eq. 6). The paper does
// not give β; a fixed one is either too sharp (all weight on one particle) or too flat as the
// divergences' scale changes with the subject and the voxel size. So β is chosen per frame
// such that the effective sample size is a fixed share ρ of the particles — Deutscher et al.'s
// survival rate for annealing layers — capped at β_max so a frame where every particle fits
// alike stays flat. The same rule serves the annealed baseline's layers.
#include <span>
#include <vector>

#include "core/random.h"

namespace pirouette::tracking {

// 1 / Σ w² for normalised weights.
double effectiveSampleSize(std::span<const double> weights);

// Normalised weights exp(−β·(D − min D)) with β found by bisection so the effective sample
// size is `survival` × the count (or with β = max_beta when even that leaves more). Returns β.
double temperedWeights(std::span<const float> divergences, double survival, double max_beta, std::vector<double>& weights);

// Systematic resampling: `count` indices, index i drawn ⌊count·wᵢ⌋ or ⌈count·wᵢ⌉ times, in
// increasing order. Weights need not be normalised.
std::vector<int> systematicResample(std::span<const double> weights, int count, Rng& rng);

}  // namespace pirouette::tracking
