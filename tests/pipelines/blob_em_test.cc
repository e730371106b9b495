// The blob_em pass: the CPU reference against independent truth (a known generating mixture,
// EM's monotone likelihood, ghost voxels), degenerate and bad inputs on both backends, and
// Vulkan against the CPU reference on fresh random inputs (validation layer on).
#include "pipelines/blob_em/blob_em.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "core/error.h"
#include "pipelines/blob_em/blob_em_cpu.h"
#include "pipelines/blob_em/blob_em_vulkan.h"
#include "support/parity.h"
#include "support/run_cli.h"
#include "support/test_seed.h"
#include "tracking/blob_observer.h"

namespace pirouette::blob_em {
namespace {

struct Voxel {
  Eigen::Vector3d position, colour;
};

struct Problem {
  std::vector<ColourBlob> truth;
  std::vector<Voxel> voxels;
  std::vector<std::vector<ColourBlob>> hypotheses;
};

Eigen::Vector3d gaussianVector(Rng& rng) { return {rng.normal(), rng.normal(), rng.normal()}; }

void normaliseWeights(std::vector<ColourBlob>& blobs, double total) {
  double sum = 0.0;
  for (const ColourBlob& blob : blobs) sum += blob.weight;
  for (ColourBlob& blob : blobs) blob.weight *= total / sum;
}

// `count` voxels drawn from the mixture (weights summing to 1 over the blobs given).
void drawVoxels(Problem& problem, Rng& rng, uint32_t count) {
  std::vector<double> cumulative;
  double sum = 0.0;
  for (const ColourBlob& blob : problem.truth) cumulative.push_back(sum += blob.weight);
  for (uint32_t i = 0; i < count; ++i) {
    const double u = rng.uniform(0.0, sum);
    const auto j = std::min<std::size_t>(std::upper_bound(cumulative.begin(), cumulative.end(), u) - cumulative.begin(),
                                         problem.truth.size() - 1);
    const ColourBlob& blob = problem.truth[j];
    problem.voxels.push_back({sample(blob.shape, rng), sample({blob.colour_mean, blob.colour_cov}, rng)});
  }
}

// Voxels uniform in `box` (lo, hi corners) with uniform colours: the hull's ghosts. Returns ln u.
double addGhosts(Problem& problem, Rng& rng, uint32_t count, const Eigen::Vector3d& lo, const Eigen::Vector3d& hi) {
  for (uint32_t i = 0; i < count; ++i) {
    const Eigen::Vector3d t(rng.uniform(), rng.uniform(), rng.uniform());
    problem.voxels.push_back({lo + t.cwiseProduct(hi - lo), Eigen::Vector3d(rng.uniform(), rng.uniform(), rng.uniform())});
  }
  return -std::log((hi - lo).prod());
}

// `blobs` well-separated blobs (means 0.5 m apart along a line, σ 2–6 cm), distinct colours.
std::vector<ColourBlob> separatedMixture(Rng& rng, uint32_t blobs) {
  std::vector<ColourBlob> mixture(blobs);
  for (uint32_t j = 0; j < blobs; ++j) {
    ColourBlob& blob = mixture[j];
    blob.shape.mean = {0.5 * j, rng.uniform(-0.1, 0.1), rng.uniform(0.5, 1.5)};
    blob.shape.cov = randomCovariance(rng, 0.02, 0.06);
    blob.colour_mean = {rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8)};
    blob.colour_cov = randomCovariance(rng, 0.02, 0.05);
    blob.weight = rng.uniform(0.5, 1.5);
  }
  normaliseWeights(mixture, 1.0);
  return mixture;
}

// The truth with means moved by σ_move, round shapes and colours, equal weights summing to
// `total`: a start EM has to work from.
std::vector<ColourBlob> perturbed(const std::vector<ColourBlob>& truth, Rng& rng, double move, double total) {
  std::vector<ColourBlob> start = truth;
  for (ColourBlob& blob : start) {
    blob.shape.mean += gaussianVector(rng) * move;
    blob.shape.cov = Eigen::Matrix3d::Identity() * 0.05 * 0.05;
    blob.colour_mean += gaussianVector(rng) * 0.03;
    blob.colour_cov = Eigen::Matrix3d::Identity() * 0.06 * 0.06;
    blob.weight = 1.0;
  }
  normaliseWeights(start, total);
  return start;
}

void load(BlobFitter& fitter, const Problem& problem) {
  const auto voxels = static_cast<uint32_t>(problem.voxels.size());
  fitter.resize(voxels, static_cast<uint32_t>(problem.hypotheses.size()), static_cast<uint32_t>(problem.hypotheses[0].size()));
  fitter.setVoxelCount(voxels);
  for (uint32_t i = 0; i < voxels; ++i) fitter.voxels()[i] = packVoxel(problem.voxels[i].position, problem.voxels[i].colour);
  for (uint32_t h = 0; h < problem.hypotheses.size(); ++h) {
    for (uint32_t j = 0; j < problem.hypotheses[h].size(); ++j) fitter.initialBlob(h, j) = packBlob(problem.hypotheses[h][j]);
  }
}

// Σ_i ln Σ_j π_j N N of the generating mixture: what a good fit must at least reach.
double truthLogLikelihood(const Problem& problem) {
  double total = 0.0;
  for (const Voxel& voxel : problem.voxels) {
    double sum = 0.0;
    for (const ColourBlob& blob : problem.truth) {
      sum += blob.weight * std::exp(logDensity(blob.shape, voxel.position) + logDensity({blob.colour_mean, blob.colour_cov}, voxel.colour));
    }
    total += std::log(sum);
  }
  return total;
}

bool allFinite(const HypothesisFit& fit) {
  if (!std::isfinite(fit.log_likelihood) || !std::isfinite(fit.log_likelihood_per_voxel)) return false;
  return std::all_of(fit.blobs.begin(), fit.blobs.end(), [](const ColourBlob& b) {
    return std::isfinite(b.weight) && std::isfinite(b.count) && b.shape.mean.allFinite() && b.shape.cov.allFinite() &&
           b.colour_mean.allFinite() && b.colour_cov.allFinite() && b.cross_cov.allFinite();
  });
}

// Sampling error bounds of a fitted blob against the blob that generated its `n` voxels:
// standard errors of the mean, the covariance (E‖S − Σ‖²_F = ((tr Σ)² + ‖Σ‖²_F)/n for Gaussian
// data) and the cross-covariance of independent space and colour, times `sigmas`. The fit's
// floors are part of the model, so the truth gets them too.
void expectRecovered(const ColourBlob& fit, const ColourBlob& truth, double n, const FitOptions& options, double sigmas) {
  const double shape_floor = options.voxel_size * options.voxel_size / 12.0;
  const double colour_floor = options.colour_floor * options.colour_floor;
  const auto cov_error = [&](const Eigen::Matrix3d& cov) {
    return sigmas * std::sqrt((cov.trace() * cov.trace() + cov.squaredNorm()) / n);
  };
  EXPECT_LT((fit.shape.mean - truth.shape.mean).norm(), sigmas * std::sqrt(truth.shape.cov.trace() / n));
  EXPECT_LT((fit.colour_mean - truth.colour_mean).norm(), sigmas * std::sqrt(truth.colour_cov.trace() / n));
  EXPECT_LT((fit.shape.cov - truth.shape.cov - shape_floor * Eigen::Matrix3d::Identity()).norm(), cov_error(truth.shape.cov));
  EXPECT_LT((fit.colour_cov - truth.colour_cov - colour_floor * Eigen::Matrix3d::Identity()).norm(), cov_error(truth.colour_cov));
  EXPECT_LT(fit.cross_cov.norm(), sigmas * std::sqrt(truth.shape.cov.trace() * truth.colour_cov.trace() / n));
}

void expectErrorMentioning(const std::function<void()>& action, const std::string& text) {
  try {
    action();
    ADD_FAILURE() << "no Error thrown; expected one mentioning '" << text << "'";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << e.what();
  }
}

TEST(BlobEmCpu, RecoversAKnownMixtureFromPerturbedStarts) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  Problem problem;
  problem.truth = separatedMixture(rng, 6);
  drawVoxels(problem, rng, 30000);
  for (int h = 0; h < 3; ++h) problem.hypotheses.push_back(perturbed(problem.truth, rng, 0.03, 1.0));
  BlobFitterCpu fitter;
  load(fitter, problem);
  FitOptions options;
  options.iterations = 30;
  options.voxel_size = 0.005;
  options.colour_floor = 0.005;
  const BlobFitResult& result = fitter.run(options);
  // The ML fit of the truth's family reaches at least the truth's own likelihood, less what
  // the small floors cost.
  const double truth_per_voxel = truthLogLikelihood(problem) / problem.voxels.size();
  for (const HypothesisFit& fit : result.hypotheses) {
    EXPECT_GT(fit.log_likelihood_per_voxel, truth_per_voxel - 1e-3);
    for (std::size_t j = 0; j < problem.truth.size(); ++j) {
      SCOPED_TRACE("blob " + std::to_string(j));
      const ColourBlob& truth = problem.truth[j];
      const double n = truth.weight * problem.voxels.size();
      // 6 standard errors: over a hundred comparisons per run may not fail by chance.
      EXPECT_NEAR(fit.blobs[j].count, n, 6 * std::sqrt(n));
      EXPECT_NEAR(fit.blobs[j].weight, truth.weight, 6 * std::sqrt(truth.weight / problem.voxels.size()));
      expectRecovered(fit.blobs[j], truth, n, options, 6);
    }
  }
}

