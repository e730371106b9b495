#include "tracking/propagation.h"

#include <cmath>
#include <numeric>

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/Geometry>
#include <Eigen/LU>
#include <gtest/gtest.h>

#include "body/body_model.h"
#include "core/error.h"
#include "support/test_seed.h"
#include "tracking/resample.h"

namespace pirouette::tracking {
namespace {

// A hand-made model over the built-in body: `means.size()` clusters with covariance σ²·I, a
// VLMM learned from `sequence`.
motion::MotionModel handModel(const std::vector<Eigen::VectorXd>& means, double sd, double stay,
                              const std::vector<int>& sequence) {
  const body::BodyModel& body = body::BodyModel::builtin();
  motion::MotionModel model;
  for (const auto& dof : body.dofs()) model.dof_names.push_back(body.segments()[dof.segment].name + "." + dof.name);
  const int d = model.dimension();
  for (const Eigen::VectorXd& mean : means) {
    motion::Cluster c;
    c.weight = 1.0 / means.size();
    c.stay = stay;
    c.mean = mean;
    c.cov = Eigen::MatrixXd::Identity(d, d) * sd * sd;
    c.sqrt_cov = Eigen::MatrixXd::Identity(d, d) * sd;
    model.clusters.push_back(c);
  }
  motion::VlmmOptions options;
  options.max_memory = 1;
  model.vlmm = motion::Vlmm::learn({sequence}, static_cast<int>(means.size()), options);
  return model;
}

Eigen::VectorXd midRange(const body::BodyModel& body) {
  const int j = static_cast<int>(body.dofs().size());
  Eigen::VectorXd x(2 * j);
  x.head(j) = 0.5 * (body.lowerBounds().tail(j) + body.upperBounds().tail(j));
  x.tail(j).setZero();
  return x;
}

// χ² of the clusters 20 000 propagations from `from` land in against probabilities ∝ `expected`.
double transitionChiSquare(const Propagator& propagator, const Particle& from, const std::vector<double>& expected,
                           std::uint64_t seed) {
  const double total = std::accumulate(expected.begin(), expected.end(), 0.0);
  Rng rng(seed);
  constexpr int kDraws = 20000;
  std::vector<int> counts(expected.size());
  for (int n = 0; n < kDraws; ++n) {
    Particle p = from;
    propagator.propagate(p, rng);
    ++counts[p.cluster];
  }
  double chi2 = 0;
  for (std::size_t k = 0; k < expected.size(); ++k) {
    const double e = kDraws * expected[k] / total;
    chi2 += (counts[k] - e) * (counts[k] - e) / e;
  }
  return chi2;
}

TEST(Propagation, OneClusterWithoutNoiseIsConstantVelocity) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const int j = static_cast<int>(body.dofs().size());
  motion::MotionModel model = handModel({midRange(body)}, 0.1, 1.0, {0, 0, 0, 0});
  model.clusters[0].sqrt_cov.setZero();  // no noise from eq. 3
  PropagationOptions options;
  options.position_noise = options.rotation_noise = 0;
  options.velocity_pull = 0;  // eq. 3 as published
  const Propagator propagator(model, body, options);
  Particle particle;
  particle.feature = midRange(body);
  particle.feature.tail(j) = Eigen::VectorXd::LinSpaced(j, -0.004, 0.004);
  particle.global << 1, 2, 0.9, 0.3, 0, 0;
  const Particle start = particle;
  Rng rng(1);
  constexpr int kFrames = 20;
  for (int t = 0; t < kFrames; ++t) propagator.propagate(particle, rng);
  EXPECT_LT((particle.feature.head(j) - (start.feature.head(j) + kFrames * start.feature.tail(j))).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(particle.feature.tail(j), start.feature.tail(j));
  EXPECT_EQ(particle.global, start.global);
  EXPECT_EQ(particle.cluster, 0);
}

// The velocity pull β: inside a cluster ẋ moves the share β toward E[ẋ | x], here the closed
// form of a correlated pair (x₀, ẋ₀), E[ẋ₀ | x₀] = μ_ẋ₀ + ρ·(σ_ẋ/σ_x)·(x₀ − μ_x₀); the other
// velocities' conditional means are their cluster means.
TEST(Propagation, TheVelocityPullMovesVelocitiesTowardTheClustersAtTheAngles) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const int j = static_cast<int>(body.dofs().size());
  const double sd = 0.1, rho = 0.6, velocity_sd = 0.02;
  Eigen::VectorXd mean = midRange(body);
  mean.tail(j).setConstant(0.002);
  motion::MotionModel model = handModel({mean}, sd, 1.0, {0, 0, 0, 0});
  motion::Cluster& cluster = model.clusters[0];
  cluster.cov.bottomRightCorner(j, j) *= (velocity_sd / sd) * (velocity_sd / sd);
  cluster.cov(0, j) = cluster.cov(j, 0) = rho * sd * velocity_sd;
  cluster.sqrt_cov.setZero();  // no noise from eq. 3: the pull alone
  Particle start;
  start.feature = mean;
  start.feature[0] += 0.15;
  start.feature.tail(j) = Eigen::VectorXd::LinSpaced(j, -0.004, 0.004);
  Eigen::VectorXd expected_velocity = mean.tail(j);
  expected_velocity[0] += rho * (velocity_sd / sd) * 0.15;
  for (const double pull : {0.0, 0.5, 1.0}) {
    PropagationOptions options;
    options.position_noise = options.rotation_noise = 0;
    options.velocity_pull = pull;
    const Propagator propagator(model, body, options);
    Particle particle = start;
    Rng rng(1);
    propagator.propagate(particle, rng);
    const Eigen::VectorXd velocity = start.feature.tail(j) + pull * (expected_velocity - start.feature.tail(j));
    EXPECT_LT((particle.feature.tail(j) - velocity).cwiseAbs().maxCoeff(), 1e-12) << "pull " << pull;
    EXPECT_LT((particle.feature.head(j) - (start.feature.head(j) + velocity)).cwiseAbs().maxCoeff(), 1e-12) << "pull " << pull;
  }
  PropagationOptions out_of_range;
  out_of_range.velocity_pull = 1.5;
  EXPECT_THROW(Propagator(model, body, out_of_range), Error);
}

TEST(Propagation, AnglesStayInsideTheJointBounds) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const int j = static_cast<int>(body.dofs().size());
  const motion::MotionModel model = handModel({midRange(body)}, 2.0, 0.9, {0, 0, 0});
  const Propagator propagator(model, body);
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  Particle particle = propagator.sample(0, Global::Zero(), rng);
  for (int t = 0; t < 200; ++t) {
    propagator.propagate(particle, rng);
    ASSERT_TRUE((particle.feature.head(j).array() >= body.lowerBounds().tail(j).array()).all());
    ASSERT_TRUE((particle.feature.head(j).array() <= body.upperBounds().tail(j).array()).all());
  }
}

