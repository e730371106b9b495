#include "tracking/propagation.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include <Eigen/Cholesky>

#include <fmt/format.h>

#include "core/error.h"
#include "core/sampling.h"

namespace pirouette::tracking {
Propagator::Propagator(const motion::MotionModel& model, const body::BodyModel& body, PropagationOptions options)
    : model_(model), options_(options), joints_(static_cast<int>(body.dofs().size())) {
  if (model.dimension() != 2 * joints_) throw Error("the motion model was learned for another body model");
  if (model.clusters.empty()) throw Error("the motion model has no clusters");
  checkOptions(options_);
  if (model.dimension() > kMaxFeature) throw Error(fmt::format("the motion model's features have {} entries; at most {}", model.dimension(), kMaxFeature));
  lower_ = body.lowerBounds().tail(joints_);
  upper_ = body.upperBounds().tail(joints_);
  for (const motion::Cluster& c : model.clusters) {
    const Eigen::LLT<Eigen::MatrixXd> factor(c.cov);
    if (factor.info() != Eigen::Success) throw Error("a cluster covariance is not positive definite");
    const Eigen::MatrixXd l = factor.matrixL();
    whitening_.push_back(l.triangularView<Eigen::Lower>().solve(Eigen::MatrixXd::Identity(l.rows(), l.cols())));
    log_norm_.push_back(-l.diagonal().array().log().sum() - 0.5 * c.mean.size() * std::log(2 * M_PI));
    const int n = joints_;
    const Eigen::LLT<Eigen::MatrixXd> angles(c.cov.topLeftCorner(n, n));
    const Eigen::MatrixXd gain = angles.solve(c.cov.bottomLeftCorner(n, n).transpose()).transpose();
    const Eigen::MatrixXd conditional = c.cov.bottomRightCorner(n, n) - gain * c.cov.bottomLeftCorner(n, n).transpose();
    velocity_gain_.push_back(gain);
    velocity_factor_.push_back(Eigen::LLT<Eigen::MatrixXd>(0.5 * (conditional + conditional.transpose())).matrixL());
  }
}

void Propagator::checkOptions(const PropagationOptions& options) {
  // boundedLogWeight's bound needs the density's exponent ≥ 0 (NaN fails too).
  if (!(options.density_exponent >= 0)) throw Error(fmt::format("the density exponent must be ≥ 0, not {}", options.density_exponent));
  if (!(options.velocity_pull >= 0 && options.velocity_pull <= 1))
    throw Error(fmt::format("the velocity pull must be in [0, 1], not {}", options.velocity_pull));
}

double Propagator::boundedLogWeight(int cluster, const Eigen::VectorXd& feature, double log_prior, double floor) const {
  const Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxFeature, 1> diff = feature - model_.clusters[cluster].mean;
  const RowMajorMatrix& whitening = whitening_[cluster];
  const double exponent = options_.density_exponent;
  const double top = exponent * log_norm_[cluster] + log_prior;
  const int size = static_cast<int>(diff.size());
  double half_distance = 0;  // ½|z|² of the rows so far: z's rows i use diff's first i + 1 entries
  for (int row = 0; row < size; row += kWeightRowBlock) {
    const int rows = std::min(kWeightRowBlock, size - row);
    half_distance += 0.5 * (whitening.block(row, 0, rows, row + rows) * diff.head(row + rows)).squaredNorm();
    if (top - exponent * half_distance < floor) return -INFINITY;
  }
  return top - exponent * half_distance;
}

double Propagator::transitionPrior(int state, int cluster, int next) const {
  const double stay = model_.clusters[cluster].stay;
  if (next == cluster) return stay;
  const double leave = std::max(1.0 - model_.vlmm.probability(state, cluster), 1e-12);
  return (1.0 - stay) * model_.vlmm.probability(state, next) / leave;
}

Propagator::Velocity Propagator::expectedVelocity(int cluster, const Eigen::Ref<const Eigen::VectorXd>& angles) const {
  const Eigen::VectorXd& mean = model_.clusters[cluster].mean;
  return mean.tail(joints_) + velocity_gain_[cluster] * (angles - mean.head(joints_));
}

void Propagator::clampAngles(Eigen::VectorXd& feature) const {
  feature.head(joints_) = feature.head(joints_).cwiseMax(lower_).cwiseMin(upper_);
}

void Propagator::propagate(Particle& particle, Rng& rng) const {
  const int k_count = static_cast<int>(model_.clusters.size());
  std::array<double, 64> log_weights_storage;
  std::array<int, 64> candidates;
  // The clusters the automaton allows, the current one always, at most 64 (no allocation).
  double largest = 0;  // of the ways out
  for (int k = 0; k < k_count; ++k)
    if (k != particle.cluster) largest = std::max(largest, transitionPrior(particle.state, particle.cluster, k));
  const auto logPrior = [](double prior) { return std::log(std::max(prior, 1e-300)); };
  // The current cluster is weighed first: its weight is the floor the others are bounded by.
  const double own = boundedLogWeight(particle.cluster, particle.feature,
                                      logPrior(transitionPrior(particle.state, particle.cluster, particle.cluster)), -INFINITY);
  double best = own;
  int n = 0;
  for (int k = 0; k < k_count; ++k) {
    const double prior = transitionPrior(particle.state, particle.cluster, k);
    if (k != particle.cluster && (prior < options_.min_transition * largest || n >= 63)) continue;
    candidates[n] = k;
    if (k == particle.cluster) {
      log_weights_storage[n++] = own;
      continue;
    }
    const double w = boundedLogWeight(k, particle.feature, logPrior(prior), best - kNegligibleLogWeight);
    best = std::max(best, w);
    log_weights_storage[n++] = w;
  }
  const int next = candidates[drawFromLogWeights(std::span<const double>(log_weights_storage.data(), n), rng)];
  if (next == particle.cluster) {
    const Eigen::VectorXd noise = model_.clusters[next].sqrt_cov * standardNormal(model_.dimension(), rng);
    auto angles = particle.feature.head(joints_);
    auto velocities = particle.feature.tail(joints_);
    if (options_.velocity_pull > 0) velocities += options_.velocity_pull * (expectedVelocity(next, angles) - velocities);
    velocities += options_.attenuation * noise.tail(joints_);
    angles += velocities + options_.attenuation * noise.head(joints_);
  } else if (options_.redraw_pose_on_switch) {
    particle.feature = model_.clusters[next].mean + model_.clusters[next].sqrt_cov * standardNormal(model_.dimension(), rng);
    particle.state = model_.vlmm.next(particle.state, next);
    particle.cluster = next;
  } else {
    auto angles = particle.feature.head(joints_);
    auto velocities = particle.feature.tail(joints_);
    velocities = expectedVelocity(next, angles) + velocity_factor_[next] * standardNormal(joints_, rng);
    const Eigen::VectorXd noise = model_.clusters[next].sqrt_cov * standardNormal(model_.dimension(), rng);
    angles += velocities + options_.attenuation * noise.head(joints_);
    particle.state = model_.vlmm.next(particle.state, next);
    particle.cluster = next;
  }
  clampAngles(particle.feature);
  const double p = options_.position_noise, r = options_.rotation_noise;
  const Global half_width = (Global() << p, p, p, r, r / 4, r / 4).finished();
  for (int i = 0; i < 6; ++i) particle.global[i] += rng.uniform(-half_width[i], half_width[i]);
}

Particle Propagator::sample(int cluster, const Global& global, Rng& rng) const {
  Particle particle;
  particle.global = global;
  particle.cluster = cluster;
  particle.state = model_.vlmm.next(model_.vlmm.startState(), cluster);
  particle.feature = model_.clusters[cluster].mean + model_.clusters[cluster].sqrt_cov * standardNormal(model_.dimension(), rng);
  clampAngles(particle.feature);
  return particle;
}

Particle Propagator::sampleAt(int cluster, const Eigen::VectorXd& pose, Rng& rng) const {
  Particle particle;
  particle.global = pose.head<6>();
  particle.cluster = cluster;
  particle.state = model_.vlmm.next(model_.vlmm.startState(), cluster);
  particle.feature = model_.clusters[cluster].mean;
  particle.feature.head(joints_) = pose.tail(joints_);
  particle.feature += options_.attenuation * model_.clusters[cluster].sqrt_cov * standardNormal(model_.dimension(), rng);
  clampAngles(particle.feature);
  return particle;
}

Eigen::VectorXd Propagator::pose(const Particle& particle) const {
  Eigen::VectorXd pose(6 + joints_);
  pose.head<6>() = particle.global;
  pose.tail(joints_) = particle.feature.head(joints_);
  return pose;
}

Eigen::VectorXd Propagator::clusterPose(int cluster, const Global& global) const {
  Eigen::VectorXd pose(6 + joints_);
  pose.head<6>() = global;
  pose.tail(joints_) = model_.clusters[cluster].mean.head(joints_).cwiseMax(lower_).cwiseMin(upper_);
  return pose;
}

std::vector<int> Propagator::predictedClusters(int state, int cluster, int count) const {
  std::vector<int> order(model_.clusters.size());
  std::iota(order.begin(), order.end(), 0);
  order.erase(order.begin() + cluster);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    return model_.vlmm.probability(state, a) > model_.vlmm.probability(state, b);
  });
  order.resize(std::min<std::size_t>(order.size(), std::max(count, 0)));
  return order;
}

std::vector<int> recoveryClusters(const std::vector<double>& scores, int particles, double uniform_share, Rng& rng) {
  if (scores.empty()) throw Error("recovery needs at least one cluster");
  std::vector<int> clusters(particles);
  for (int& k : clusters) {
    k = rng.uniform() < uniform_share ? std::min<int>(scores.size() - 1, static_cast<int>(rng.uniform() * scores.size()))
                                      : drawFromLogWeights(scores, rng);
  }
  return clusters;
}

}  // namespace pirouette::tracking