// Independent truth for the weights: a voxel of weight k is k copies of it, in every statistic
// and in L.
TEST(BlobEmCpu, AVoxelOfWeightKFitsAsKCopiesOfIt) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  Problem weighted;
  weighted.truth = separatedMixture(rng, 4);
  drawVoxels(weighted, rng, 2000);
  for (int h = 0; h < 2; ++h) weighted.hypotheses.push_back(perturbed(weighted.truth, rng, 0.03, 1.0));
  Problem copies = weighted;
  copies.voxels.clear();
  std::vector<int> counts;
  for (const Voxel& voxel : weighted.voxels) {
    counts.push_back(1 + static_cast<int>(rng.uniform(0.0, 4.0)));
    for (int k = 0; k < counts.back(); ++k) copies.voxels.push_back(voxel);
  }
  BlobFitterCpu with_weights, with_copies;
  load(with_weights, weighted);
  for (std::size_t i = 0; i < counts.size(); ++i) with_weights.voxels()[i].position.w = static_cast<float>(counts[i]);
  load(with_copies, copies);
  const FitOptions options;
  const BlobFitResult& expected = with_copies.run(options);
  const BlobFitResult& actual = with_weights.run(options);
  for (std::size_t h = 0; h < expected.hypotheses.size(); ++h) {
    const HypothesisFit &e = expected.hypotheses[h], &a = actual.hypotheses[h];
    EXPECT_NEAR(a.log_likelihood, e.log_likelihood, 1e-9 * std::abs(e.log_likelihood));
    EXPECT_NEAR(a.log_likelihood_per_voxel, e.log_likelihood_per_voxel, 1e-9 * std::abs(e.log_likelihood_per_voxel));
    for (std::size_t j = 0; j < e.blobs.size(); ++j) {
      EXPECT_NEAR(a.blobs[j].count, e.blobs[j].count, 1e-9 * e.blobs[j].count);
      EXPECT_LT((a.blobs[j].shape.mean - e.blobs[j].shape.mean).norm(), 1e-12);
      EXPECT_LT((a.blobs[j].shape.cov - e.blobs[j].shape.cov).norm(), 1e-12);
      EXPECT_LT((a.blobs[j].colour_cov - e.blobs[j].colour_cov).norm(), 1e-12);
      EXPECT_LT((a.blobs[j].cross_cov - e.blobs[j].cross_cov).norm(), 1e-12);
    }
  }
}

