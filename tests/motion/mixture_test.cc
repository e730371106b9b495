#include "motion/mixture.h"

#include <algorithm>

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <gtest/gtest.h>

#include "core/random.h"
#include "support/test_seed.h"

namespace pirouette::motion {
namespace {

struct Truth {
  std::vector<double> weights;
  std::vector<Eigen::VectorXd> means;
  std::vector<Eigen::MatrixXd> covs;
};

Eigen::MatrixXd sample(const Truth& truth, int n, Rng& rng) {
  const int d = static_cast<int>(truth.means[0].size());
  Eigen::MatrixXd data(n, d);
  for (int i = 0; i < n; ++i) {
    double u = rng.uniform();
    std::size_t m = 0;
    while (m + 1 < truth.weights.size() && u > truth.weights[m]) u -= truth.weights[m++];
    const Eigen::MatrixXd l = truth.covs[m].llt().matrixL();
    Eigen::VectorXd z(d);
    for (int k = 0; k < d; ++k) z[k] = rng.normal();
    data.row(i) = (truth.means[m] + l * z).transpose();
  }
  return data;
}

// k components with means at least `separation` apart and standard deviations ≤ ~1.3.
Truth randomTruth(Rng& rng, int k, int d, double separation) {
  Truth truth;
  for (int m = 0; m < k; ++m) {
    truth.weights.push_back(1.0 / k);
    Eigen::VectorXd mean(d);
    bool clear = false;
    while (!clear) {
      for (int j = 0; j < d; ++j) mean[j] = rng.uniform(-2, 2) * separation;
      clear = std::all_of(truth.means.begin(), truth.means.end(), [&](const auto& other) { return (other - mean).norm() >= separation; });
    }
    truth.means.push_back(mean);
    Eigen::MatrixXd a(d, d);
    for (int r = 0; r < d; ++r)
      for (int c = 0; c < d; ++c) a(r, c) = rng.normal() * 0.3;
    truth.covs.push_back(a * a.transpose() + 0.3 * Eigen::MatrixXd::Identity(d, d));
  }
  return truth;
}

// The covariance floor fitFigueiredoJain adds (MixtureOptions::regularization × the data's
// mean variance), to be taken off before comparing covariances.
double covarianceFloor(const Eigen::MatrixXd& data) {
  const Eigen::RowVectorXd mean = data.colwise().mean();
  return MixtureOptions{}.regularization * (data.rowwise() - mean).array().square().mean();
}

// Matches every true component to the nearest learned one.
void expectRecovered(const Truth& truth, const Mixture& mixture, double floor, double mean_tolerance,
                     double weight_tolerance) {
  ASSERT_EQ(mixture.components.size(), truth.means.size());
  for (std::size_t m = 0; m < truth.means.size(); ++m) {
    const auto nearest = std::min_element(mixture.components.begin(), mixture.components.end(), [&](const auto& a, const auto& b) {
      return (a.mean - truth.means[m]).norm() < (b.mean - truth.means[m]).norm();
    });
    EXPECT_LT((nearest->mean - truth.means[m]).norm(), mean_tolerance) << "component " << m;
    EXPECT_NEAR(nearest->weight, truth.weights[m], weight_tolerance) << "component " << m;
    const Eigen::MatrixXd cov = nearest->cov - floor * Eigen::MatrixXd::Identity(nearest->cov.rows(), nearest->cov.cols());
    EXPECT_LT((cov - truth.covs[m]).norm() / truth.covs[m].norm(), 0.2) << "component " << m;
  }
}

TEST(FigueiredoJain, RecoversTheNumberAndParametersOfAKnownMixture) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  for (const auto& [k, d] : {std::pair{3, 2}, std::pair{4, 5}, std::pair{6, 3}}) {
    const Truth truth = randomTruth(rng, k, d, 8.0);
    const Eigen::MatrixXd data = sample(truth, 800 * k, rng);
    MixtureOptions options;
    options.max_components = 20;
    options.seed = seed;
    const Mixture mixture = fitFigueiredoJain(data, options);
    SCOPED_TRACE(::testing::Message() << "k=" << k << " d=" << d);
    // With 800 samples a component, means are known to ~σ/√800 per axis.
    expectRecovered(truth, mixture, covarianceFloor(data), 0.25, 0.04);
  }
}

TEST(FigueiredoJain, DiagonalCovariancesRecoverAnAxisAlignedMixture) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  Truth truth = randomTruth(rng, 4, 6, 8.0);
  for (auto& cov : truth.covs) cov = Eigen::MatrixXd(cov.diagonal().asDiagonal());
  MixtureOptions options;
  options.max_components = 16;
  options.covariance = CovarianceModel::kDiagonal;
  const Eigen::MatrixXd data = sample(truth, 3000, rng);
  const Mixture mixture = fitFigueiredoJain(data, options);
  expectRecovered(truth, mixture, covarianceFloor(data), 0.25, 0.04);
}

