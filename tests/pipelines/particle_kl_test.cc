#include "pipelines/particle_kl/particle_kl.h"

#include <algorithm>
#include <vector>

#include <gtest/gtest.h>

#include "core/error.h"
#include "pipelines/particle_kl/particle_kl_cpu.h"
#include "pipelines/particle_kl/particle_kl_vulkan.h"
#include "pipelines/particle_kl/random_batch.h"
#include "support/parity.h"
#include "support/test_seed.h"

namespace pirouette::particle_kl {
namespace {

using testing::matchesReference;
using testing::Tolerance;

// Blobs anywhere in a 6 × 6 × 2.5 m capture volume, σ from 5 mm to 40 cm (covariance condition
// numbers up to 6400), model blobs up to a metre from their observed partners, ~10 % of model
// weights zero.
struct RandomProblem {
  std::vector<Blob> observed;
  std::vector<std::vector<Blob>> particles;
};

Blob randomBlob(Rng& rng) {
  Blob blob;
  blob.shape.mean = {rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0, 2.5)};
  blob.shape.cov = randomCovariance(rng, 0.005, 0.4);
  blob.weight = rng.uniform(0.01, 1.0);
  return blob;
}

RandomProblem randomProblem(Rng& rng, uint32_t particles, uint32_t blobs) {
  RandomProblem problem;
  for (uint32_t b = 0; b < blobs; ++b) problem.observed.push_back(randomBlob(rng));
  problem.particles.resize(particles);
  for (auto& model : problem.particles) {
    for (uint32_t b = 0; b < blobs; ++b) {
      Blob blob = problem.observed[b];
      blob.shape.mean += Eigen::Vector3d(rng.normal(), rng.normal(), rng.normal()) * rng.uniform(0.0, 0.6);
      blob.shape.cov = randomCovariance(rng, 0.005, 0.4);
      blob.weight = rng.uniform() < 0.1 ? 0.0 : rng.uniform(0.01, 1.0);
      model.push_back(blob);
    }
  }
  return problem;
}

void load(ParticleKl& pass, const RandomProblem& problem) {
  const auto particles = static_cast<uint32_t>(problem.particles.size());
  const auto blobs = static_cast<uint32_t>(problem.observed.size());
  pass.resize(particles, blobs);
  for (uint32_t b = 0; b < blobs; ++b) pass.observedBlobs()[b] = packObservedBlob(problem.observed[b]);
  for (uint32_t p = 0; p < particles; ++p) {
    for (uint32_t b = 0; b < blobs; ++b) pass.modelBlob(p, b) = packModelBlob(problem.particles[p][b]);
  }
}

TEST(ParticleKlCpu, AgreesWithTheMixtureKlOfTheUnpackedBlobs) {
  // The reference reads float-packed inputs (observed blobs inverted in double, then rounded);
  // core's matchedMixtureKl works on the original doubles. Rounding the inputs to float
  // perturbs each term by ~1e-7 × its size, hence the tolerance.
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const RandomProblem problem = randomProblem(rng, 50, 12);
  ParticleKlCpu pass;
  load(pass, problem);
  const auto actual = pass.run();
  std::vector<double> expected;
  for (const auto& model : problem.particles) expected.push_back(matchedMixtureKl(model, problem.observed));
  EXPECT_TRUE((matchesReference<double, float>(expected, actual, Tolerance{1e-5, 1e-5})));
}

Tolerance kShaderTolerance(uint32_t blobs) { return {2e-6 * blobs, 2e-5}; }

class ParticleKlParity : public testing::VulkanTest,
                         public ::testing::WithParamInterface<std::pair<uint32_t, uint32_t>> {};

TEST_P(ParticleKlParity, VulkanMatchesTheCpuReference) {
  const auto [particles, blobs] = GetParam();
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const RandomProblem problem = randomProblem(rng, particles, blobs);

  ParticleKlCpu reference;
  load(reference, problem);
  const auto expected = reference.run();
  ParticleKlVulkan vulkan(sharedContext());
  load(vulkan, problem);
  const auto actual = vulkan.run();
  // float32 in the shader against double. Measured over 40 seeds × 2000 particles × 30 blobs
  // of these inputs: worst relative error 2.5e-6, worst absolute error 5.7e-6 where the
  // divergence is below 10 (the ln-determinant, trace and −3 cancel there). About 10× margin.
  EXPECT_TRUE((matchesReference<float, float>(expected, actual, kShaderTolerance(blobs))));
}

INSTANTIATE_TEST_SUITE_P(Sizes, ParticleKlParity,
                         ::testing::Values(std::pair{1u, 1u}, std::pair{63u, 1u}, std::pair{64u, 7u},
                                           std::pair{65u, 30u}, std::pair{1000u, 30u}, std::pair{4097u, 3u},
                                           std::pair{257u, 100u}),
                         [](const auto& info) {
                           return "P" + std::to_string(info.param.first) + "_B" + std::to_string(info.param.second);
                         });

using ParticleKlVulkanTest = testing::VulkanTest;

TEST_F(ParticleKlVulkanTest, ResizingKeepsResultsRight) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  ParticleKlVulkan vulkan(sharedContext());
  ParticleKlCpu reference;
  for (const auto& [particles, blobs] : {std::pair{100u, 20u}, std::pair{3000u, 5u}, std::pair{10u, 40u}}) {
    const RandomProblem problem = randomProblem(rng, particles, blobs);
    load(reference, problem);
    load(vulkan, problem);
    const auto expected = reference.run();
    EXPECT_TRUE((matchesReference<float, float>(expected, vulkan.run(), kShaderTolerance(blobs))))
        << particles << " x " << blobs;
  }
}