TEST(BlobEmCpu, LikelihoodNeverDecreasesOverIterations) {
  // Exact EM never lowers L; the floors make the M-step slightly other than the maximiser (a
  // fit already at the optimum moves off it by the floor), so they are made negligible here.
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  BlobFitterCpu fitter;
  fitter.resize(4000, 3, 12);
  fillSyntheticProblem(fitter, rng, 4000, 0.15);
  FitOptions options;
  options.voxel_size = 1e-4;
  options.colour_floor = 1e-4;
  std::vector<std::vector<double>> history(3);
  for (uint32_t iterations = 0; iterations <= 12; ++iterations) {
    options.iterations = iterations;
    const BlobFitResult& result = fitter.run(options);
    for (uint32_t h = 0; h < 3; ++h) history[h].push_back(result.hypotheses[h].log_likelihood);
  }
  for (uint32_t h = 0; h < 3; ++h) {
    for (std::size_t i = 1; i < history[h].size(); ++i) {
      EXPECT_GE(history[h][i], history[h][i - 1] - 1e-9 * std::abs(history[h][i - 1])) << "hypothesis " << h << " iteration " << i;
    }
    EXPECT_GT(history[h].back(), history[h].front()) << "hypothesis " << h;
  }
}

TEST(BlobEmCpu, OutlierComponentAbsorbsGhostVoxels) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  Problem problem;
  problem.truth = separatedMixture(rng, 5);
  const uint32_t body = 20000, ghosts = 2000;
  drawVoxels(problem, rng, body);
  const double log_u = addGhosts(problem, rng, ghosts, {-1.0, -1.5, 0.0}, {3.0, 1.5, 2.5});
  FitOptions options;
  options.iterations = 30;
  options.outlier_weight = double{ghosts} / (body + ghosts);
  options.outlier_log_density = log_u;
  problem.hypotheses = {perturbed(problem.truth, rng, 0.03, 1.0 - options.outlier_weight)};
  BlobFitterCpu fitter;
  load(fitter, problem);
  const HypothesisFit with_outlier = fitter.run(options).hypotheses[0];

  double blob_voxels = 0.0;
  for (std::size_t j = 0; j < problem.truth.size(); ++j) {
    SCOPED_TRACE("blob " + std::to_string(j));
    const double n = problem.truth[j].weight * body;
    blob_voxels += with_outlier.blobs[j].count;
    // The ghosts inside a blob's support are few but add to its spread: 8 standard errors.
    expectRecovered(with_outlier.blobs[j], problem.truth[j], n, options, 8);
  }
  // The blobs' support is ~0.5 % of the box: nearly every ghost goes to the outlier term.
  EXPECT_NEAR(blob_voxels, body, 0.01 * body);

  // Without the outlier term the ghosts have to go to the blobs, which swell.
  problem.hypotheses = {perturbed(problem.truth, rng, 0.03, 1.0)};
  load(fitter, problem);
  options.outlier_weight = 0.0;
  const HypothesisFit without = fitter.run(options).hypotheses[0];
  double swelling_with = 0.0, swelling_without = 0.0;
  for (std::size_t j = 0; j < problem.truth.size(); ++j) {
    const double truth = problem.truth[j].shape.cov.trace();
    swelling_with = std::max(swelling_with, with_outlier.blobs[j].shape.cov.trace() / truth);
    swelling_without = std::max(swelling_without, without.blobs[j].shape.cov.trace() / truth);
  }
  EXPECT_LT(swelling_with, 1.2);
  EXPECT_GT(swelling_without, 2.0);
}