// Eq. 2: from a fixed particle, the next cluster is drawn ∝ N(X; μ_k, Σ_k)·P(k|q). The
// expected probabilities are computed here from the closed form of an isotropic Gaussian.
TEST(Propagation, TransitionsFollowEquationTwo) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const Eigen::VectorXd centre = midRange(body);
  const double sd = 0.4;
  std::vector<Eigen::VectorXd> means = {centre, centre, centre};
  means[1][0] += 0.3;
  means[2][1] -= 0.5;
  const motion::MotionModel model = handModel(means, sd, 0.6, {0, 1, 0, 2, 1, 2, 0, 1, 2, 1, 0, 2, 0, 1});
  PropagationOptions options;
  options.min_transition = 0;  // weigh every cluster
  const Propagator propagator(model, body, options);
  Particle from;
  from.feature = centre;
  from.feature[0] += 0.1;
  from.cluster = 0;
  from.state = model.vlmm.next(model.vlmm.startState(), 0);
  std::vector<double> expected(3);
  for (int k = 0; k < 3; ++k) {
    const double prior = k == 0 ? 0.6 : 0.4 * model.vlmm.probability(from.state, k) / (1 - model.vlmm.probability(from.state, 0));
    expected[k] = std::exp(-0.5 * (from.feature - means[k]).squaredNorm() / (sd * sd)) * prior;
  }
  PIROUETTE_FRESH_SEED(seed);
  EXPECT_LT(transitionChiSquare(propagator, from, expected, seed), 18.4)
      << "χ² with 2 degrees of freedom; 18.4 is its 99.99 % quantile";
}