// Stopping the count-down a few counts past the best keeps the best: the same mixture as the
// whole descent to k_min on data whose message length has one minimum.
TEST(FigueiredoJain, PatienceStopsPastTheBestAndKeepsIt) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const Truth truth = randomTruth(rng, 5, 3, 8.0);
  const Eigen::MatrixXd data = sample(truth, 4000, rng);
  MixtureOptions options;
  options.max_components = 20;
  options.seed = seed;
  int counted_down_full = 0, counted_down_patient = 0;
  options.progress = [&](int, double) { ++counted_down_full; };
  const Mixture full = fitFigueiredoJain(data, options);
  options.patience = 3;
  options.progress = [&](int, double) { ++counted_down_patient; };
  const Mixture patient = fitFigueiredoJain(data, options);
  EXPECT_EQ(patient.components.size(), full.components.size());
  EXPECT_DOUBLE_EQ(patient.message_length, full.message_length);
  EXPECT_LT(counted_down_patient, counted_down_full);
}

TEST(FigueiredoJain, OverlappingComponentsAreMergedNotSplit) {
  // Two components one σ apart are, at this sample size, better described as one by MML.
  Rng rng(3);
  Truth truth;
  truth.weights = {0.5, 0.5};
  truth.means = {Eigen::VectorXd::Zero(2), Eigen::VectorXd::Constant(2, 0.5)};
  truth.covs = {Eigen::MatrixXd::Identity(2, 2), Eigen::MatrixXd::Identity(2, 2)};
  MixtureOptions options;
  options.max_components = 10;
  EXPECT_EQ(fitFigueiredoJain(sample(truth, 500, rng), options).components.size(), 1u);
}

TEST(FigueiredoJain, SurvivesDegenerateData) {
  MixtureOptions options;
  options.max_components = 8;
  // Duplicates: three points repeated.
  Eigen::MatrixXd duplicates(300, 3);
  for (int i = 0; i < 300; ++i) duplicates.row(i) = Eigen::RowVector3d(i % 3, 2 * (i % 3), 0.5);
  const Mixture a = fitFigueiredoJain(duplicates, options);
  EXPECT_GE(a.components.size(), 1u);
  EXPECT_TRUE(std::isfinite(a.message_length));
  // A constant dimension next to real spread.
  Rng rng(5);
  Eigen::MatrixXd constant(400, 4);
  for (int i = 0; i < 400; ++i) constant.row(i) << rng.normal(), rng.normal(), 7.0, rng.normal();
  const Mixture b = fitFigueiredoJain(constant, options);
  EXPECT_EQ(b.components.size(), 1u);
  EXPECT_NEAR(b.components[0].mean[2], 7.0, 1e-12);
  // Fewer samples than dimensions.
  Eigen::MatrixXd few(5, 10);
  for (int i = 0; i < few.size(); ++i) few.data()[i] = rng.normal();
  const Mixture c = fitFigueiredoJain(few, options);
  ASSERT_EQ(c.components.size(), 1u);
  EXPECT_TRUE(c.components[0].mean.isApprox(few.colwise().mean().transpose()));
}

TEST(FigueiredoJain, IsDeterministicForASeed) {
  Rng rng(11);
  const Eigen::MatrixXd data = sample(randomTruth(rng, 3, 3, 8.0), 1500, rng);
  MixtureOptions options;
  options.max_components = 12;
  options.seed = 99;
  const Mixture a = fitFigueiredoJain(data, options), b = fitFigueiredoJain(data, options);
  ASSERT_EQ(a.components.size(), b.components.size());
  EXPECT_EQ(a.message_length, b.message_length);
}

TEST(FigueiredoJain, LabelsAreTheComponentOfHighestPosterior) {
  Rng rng(13);
  const Eigen::MatrixXd data = sample(randomTruth(rng, 3, 2, 8.0), 900, rng);
  MixtureOptions options;
  options.max_components = 6;
  const Mixture mixture = fitFigueiredoJain(data, options);
  const auto labels = mixture.labels(data);
  // Independently: w_m N(x; μ_m, Σ_m) with an explicit inverse and determinant.
  for (Eigen::Index i = 0; i < data.rows(); i += 7) {
    int best = -1;
    double best_value = -INFINITY;
    for (std::size_t m = 0; m < mixture.components.size(); ++m) {
      const auto& c = mixture.components[m];
      const Eigen::VectorXd diff = data.row(i).transpose() - c.mean;
      const double value = std::log(c.weight) - 0.5 * std::log(c.cov.determinant()) - 0.5 * diff.dot(c.cov.inverse() * diff);
      if (value > best_value) {
        best_value = value;
        best = static_cast<int>(m);
      }
    }
    EXPECT_EQ(labels[i], best) << "sample " << i;
  }
}

}  // namespace
}  // namespace pirouette::motion