// Degenerate inputs, on both backends.
void expectBlobKeptAsItWas(const ColourBlob& fit, const ColourBlob& initial) {
  EXPECT_EQ(fit.weight, initial.weight);
  EXPECT_EQ(fit.shape.mean, initial.shape.mean);
  EXPECT_EQ(fit.shape.cov, initial.shape.cov);
  EXPECT_EQ(fit.colour_mean, initial.colour_mean);
  EXPECT_EQ(fit.colour_cov, initial.colour_cov);
  EXPECT_EQ(fit.cross_cov, initial.cross_cov);
}

void expectDegenerateInputsHandled(BlobFitter& fitter) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  Problem problem;
  problem.truth = separatedMixture(rng, 4);
  drawVoxels(problem, rng, 3000);
  problem.hypotheses = {perturbed(problem.truth, rng, 0.02, 1.0)};
  problem.hypotheses[0][3].shape.mean += Eigen::Vector3d(20.0, 0.0, 0.0);  // no voxel near it
  load(fitter, problem);
  const FitOptions options;
  {
    SCOPED_TRACE("a blob without voxels");
    const HypothesisFit& fit = fitter.run(options).hypotheses[0];
    ASSERT_TRUE(allFinite(fit));
    const ColourBlob initial = unpackBlob(fitter.initialBlob(0, 3));
    expectBlobKeptAsItWas(fit.blobs[3], initial);
    EXPECT_LT(fit.blobs[3].count, options.min_count);
    double weights = 0.0;
    for (const ColourBlob& blob : fit.blobs) weights += blob.weight;
    EXPECT_NEAR(weights, 1.0, 1e-6);
  }
  {
    SCOPED_TRACE("no voxels");
    fitter.setVoxelCount(0);
    const BlobFitResult& result = fitter.run(options);
    ASSERT_TRUE(allFinite(result.hypotheses[0]));
    EXPECT_EQ(result.hypotheses[0].log_likelihood, 0.0);
    EXPECT_EQ(result.best, 0u);
    for (uint32_t j = 0; j < 4; ++j) expectBlobKeptAsItWas(result.hypotheses[0].blobs[j], unpackBlob(fitter.initialBlob(0, j)));
  }
  {
    SCOPED_TRACE("every voxel the same");
    const Eigen::Vector3d point = problem.truth[1].shape.mean, colour = problem.truth[1].colour_mean;
    fitter.setVoxelCount(500);
    for (EmVoxel& voxel : fitter.voxels().first(500)) voxel = packVoxel(point, colour);
    const HypothesisFit& fit = fitter.run(options).hypotheses[0];
    ASSERT_TRUE(allFinite(fit));
    const ColourBlob& blob = fit.blobs[1];  // the one they belong to
    EXPECT_NEAR(blob.count, 500.0, 1e-3);
    EXPECT_LT((blob.shape.mean - point).norm(), 1e-6);
    // Nothing but the floors is left of the covariances.
    const double shape_floor = options.voxel_size * options.voxel_size / 12.0;
    EXPECT_LT((blob.shape.cov - shape_floor * Eigen::Matrix3d::Identity()).norm(), 1e-3 * shape_floor);
    EXPECT_LT((blob.colour_cov - options.colour_floor * options.colour_floor * Eigen::Matrix3d::Identity()).norm(), 1e-6);
    for (const ColourBlob& b : fit.blobs) EXPECT_TRUE(isSymmetricPositiveDefinite(b.shape.cov) && isSymmetricPositiveDefinite(b.colour_cov));
  }
}