// Eq. 2 with full covariances of different shapes and sizes: the density's whitening, its
// normalisation and its ½ all show in the draws. The expected probabilities come from the
// covariance's inverse and determinant, not from the Cholesky factor the propagator uses.
TEST(Propagation, TransitionsWeighFullCovariances) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const Eigen::VectorXd centre = midRange(body);
  motion::MotionModel model = handModel({centre, centre, centre}, 0.3, 0.2, {0, 1, 0, 2, 1, 2, 0, 1, 2, 1, 0, 2, 0, 1});
  // Chosen so the Mahalanobis distances differ (0.4 to 11) while each cluster keeps ≥ 18 % of
  // the draws (61, 21, 18 %): with the density's ½ slipped to 0.45 the draws gave χ² ≈ 1500.
  const double angles[] = {-1.2, 0.0, -0.4}, long_sd[] = {0.54, 0.14, 0.11}, short_sd[] = {0.57, 0.08, 0.08};
  for (int k = 0; k < 3; ++k) {
    const Eigen::Matrix2d rotation = Eigen::Rotation2Dd(angles[k]).toRotationMatrix();
    model.clusters[k].cov.topLeftCorner<2, 2>() =
        rotation * Eigen::Vector2d(long_sd[k] * long_sd[k], short_sd[k] * short_sd[k]).asDiagonal() * rotation.transpose();
    model.clusters[k].sqrt_cov = Eigen::LLT<Eigen::MatrixXd>(model.clusters[k].cov).matrixL();
  }
  PropagationOptions options;
  options.min_transition = 0;
  const Propagator propagator(model, body, options);
  // From the first cluster and from the last: the others are weighed before and after the
  // particle's own (whose weight bounds theirs, propagation.h).
  for (const int own : {0, 2}) {
    SCOPED_TRACE(::testing::Message() << "from cluster " << own);
    Particle from;
    from.feature = centre;
    from.feature.head<2>() += Eigen::Vector2d(0.3, -0.2);
    from.cluster = own;
    from.state = model.vlmm.next(model.vlmm.startState(), own);
    std::vector<double> expected(3);
    for (int k = 0; k < 3; ++k) {
      const Eigen::MatrixXd& cov = model.clusters[k].cov;
      const Eigen::VectorXd d = from.feature - centre;
      const double prior = k == own ? 0.2 : 0.8 * model.vlmm.probability(from.state, k) / (1 - model.vlmm.probability(from.state, own));
      expected[k] = std::exp(-0.5 * d.dot(cov.inverse() * d)) / std::sqrt(cov.determinant()) * prior;
    }
    const double total = std::accumulate(expected.begin(), expected.end(), 0.0);
    for (const double e : expected) ASSERT_GT(e / total, 0.05) << "every cluster drawn often enough to test";
    PIROUETTE_FRESH_SEED(seed);
    EXPECT_LT(transitionChiSquare(propagator, from, expected, seed), 18.4)
        << "χ² with 2 degrees of freedom; 18.4 is its 99.99 % quantile";
  }
}

