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
//   - same cluster: eq. 3, ẋ += λ·dẋ, x += ẋ + λ·dx with (dx, dẋ) = √Σ_k·N(0, I) — with ẋ
//     first moved the share β (velocity_pull, ours; 0: the paper) toward E[ẋ | x] in cluster k;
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
  // β: inside a cluster, the velocities move this share of the way toward the cluster's mean
  // velocity at the particle's angles, E[ẋ | x] = μ_ẋ + Σ_ẋx Σ_xx⁻¹ (x − μ_x) — the local linear
  // vector field the cluster's Gaussian holds — before eq. 3's noise. 0: eq. 3 as published,
  // where a particle keeps its velocity until the noise or a cluster change alters it. Measured
  // (the refined tracker, 150 frames, seeds 1–6, average max-joint mm; 0 → 0.5): CMU 60_12 150.6
  // → 144.3, 135_04 119.3 → 104.0 (every seed 100–106 mm, against 105–141), 94_13 69.5 → 70.0,
  // the test phrase 57.6 → 57.7, the whole phrase (seeds 1–3) 63.2 → 64.0. Seeds 1–3 at 0.3, 0.7,
  // 1: 60_12 141.4, 131.6, 136.5 (0.5: 138.7); 135_04 109.9, 105.5, 122.8 (102.9); but 0.7 lost
  // the kick at seed 4 (390 mm) and the whole phrase gave 65.9. With λ 0.2, pulls 0.3 and 0.5
  // gave 60_12 138.7 and 139.2, 135_04 115.0 and 108.5. Giving the particles moved onto the
  // estimate its change since the last frame as their velocities instead was worse (60_12 169.8,
  // 135_04 206.7). With the hull's ghosts in the refinement (pose_refiner.h), seeds 1–3, 60_12 /
  // 94_13 / 135_04 / the test phrase: 0.3 gave 125.4 / 49.2 / 160.8 (seed 3 lost the kick, 313
  // mm) / 49.8, 0.7 140.8 / 49.8 / 77.8 / 49.4, against 124.4 / 49.5 / 76.4 / 49.0 at 0.5.
  double velocity_pull = 0.5;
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
  // E[ẋ | x] in `cluster`: its Gaussian's mean velocity at the given angles (on the stack: it is
  // taken for every particle every frame).
  using Velocity = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxFeature / 2, 1>;
  Velocity expectedVelocity(int cluster, const Eigen::Ref<const Eigen::VectorXd>& angles) const;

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