TEST(BlobEmCpu, DegenerateInputsGiveNoNaN) {
  BlobFitterCpu fitter;
  expectDegenerateInputsHandled(fitter);
}

using BlobEmVulkanTest = testing::VulkanTest;

TEST_F(BlobEmVulkanTest, DegenerateInputsGiveNoNaN) {
  BlobFitterVulkan fitter(sharedContext());
  expectDegenerateInputsHandled(fitter);
}

// Parity. The shaders run the reference's algorithm in float32: statistics centred at the previous
// means, summed per tile and then over tiles, Cholesky in float, responsibilities below e^-30
// dropped. EM pulls both towards the same fixed point, so the differences stay at float rounding
// instead of growing with the iterations. Measured over 150 fresh seeds of each size below
// (body-sized overlapping blobs, hypotheses up to 5 cm off, 5 iterations): worst differences
// weight 1.3e-7, count 1.9e-6 × max(1, count), mean 2.2e-7 (m and colour units), covariances
// 2.4e-8 (m², colour², m × colour), L 2.1e-7 relative. The tolerances leave about 10× margin.
struct ParityTolerance {
  double weight = 2e-6;
  double count = 2e-5;       // × max(1, count)
  double mean = 2e-6;        // m, and colour units
  double covariance = 2e-7;  // m², colour², m × colour
  double log_likelihood = 2e-6;  // × max(1, |L|)
};

void expectSameBlob(const ColourBlob& expected, const ColourBlob& actual, const ParityTolerance& tol) {
  EXPECT_NEAR(actual.weight, expected.weight, tol.weight);
  EXPECT_NEAR(actual.count, expected.count, tol.count * std::max(1.0, expected.count));
  EXPECT_LT((actual.shape.mean - expected.shape.mean).cwiseAbs().maxCoeff(), tol.mean);
  EXPECT_LT((actual.colour_mean - expected.colour_mean).cwiseAbs().maxCoeff(), tol.mean);
  EXPECT_LT((actual.shape.cov - expected.shape.cov).cwiseAbs().maxCoeff(), tol.covariance);
  EXPECT_LT((actual.colour_cov - expected.colour_cov).cwiseAbs().maxCoeff(), tol.covariance);
  EXPECT_LT((actual.cross_cov - expected.cross_cov).cwiseAbs().maxCoeff(), tol.covariance);
}