// Eq. 2 with one dense covariance over all 38 entries, the clusters' offsets in the last rows of
// the whitening (so every block of boundedLogWeight's rows counts), one cluster 5 nats under the
// best (~0.5 % of the draws: a bound that skipped it would show) and one 72 nats under (which
// must never be drawn). Expected odds from the covariance's inverse.
TEST(Propagation, TransitionsWeighDenseCovariancesAndSkipOnlyTheNegligible) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const body::BodyModel& body = body::BodyModel::builtin();
  const Eigen::VectorXd x = midRange(body);
  const int d = static_cast<int>(x.size());
  Eigen::MatrixXd a(d, d);
  for (int i = 0; i < a.size(); ++i) a.data()[i] = rng.normal(0, 0.05);
  const Eigen::MatrixXd cov = a * a.transpose() + Eigen::MatrixXd::Identity(d, d) * 1e-3;
  const Eigen::MatrixXd l = Eigen::LLT<Eigen::MatrixXd>(cov).matrixL();
  // Whitened offsets u_k: the cluster's mean is x − L·u_k, so |L⁻¹(x − μ_k)|² = |u_k|².
  const std::vector<std::pair<int, double>> offsets = {{35, 0.5}, {30, 1.0}, {37, 0.8}, {33, 3.2}, {36, 12.0}};
  std::vector<Eigen::VectorXd> means;
  for (const auto& [entry, size] : offsets) means.push_back(x - l.col(entry) * size);
  motion::MotionModel model = handModel(means, 1.0, 0.3, {0, 1, 2, 3, 4, 2, 0, 3, 1, 4, 2, 1, 0, 2, 4, 3});
  for (motion::Cluster& c : model.clusters) c.cov = cov, c.sqrt_cov = l;
  PropagationOptions options;
  options.min_transition = 0;
  const Propagator propagator(model, body, options);
  Particle from;
  from.feature = x;
  from.cluster = 2;  // weighed after two clusters and before two
  from.state = model.vlmm.next(model.vlmm.startState(), 2);
  const Eigen::MatrixXd precision = cov.inverse();
  std::vector<double> expected(means.size());
  for (std::size_t k = 0; k < means.size(); ++k) {
    const Eigen::VectorXd diff = x - means[k];
    const double prior = k == 2 ? 0.3 : 0.7 * model.vlmm.probability(from.state, static_cast<int>(k)) / (1 - model.vlmm.probability(from.state, 2));
    expected[k] = std::exp(-0.5 * diff.dot(precision * diff)) * prior;
  }
  const double total = std::accumulate(expected.begin(), expected.end(), 0.0);
  ASSERT_GT(expected[3] / total, 0.002) << "the unlikely cluster is drawn often enough to miss it";
  ASSERT_LT(expected[4] / total, 1e-25) << "the distant cluster is negligible";
  EXPECT_LT(transitionChiSquare(propagator, from, expected, seed), 23.5)
      << "χ² with 4 degrees of freedom (the distant cluster adds ~0 unless drawn); 23.5 is its 99.99 % quantile";
}

// A cluster change keeps the particle's angles and draws its velocities from the new cluster
// given them: with ẋ₀ correlated ρ with x₀ in the new cluster, E[ẋ₀] = μ_ẋ₀ + ρ (x₀ − μ_x₀) and
// Var[ẋ₀] = σ²(1 − ρ²); the paper's rule (redraw_pose_on_switch) redraws the angles too.
TEST(Propagation, AClusterChangeDrawsVelocitiesGivenTheAngles) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const int j = static_cast<int>(body.dofs().size());
  const Eigen::VectorXd centre = midRange(body);
  const double sd = 0.1, rho = 0.8;
  Eigen::VectorXd next_mean = centre;
  next_mean[j] = 0.05;  // ẋ₀
  motion::MotionModel model = handModel({centre, next_mean}, sd, 0.0, {0, 1, 0, 1, 0, 1, 0, 1});
  motion::Cluster& next = model.clusters[1];
  next.cov(0, j) = next.cov(j, 0) = rho * sd * sd;
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eigen(next.cov);
  next.sqrt_cov = eigen.eigenvectors() * eigen.eigenvalues().cwiseSqrt().asDiagonal() * eigen.eigenvectors().transpose();
  Particle from;
  from.feature = centre;
  from.feature[0] += 0.2;
  from.cluster = 0;
  from.state = model.vlmm.next(model.vlmm.startState(), 0);
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  constexpr int kDraws = 4000;
  for (const bool redraw : {false, true}) {
    PropagationOptions options;
    options.redraw_pose_on_switch = redraw;
    const Propagator propagator(model, body, options);
    double sum = 0, squares = 0, angle_shift = 0;
    for (int n = 0; n < kDraws; ++n) {
      Particle p = from;
      propagator.propagate(p, rng);
      ASSERT_EQ(p.cluster, 1);
      sum += p.feature[j], squares += p.feature[j] * p.feature[j];
      angle_shift += p.feature[0] - from.feature[0];
    }
    const double mean = sum / kDraws, variance = squares / kDraws - mean * mean;
    if (redraw) {
      EXPECT_NEAR(mean, 0.05, 5 * sd / std::sqrt(kDraws));
      EXPECT_NEAR(angle_shift / kDraws, -0.2, 5 * sd / std::sqrt(kDraws));  // x₀ redrawn around the centre
    } else {
      const double conditional_sd = sd * std::sqrt(1 - rho * rho);
      EXPECT_NEAR(mean, 0.05 + rho * 0.2, 5 * conditional_sd / std::sqrt(kDraws));
      EXPECT_NEAR(variance, conditional_sd * conditional_sd, 0.15 * conditional_sd * conditional_sd);
      // x₀ moved by one step of its velocity, not redrawn around the new centre.
      EXPECT_NEAR(angle_shift / kDraws, 0.05 + rho * 0.2, 5 * sd / std::sqrt(kDraws));
    }
  }
}

