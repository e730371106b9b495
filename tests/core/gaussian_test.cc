#include "core/gaussian.h"

#include <cmath>
#include <vector>

#include <Eigen/LU>

#include <gtest/gtest.h>

#include "core/error.h"
#include "support/test_seed.h"

namespace pirouette {
namespace {

struct Estimate {
  double mean = 0.0;
  double standard_error = 0.0;
};

// Mean of value(draw()) over n draws, with its standard error.
template <typename Draw, typename Value>
Estimate monteCarlo(int n, Draw draw, Value value) {
  double sum = 0.0, sum_sq = 0.0;
  for (int i = 0; i < n; ++i) {
    const double v = value(draw());
    sum += v;
    sum_sq += v * v;
  }
  const double mean = sum / n;
  return {mean, std::sqrt((sum_sq / n - mean * mean) / n)};
}

// Monte-Carlo D_KL(f‖g) = E_f[ln f(x) − ln g(x)] from `n` samples of f: independent of the
// closed form (it uses only sampling and log-densities).
Estimate monteCarloKl(const Gaussian3& f, const Gaussian3& g, int n, Rng& rng) {
  return monteCarlo(n, [&] { return sample(f, rng); },
                    [&](const Eigen::Vector3d& x) { return logDensity(f, x) - logDensity(g, x); });
}

Gaussian3 randomGaussian(Rng& rng) {
  return {Eigen::Vector3d(rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2)),
          randomCovariance(rng, 0.03, 0.15)};
}

TEST(GaussianKl, ClosedFormMatchesMonteCarloInBothDirections) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  for (int trial = 0; trial < 8; ++trial) {
    const Gaussian3 f = randomGaussian(rng);
    const Gaussian3 g = randomGaussian(rng);
    const Estimate fg = monteCarloKl(f, g, 200000, rng);
    const Estimate gf = monteCarloKl(g, f, 200000, rng);
    // 5 standard errors: a false failure has probability ~6e-7 per comparison.
    EXPECT_NEAR(klDivergence(f, g), fg.mean, 5 * fg.standard_error + 1e-9) << "trial " << trial;
    EXPECT_NEAR(klDivergence(g, f), gf.mean, 5 * gf.standard_error + 1e-9) << "trial " << trial;
  }
}

TEST(GaussianKl, IsAsymmetricSoTheDirectionMatters) {
  // A narrow f inside a wide g: D_KL(f‖g) and D_KL(g‖f) differ by far more than rounding.
  const Gaussian3 narrow{Eigen::Vector3d::Zero(), 0.01 * Eigen::Matrix3d::Identity()};
  const Gaussian3 wide{Eigen::Vector3d::Zero(), 1.0 * Eigen::Matrix3d::Identity()};
  // Closed forms by hand: ½(ln(1/0.01³) − 3 + 3·0.01) and ½(ln(0.01³) − 3 + 3/0.01).
  EXPECT_NEAR(klDivergence(narrow, wide), 0.5 * (3 * std::log(100.0) - 3 + 0.03), 1e-12);
  EXPECT_NEAR(klDivergence(wide, narrow), 0.5 * (-3 * std::log(100.0) - 3 + 300.0), 1e-10);
}

TEST(GaussianKl, IsZeroForIdenticalAndNonNegativeOtherwise) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  for (int trial = 0; trial < 2000; ++trial) {
    const Gaussian3 f = randomGaussian(rng);
    const Gaussian3 g = randomGaussian(rng);
    EXPECT_NEAR(klDivergence(f, f), 0.0, 1e-10);
    EXPECT_GE(klDivergence(f, g), -1e-12);
  }
}

TEST(MatchedMixtureKl, ApproximatesTheTrueMixtureKlWhenBlobsAreSeparated) {
  // Paper eq. 5–6 rely on non-overlapping components; with blobs 1 m apart and σ ≤ 10 cm the
  // approximation error is far below the Monte-Carlo error of the true D_KL(F‖G).
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  std::vector<Blob> model, observed;
  const double alphas[] = {0.5, 0.3, 0.2}, betas[] = {0.4, 0.4, 0.2};
  for (int i = 0; i < 3; ++i) {
    const Eigen::Vector3d centre(1.0 * i, 0.0, 1.0);
    model.push_back({{centre, randomCovariance(rng, 0.03, 0.1)}, alphas[i]});
    observed.push_back({{centre + Eigen::Vector3d(0.02, -0.01, 0.03), randomCovariance(rng, 0.03, 0.1)}, betas[i]});
  }
  // Sample F: pick a component by weight, then sample it.
  const Estimate truth = monteCarlo(
      200000,
      [&] {
        const double u = rng.uniform();
        const int i = u < alphas[0] ? 0 : (u < alphas[0] + alphas[1] ? 1 : 2);
        return sample(model[i].shape, rng);
      },
      [&](const Eigen::Vector3d& x) { return logDensity(model, x) - logDensity(observed, x); });
  EXPECT_NEAR(matchedMixtureKl(model, observed), truth.mean, 5 * truth.standard_error);
}

TEST(MatchedMixtureKl, ReducesToTheWeightsWhenShapesAgreeAndSkipsZeroWeights) {
  const Gaussian3 shape{Eigen::Vector3d(0, 0, 1), 0.01 * Eigen::Matrix3d::Identity()};
  const std::vector<Blob> model = {{shape, 0.7}, {shape, 0.3}, {shape, 0.0}};
  const std::vector<Blob> observed = {{shape, 0.5}, {shape, 0.25}, {shape, 0.25}};
  EXPECT_NEAR(matchedMixtureKl(model, observed), 0.7 * std::log(0.7 / 0.5) + 0.3 * std::log(0.3 / 0.25), 1e-12);
}

TEST(GaussianWhitening, RejectsCovariancesThatAreNotSpd) {
  Eigen::Matrix3d negative = Eigen::Matrix3d::Identity();
  negative(2, 2) = -1.0;
  Eigen::Matrix3d asymmetric = Eigen::Matrix3d::Identity();
  asymmetric(0, 1) = 0.5;
  Eigen::Matrix3d not_finite = Eigen::Matrix3d::Identity();
  not_finite(1, 1) = NAN;
  for (const Eigen::Matrix3d& cov : {negative, asymmetric, not_finite, Eigen::Matrix3d::Zero().eval()}) {
    EXPECT_FALSE(isSymmetricPositiveDefinite(cov));
    EXPECT_THROW(whiten({Eigen::Vector3d::Zero(), cov}), Error);
  }
}

TEST(GaussianWhitening, WhitensAndTakesTheLogDeterminant) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const Gaussian3 g = randomGaussian(rng);
  const WhitenedGaussian3 p = whiten(g);
  EXPECT_TRUE((p.whitening * g.cov * p.whitening.transpose()).isApprox(Eigen::Matrix3d::Identity(), 1e-9));
  EXPECT_TRUE(p.whitening.isLowerTriangular());
  EXPECT_NEAR(p.log_det_cov, std::log(g.cov.determinant()), 1e-9);
}

}  // namespace
}  // namespace pirouette
