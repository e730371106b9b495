#pragma once
// Particle propagation with the behaviour model (paper §4).
//
// A particle is a pose split the way the model sees it: the six global parameters (root
// position and yaw/pitch/roll) and the feature vector X = (x, ẋ) of the joint angles; plus
// its VLMM state q and its cluster k. Per frame:
//   - eq. 2: P(k'|X, q) ∝ N(X; μ_k', Σ_k')·P(k'|q) over the clusters the automaton allows from
//     q — the current one with its stay probability, the others with (1 − stay)·γ(q,k')/(1 −
//     γ(q,k)) (motion_model.h explains the run-collapsed VLMM); "allows" = P(k'|q) at least
//     `min_transition` of the likeliest way out, so a particle weighs a handful, not all;
//   - same cluster: eq. 3, ẋ += λ·dẋ, x += ẋ + λ·dx with (dx, dẋ) = √Σ_k·N(0, I);
//   - new cluster: q advanced by τ(q, k'); the velocities drawn from N(ẋ; μ_k', Σ_k' | x), the
//     new cluster's velocities given the particle's angles, and the angles stepped by them
//     (the paper re-samples the whole of X from N(μ_k', Σ_k'): redraw_pose_on_switch);
//   - the six global parameters: uniform noise of the given half-widths;
//   - joint angles clamped into the body model's bounds.
#include <array>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"
#include "core/random.h"
#include "motion/motion_model.h"

namespace pirouette::tracking {

using Global = Eigen::Matrix<double, 6, 1>;  // root x, y, z, yaw, pitch, roll

struct Particle {
  Global global = Global::Zero();
  Eigen::VectorXd feature;  // X = (x, ẋ)
  int state = 0;            // VLMM state q
  int cluster = 0;          // k
};

struct PropagationOptions {
  double attenuation = 0.1;        // λ of eq. 3
  double position_noise = 0.04;    // m, half-width of the uniform root-position noise
  double rotation_noise = 0.08;    // rad, for yaw; pitch and roll get a quarter of it
  double min_transition = 0.02;    // P(k'|q) ≥ this × the likeliest other, for k' to be weighed
  // The exponent on N(X; μ_k', Σ_k') in eq. 2. At 1 (the paper) the density ratio between
  // clusters in 38-D is e^±hundreds, so a particle never leaves its cluster unless X already
  // sits on the boundary and the VLMM's prediction has no say; a small exponent lets the
  // prior choose among the clusters near X.
  double density_exponent = 1.0;
  // A cluster change re-draws X from the new cluster whole (the paper), or keeps the angles
  // and draws the velocities from the new cluster given them (the default): measured on CMU
  // 60_12, a redrawn pose throws away the tracked one — the error rose from ~90 to ~250 mm on
  // the frame after each recovery.
  bool redraw_pose_on_switch = false;
};

class Propagator {
 public:
  Propagator(const motion::MotionModel& model, const body::BodyModel& body, PropagationOptions options = {});

  void propagate(Particle& particle, Rng& rng) const;

  // A particle in cluster k (X drawn from it), q = the state after k from the start state,
  // the given global parameters.
  Particle sample(int cluster, const Global& global, Rng& rng) const;
  // A particle in cluster k at the given pose: its angles moved as by one step of eq. 3 in k,
  // its velocities k's mean plus that step's noise; q as for sample().
  Particle sampleAt(int cluster, const Eigen::VectorXd& pose, Rng& rng) const;
  // The full pose vector (body_model.h) of a particle.
  Eigen::VectorXd pose(const Particle& particle) const;
  // The pose at a cluster's centre.
  Eigen::VectorXd clusterPose(int cluster, const Global& global) const;

  // The `count` clusters the VLMM predicts most likely next from (state, cluster) by eq. 2's
  // prior P(k'|q), the current one excluded: where blob EM starts its extra hypotheses (§5.3).
  std::vector<int> predictedClusters(int state, int cluster, int count) const;
  // P(k'|q) for a particle in cluster k: stay or leave as motion_model.h describes.
  double transitionPrior(int state, int cluster, int next) const;

  const motion::MotionModel& model() const { return model_; }
  const PropagationOptions& options() const { return options_; }
  void setOptions(const PropagationOptions& options) {
    checkOptions(options);
    options_ = options;
  }

 private:
  void clampAngles(Eigen::VectorXd& feature) const;
  static void checkOptions(const PropagationOptions& options);  // throws Error for options it cannot use
  // Eq. 2's log weight of `cluster`, exponent · ln N(X; μ_k, Σ_k) + ln P(k|q), or −∞ once it is
  // known to lie below `floor`: ½|z|² only grows as z = L⁻¹(X − μ)'s rows are added, so the
  // rows go in blocks and the bound is checked after each. A weight kNegligibleLogWeight below
  // the best one is < 2⁻⁵⁷ of the draw's total (≥ 1), so the draw is the one the full weights
  // give but for rounding in the last bits. Measured: the tracker's
  // propagate stage on CMU 60_12 (seed 1, 150 frames) 5.65–5.69 → 4.53–4.54 ms a frame, with
  // joints3d.csv identical (blocks of 4 rows: 5.84–5.93; 16: 4.66); BM_Propagate 10.4–10.6 →
  // 9.97 ms (its random covariances keep more clusters near the best).
  double boundedLogWeight(int cluster, const Eigen::VectorXd& feature, double log_prior, double floor) const;
  static constexpr double kNegligibleLogWeight = 40;
  static constexpr int kWeightRowBlock = 8;
  static constexpr int kMaxFeature = 128;

  const motion::MotionModel& model_;
  PropagationOptions options_;
  int joints_ = 0;
  Eigen::VectorXd lower_, upper_;
  // Per cluster, L⁻¹ of Σ = L Lᵀ (lower triangular): the Mahalanobis distance of eq. 2's
  // densities as a product rather than a triangular solve, whose rows wait on each other
  // (BM_Propagate, 1000 particles weighing ~30 clusters each, as the tracker's do; alternated
  // runs, medians: 17.0–18.4 → 12.8–17.0 ms. Weighing all 45 in one stacked matrix product
  // per batch was no faster: 15.3–15.8 against 14.5–16.2). Row-major, for boundedLogWeight's
  // blocks of rows.
  using RowMajorMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  std::vector<RowMajorMatrix> whitening_;
  // Per cluster, ẋ | x ~ N(μ_ẋ + A (x − μ_x), L Lᵀ): A and L.
  std::vector<Eigen::MatrixXd> velocity_gain_, velocity_factor_;
  std::vector<double> log_norm_;
};

// The clusters a recovery spreads `particles` over (§5.3): a share `uniform_share` uniformly
// over all clusters, the rest ∝ exp(score) — the biased first transition toward the clusters
// whose blob fits scored best (scores: log-likelihoods, any offset).
std::vector<int> recoveryClusters(const std::vector<double>& scores, int particles, double uniform_share, Rng& rng);

}  // namespace pirouette::tracking