TEST(Propagation, PredictedClustersAreTheMostLikelyNext) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const Eigen::VectorXd c = midRange(body);
  const motion::MotionModel model = handModel({c, c, c, c}, 0.3, 0.5, {0, 1, 0, 1, 0, 1, 0, 2, 0, 1, 3, 0, 1});
  const Propagator propagator(model, body);
  const int after0 = model.vlmm.next(model.vlmm.startState(), 0);
  const std::vector<int> next = propagator.predictedClusters(after0, 0, 2);
  ASSERT_EQ(next.size(), 2u);
  EXPECT_EQ(next[0], 1);  // 0 is followed by 1 four times out of five
}

TEST(Resampling, SystematicCountsAreFloorOrCeilOfTheExpected) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  std::vector<double> weights(50);
  for (double& w : weights) w = rng.uniform() * rng.uniform();
  const double total = std::accumulate(weights.begin(), weights.end(), 0.0);
  constexpr int kCount = 1000;
  std::vector<double> mean_counts(weights.size());
  constexpr int kRuns = 400;
  for (int run = 0; run < kRuns; ++run) {
    std::vector<int> counts(weights.size());
    for (const int i : systematicResample(weights, kCount, rng)) ++counts[i];
    for (std::size_t i = 0; i < weights.size(); ++i) {
      const double expected = kCount * weights[i] / total;
      ASSERT_GE(counts[i], std::floor(expected) - 1e-9) << i;
      ASSERT_LE(counts[i], std::ceil(expected) + 1e-9) << i;
      mean_counts[i] += counts[i] / double(kRuns);
    }
  }
  // Unbiased: the average count over runs is the expected count.
  for (std::size_t i = 0; i < weights.size(); ++i) EXPECT_NEAR(mean_counts[i], kCount * weights[i] / total, 0.1) << i;
}

TEST(Resampling, TemperedWeightsKeepTheSurvivalShare) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  std::vector<float> divergences(1000);
  for (float& d : divergences) d = static_cast<float>(5 + 3 * rng.uniform());
  std::vector<double> weights;
  const double beta = temperedWeights(divergences, 0.1, 1e4, weights);
  EXPECT_GT(beta, 0);
  EXPECT_NEAR(effectiveSampleSize(weights), 100, 1);
  EXPECT_NEAR(std::accumulate(weights.begin(), weights.end(), 0.0), 1.0, 1e-12);
  // Where even β_max leaves many particles alive, β_max is used.
  std::vector<float> flat(100, 2.0f);
  EXPECT_EQ(temperedWeights(flat, 0.1, 50, weights), 50);
  EXPECT_NEAR(effectiveSampleSize(weights), 100, 1e-9);
}

TEST(Recovery, SpreadsOverAllClustersWithABiasTowardTheBest) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const std::vector<double> scores = {0, -5, -5, -5, -5};
  const std::vector<int> picks = recoveryClusters(scores, 10000, 0.2, rng);
  std::vector<int> counts(scores.size());
  for (const int k : picks) ++counts[k];
  // Cluster 0: the biased share (≈ 0.8·0.97) plus its uniform share (0.2/5); each other ≈ 0.04 + 0.8·0.0067.
  EXPECT_NEAR(counts[0] / 10000.0, 0.8 / (1 + 4 * std::exp(-5.0)) + 0.04, 0.02);
  for (int k = 1; k < 5; ++k) EXPECT_GT(counts[k], 250) << k;
}

}  // namespace
}  // namespace pirouette::tracking