void expectSameFit(const BlobFitResult& expected, const BlobFitResult& actual, const ParityTolerance& tol) {
  for (std::size_t h = 0; h < expected.hypotheses.size(); ++h) {
    SCOPED_TRACE("hypothesis " + std::to_string(h));
    const HypothesisFit& e = expected.hypotheses[h];
    const HypothesisFit& a = actual.hypotheses[h];
    EXPECT_NEAR(a.log_likelihood, e.log_likelihood, tol.log_likelihood * std::max(1.0, std::abs(e.log_likelihood)));
    for (std::size_t j = 0; j < e.blobs.size(); ++j) {
      SCOPED_TRACE("blob " + std::to_string(j));
      expectSameBlob(e.blobs[j], a.blobs[j], tol);
    }
  }
  // The winner must agree unless the reference's best two are closer than the tolerance.
  const double best = expected.hypotheses[expected.best].log_likelihood;
  const double theirs = expected.hypotheses[actual.best].log_likelihood;
  if (best - theirs > 2 * tol.log_likelihood * std::abs(best)) {
    EXPECT_EQ(actual.best, expected.best);
  }
}

struct ParityCase {
  uint32_t voxels, hypotheses, blobs;
  bool ghosts;  // a tenth of the voxels scattered as ghosts, and the outlier term on
  bool weighted = false;  // voxel weights uniform in [0.5, 8], as a summary's are
};

// Body-sized blobs (fillSyntheticProblem's), hypotheses perturbed by up to 5 cm, and with
// `ghosts` a tenth of the voxels scattered through the capture volume.
class BlobEmParity : public testing::VulkanTest, public ::testing::WithParamInterface<ParityCase> {};

TEST_P(BlobEmParity, VulkanMatchesTheCpuReference) {
  const ParityCase c = GetParam();
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  BlobFitterCpu reference;
  reference.resize(c.voxels, c.hypotheses, c.blobs);
  fillSyntheticProblem(reference, rng, c.voxels);
  FitOptions options;
  if (c.ghosts) {
    const uint32_t ghosts = c.voxels / 10;
    for (EmVoxel& voxel : reference.voxels().first(ghosts)) {
      voxel = packVoxel({rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5), rng.uniform(0.0, 2.5)},
                        {rng.uniform(), rng.uniform(), rng.uniform()});
    }
    options.outlier_weight = 0.1;
    options.outlier_log_density = -std::log(3.0 * 3.0 * 2.5);
    for (EmBlob& blob : reference.initialBlobs()) {
      ColourBlob unpacked = unpackBlob(blob);
      unpacked.weight *= 1.0 - options.outlier_weight;
      blob = packBlob(unpacked);
    }
  }
  if (c.weighted) {
    for (EmVoxel& voxel : reference.voxels().first(c.voxels)) voxel.position.w = static_cast<float>(rng.uniform(0.5, 8.0));
  }
  const BlobFitResult& expected = reference.run(options);
  BlobFitterVulkan vulkan(sharedContext());
  copyInputs(reference, vulkan);
  const BlobFitResult actual = vulkan.run(options);
  expectSameFit(expected, actual, ParityTolerance{});
  for (const HypothesisFit& fit : actual.hypotheses) {
    EXPECT_TRUE(allFinite(fit));
    for (const ColourBlob& b : fit.blobs) EXPECT_TRUE(isSymmetricPositiveDefinite(b.shape.cov) && isSymmetricPositiveDefinite(b.colour_cov));
  }
  // Same inputs, same device: the same bits (no atomics in the sums).
  const BlobFitResult& again = vulkan.run(options);
  for (std::size_t h = 0; h < actual.hypotheses.size(); ++h) {
    EXPECT_EQ(again.hypotheses[h].log_likelihood, actual.hypotheses[h].log_likelihood);
    EXPECT_EQ(again.hypotheses[h].blobs.back().shape.cov, actual.hypotheses[h].blobs.back().shape.cov);
  }
  // No iterations: the initial blobs, scored.
  options.iterations = 0;
  const BlobFitResult& unfitted = reference.run(options);
  expectSameFit(unfitted, vulkan.run(options), ParityTolerance{});
}