TEST_F(ParticleKlVulkanTest, RecordsADeviceTimestampForTheStage) {
  ParticleKlVulkan vulkan(sharedContext());
  Rng rng(1);
  vulkan.resize(256, 10);
  fillPerturbedBatch(vulkan, rng);
  vulkan.run();
  const auto timings = vulkan.timings();
  ASSERT_EQ(timings.size(), 1u);
  EXPECT_EQ(timings[0].name, "particle_kl");
  EXPECT_GT(timings[0].ms, 0.0);
}

TEST(ParticleKlFactory, APassKeepsItsDeviceAliveAfterTheBackendIsGone) {
  // The backend is a temporary here; the pass must not be left with a dangling device.
  auto pass = createParticleKl(gpu::Backend::open(gpu::BackendKind::kVulkan));
  Rng rng(7);
  pass->resize(100, 4);
  fillPerturbedBatch(*pass, rng);
  EXPECT_NEAR(pass->run()[0], 0.0, 1e-5);
}

TEST(ParticleKlBatch, DivergenceIsZeroUnperturbedAndGrowsWithThePerturbation) {
  // The generating process is known: particle p's means carry noise of σ ∝ p.
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  ParticleKlCpu pass;
  pass.resize(400, 30);
  const std::vector<double> noise = fillPerturbedBatch(pass, rng);
  const auto kl = pass.run();
  EXPECT_NEAR(kl[0], 0.0, 1e-5);
  // Averages over quarters of the batch increase strictly.
  double previous = -1.0;
  for (int quarter = 0; quarter < 4; ++quarter) {
    double sum = 0.0;
    for (int p = quarter * 100; p < (quarter + 1) * 100; ++p) sum += kl[p];
    EXPECT_GT(sum / 100, previous) << "quarter " << quarter;
    previous = sum / 100;
  }
  EXPECT_GT(noise.back(), noise.front());
}

TEST(ParticleKlPacking, RejectsBlobsTheKlIsUndefinedFor) {
  Blob bad_cov;
  bad_cov.shape.cov(0, 0) = -1.0;
  EXPECT_THROW(packObservedBlob(bad_cov), Error);
  EXPECT_THROW(packModelBlob(bad_cov), Error);
  Blob zero_weight;
  zero_weight.weight = 0.0;
  EXPECT_THROW(packObservedBlob(zero_weight), Error);
  EXPECT_NO_THROW(packModelBlob(zero_weight));
  Blob negative_weight;
  negative_weight.weight = -0.5;
  EXPECT_THROW(packModelBlob(negative_weight), Error);
}

}  // namespace
}  // namespace pirouette::particle_kl