INSTANTIATE_TEST_SUITE_P(BlobEmSizes, BlobEmParity,
                         ::testing::Values(ParityCase{1, 1, 1, false}, ParityCase{100, 2, 3, false}, ParityCase{257, 3, 7, true},
                                           ParityCase{5000, 4, 24, false}, ParityCase{12000, 4, 30, true},
                                           ParityCase{3000, 2, 64, false}, ParityCase{2500, 4, 17, true, true},
                                           // A search's batch: lavapipe's loop limiter cut the statistics of
                                           // every start after the ~50th when one workgroup ran them all.
                                           ParityCase{3000, 360, 18, true}),
                         [](const auto& info) {
                           const ParityCase& c = info.param;
                           return "N" + std::to_string(c.voxels) + "_H" + std::to_string(c.hypotheses) + "_B" +
                                  std::to_string(c.blobs) + (c.ghosts ? "_ghosts" : "") + (c.weighted ? "_weighted" : "");
                         });

// A fit of every start for one iteration, then of some of them from where they were left (what
// the tracker does each frame and in searches), ends where those starts' whole fits end: on both
// backends, up to rounding the blobs to float at the seam, and the two backends agree on it.
class BlobEmContinuation : public testing::VulkanTest {};

TEST_F(BlobEmContinuation, OneIterationOfAllThenSomeStartsAreTheirWholeFits) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  constexpr uint32_t kHypotheses = 4, kChosen = 2;
  BlobFitterCpu cpu;
  cpu.resize(3000, kHypotheses, 17);
  fillSyntheticProblem(cpu, rng, 3000);
  BlobFitterVulkan vulkan(sharedContext());
  copyInputs(cpu, vulkan);
  const std::vector<EmBlob> initial(cpu.initialBlobs().begin(), cpu.initialBlobs().end());
  std::vector<BlobFitResult> continued;
  for (BlobFitter* fitter : {static_cast<BlobFitter*>(&cpu), static_cast<BlobFitter*>(&vulkan)}) {
    SCOPED_TRACE(fitter->name());
    std::copy(initial.begin(), initial.end(), fitter->initialBlobs().begin());
    FitOptions options;
    const BlobFitResult whole = fitter->run(options);  // a copy: the next runs reuse the result
    std::copy(initial.begin(), initial.end(), fitter->initialBlobs().begin());
    options.iterations = 1;
    EXPECT_EQ(fitter->run(options).hypotheses.size(), kHypotheses);
    // Two go on, in another order than they were fitted.
    const std::vector<uint32_t> chosen = {kChosen, 0};
    fitter->continueFrom(chosen);
    options.iterations = 4;
    options.hypotheses = 2;
    const BlobFitResult& rest = fitter->run(options);
    ASSERT_EQ(rest.hypotheses.size(), 2u);
    BlobFitResult expected;
    expected.hypotheses = {whole.hypotheses[kChosen], whole.hypotheses[0]};
    expected.best = expected.hypotheses[1].log_likelihood > expected.hypotheses[0].log_likelihood ? 1 : 0;
    expectSameFit(expected, rest, ParityTolerance{});
    continued.push_back(rest);
  }
  expectSameFit(continued[0], continued[1], ParityTolerance{});
}

TEST_F(BlobEmVulkanTest, RecordsADeviceTimestampForTheFit) {
  BlobFitterVulkan fitter(sharedContext());
  Rng rng(3);
  fitter.resize(2000, 2, 10);
  fillSyntheticProblem(fitter, rng, 2000);
  fitter.run(FitOptions{});
  const auto timings = fitter.timings();
  ASSERT_EQ(timings.size(), 1u);
  EXPECT_EQ(timings[0].name, "blob_em");
  EXPECT_GT(timings[0].ms, 0.0);
}

TEST(BlobEmFactory, AFitterKeepsItsDeviceAliveAfterTheBackendIsGone) {
  auto fitter = createBlobFitter(gpu::Backend::open(gpu::BackendKind::kVulkan));
  Rng rng(5);
  fitter->resize(500, 1, 3);
  fillSyntheticProblem(*fitter, rng, 500);
  EXPECT_TRUE(allFinite(fitter->run(FitOptions{}).hypotheses[0]));
}

TEST(BlobEmBench, JsonHasBothBackendsAndTheyAgree) {
  const auto result = testing::runCli("bench blobs --json --seconds 0.01 --voxels 2000 --blobs 8 --hypotheses 2 --iterations 3",
                                      "PIROUETTE_VALIDATION=1");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  const auto report = nlohmann::json::parse(result.out);
  EXPECT_EQ(report["voxels"], 2000);
  EXPECT_EQ(report["vulkan"]["dispatches_per_fit"], 10);  // 3 iterations × (expect, accumulate, update) + the last expect
  EXPECT_GT(report["cpu"]["median_ms"].get<double>(), 0.0);
  EXPECT_GT(report["vulkan"]["device_median_ms"].get<double>(), 0.0);
  EXPECT_NEAR(report["vulkan"]["best_log_likelihood_per_voxel"].get<double>(),
              report["cpu"]["best_log_likelihood_per_voxel"].get<double>(), 1e-4);
  EXPECT_LT(report["vulkan"]["vs_cpu"]["max_mean_difference_m"].get<double>(), 1e-5);
  // The tracker's schedule (one iteration of both starts, then the best alone, coarse to fine) on
  // both backends.
  EXPECT_EQ(report["prune_after"], 1);
  EXPECT_EQ(report["starts_stride"], tracking::ObserverOptions().starts_stride);
  EXPECT_EQ(report["coarse_stride"], tracking::ObserverOptions().coarse_stride);
  EXPECT_EQ(report["coarse_iterations"], tracking::ObserverOptions().coarse_iterations);
  EXPECT_GT(report["cpu"]["pruned"]["median_ms"].get<double>(), 0.0);
  EXPECT_GT(report["vulkan"]["pruned"]["median_ms"].get<double>(), 0.0);
}

TEST(BlobEmInputs, BadInputsThrowWithAClearMessage) {
  ColourBlob blob;
  blob.weight = 1.0;
  ColourBlob bad = blob;
  bad.shape.cov(0, 0) = -1.0;
  expectErrorMentioning([&] { packBlob(bad); }, "spatial covariance is not SPD");
  bad = blob;
  bad.colour_cov(1, 2) = 5.0;
  expectErrorMentioning([&] { packBlob(bad); }, "colour covariance is not SPD");
  bad = blob;
  bad.weight = 0.0;
  expectErrorMentioning([&] { packBlob(bad); }, "weight must be > 0");

  BlobFitterCpu fitter;
  expectErrorMentioning([&] { fitter.resize(10, 1, BLOB_EM_MAX_BLOBS + 1); }, "blobs per hypothesis");
  fitter.resize(10, 2, 2);
  expectErrorMentioning([&] { fitter.setVoxelCount(11); }, "sized for 10");
  blob.weight = 0.5;
  for (EmBlob& packed : fitter.initialBlobs()) packed = packBlob(blob);
  FitOptions options;
  EXPECT_NO_THROW(fitter.run(options));
  options.outlier_weight = 0.2;
  expectErrorMentioning([&] { fitter.run(options); }, "hypothesis 0 sum to 1");
  options = FitOptions{};
  options.voxel_size = 0.0;
  expectErrorMentioning([&] { fitter.run(options); }, "voxel size");
  options = FitOptions{};
  options.min_count = -1.0;
  expectErrorMentioning([&] { fitter.run(options); }, "min_count");
  options = FitOptions{};
  fitter.setVoxelCount(3);
  for (EmVoxel& voxel : fitter.voxels().first(3)) voxel = packVoxel(Eigen::Vector3d::Zero(), Eigen::Vector3d::Constant(0.5));
  EXPECT_NO_THROW(fitter.run(options));
  options.hypotheses = 3;
  expectErrorMentioning([&] { fitter.run(options); }, "fitting 3 hypotheses, but the pass was sized for 2");
  options.hypotheses = 1;
  EXPECT_NO_THROW(fitter.run(options));
  expectErrorMentioning([&] { fitter.continueFrom(1); }, "hypothesis 1 was not fitted by the last run");
  EXPECT_NO_THROW(fitter.continueFrom(0));
  options = FitOptions{};
  for (const float weight : {0.0f, -1.0f, NAN, INFINITY}) {
    fitter.voxels()[1].position.w = weight;
    expectErrorMentioning([&] { fitter.run(options); }, "voxel 1 has weight");
  }
}

}  // namespace
}  // namespace pirouette::blob_em
