#include "pipelines/particle_kl/particle_kl.h"

#include <algorithm>
#include <functional>
#include <vector>

#include <gtest/gtest.h>

#include "body/kinematics.h"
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
// The posed batch also does forward kinematics in float. Measured over 12 seeds × 2000
// particles of ParticleKlPosedParity's inputs (D_KL 0.11–110): worst relative error 3.3e-6,
// worst absolute 2.3e-5. About 5× margin.
constexpr Tolerance kPosedTolerance{1e-4, 2e-5};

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

// --- the posed batch: forward kinematics in the pass ---------------------------------------

// The observed mixture is the body's blobs at a random pose (anywhere in the capture volume, any
// heading, pitch and roll up to ±0.6 rad, every joint anywhere in its bounds), moved ~2 cm and
// reshaped; the particles are that pose with noise from none (D_KL ~1, where its terms cancel
// most) to ±0.5 rad on every angle and ±0.5 m (D_KL ≈ 100).
struct PosedProblem {
  std::vector<Eigen::VectorXd> poses;
  std::vector<Blob> observed;
};

Eigen::VectorXd randomPose(const body::BodyModel& body, Rng& rng) {
  const Eigen::VectorXd lower = body.lowerBounds(), upper = body.upperBounds();
  Eigen::VectorXd pose(body.poseSize());
  pose.head<6>() << rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(0.5, 1.5), rng.uniform(-M_PI, M_PI), rng.uniform(-0.6, 0.6),
      rng.uniform(-0.6, 0.6);
  for (int i = body::kRootDofs; i < body.poseSize(); ++i) pose[i] = rng.uniform(lower[i], upper[i]);
  return pose;
}

std::vector<Blob> placed(const body::BodyModel& body, const vision::AppearanceModel& appearance, const Eigen::VectorXd& pose) {
  std::vector<Blob> blobs(appearance.size());
  appearance.placeShapes(body::forwardKinematics(body, pose), blobs);
  return blobs;
}

PosedProblem randomPosedProblem(const body::BodyModel& body, const vision::AppearanceModel& appearance, Rng& rng, uint32_t particles) {
  PosedProblem problem;
  const Eigen::VectorXd truth = randomPose(body, rng);
  problem.observed = placed(body, appearance, truth);
  for (Blob& g : problem.observed) {
    g.shape.mean += Eigen::Vector3d(rng.normal(), rng.normal(), rng.normal()) * 0.02;
    g.shape.cov = g.shape.cov * rng.uniform(0.7, 1.4) + randomCovariance(rng, 0.002, 0.01);
  }
  for (uint32_t p = 0; p < particles; ++p) {
    const double noise = 0.5 * p / std::max(particles - 1, 1u);
    Eigen::VectorXd pose = truth;
    for (int i = 0; i < pose.size(); ++i) pose[i] += rng.uniform(-noise, noise);
    problem.poses.push_back(pose);
  }
  return problem;
}

void loadPosed(ParticleKl& pass, const PosedBody& packed, const PosedProblem& problem) {
  pass.resize(static_cast<uint32_t>(problem.poses.size()), static_cast<uint32_t>(problem.observed.size()));
  for (std::size_t b = 0; b < problem.observed.size(); ++b) pass.observedBlobs()[b] = packObservedBlob(problem.observed[b]);
  pass.setBody(packed);
  for (std::size_t p = 0; p < problem.poses.size(); ++p) pass.setPose(static_cast<uint32_t>(p), problem.poses[p]);
}

// Independent truth: body/kinematics.cc's forward kinematics and the appearance model's own
// placement, in double, then core's mixture KL. The reference reads float-packed poses and
// blobs, which moves each term by ~1e-7 of its size.
TEST(ParticleKlPosed, ReferenceAgreesWithTheBodysForwardKinematics) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  const PosedProblem problem = randomPosedProblem(body, appearance, rng, 200);
  ParticleKlCpu pass;
  loadPosed(pass, packBody(body, appearance), problem);
  const auto actual = pass.runPosed();
  std::vector<double> expected;
  for (const Eigen::VectorXd& pose : problem.poses) expected.push_back(matchedMixtureKl(placed(body, appearance, pose), problem.observed));
  EXPECT_TRUE((matchesReference<double, float>(expected, actual, Tolerance{1e-4, 1e-5})));
}

class ParticleKlPosedParity : public testing::VulkanTest, public ::testing::WithParamInterface<uint32_t> {};

TEST_P(ParticleKlPosedParity, VulkanMatchesTheCpuReference) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  const PosedProblem problem = randomPosedProblem(body, appearance, rng, GetParam());
  const PosedBody packed = packBody(body, appearance);
  ParticleKlCpu reference;
  loadPosed(reference, packed, problem);
  const auto expected = reference.runPosed();
  ParticleKlVulkan vulkan(sharedContext());
  loadPosed(vulkan, packed, problem);
  EXPECT_TRUE((matchesReference<float, float>(expected, vulkan.runPosed(), kPosedTolerance)));
}

INSTANTIATE_TEST_SUITE_P(Particles, ParticleKlPosedParity, ::testing::Values(1u, 65u, 2000u),
                         [](const auto& info) { return "P" + std::to_string(info.param); });

TEST(ParticleKlPosed, ABodyMustMatchTheBatch) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const PosedBody packed = packBody(body, vision::AppearanceModel::fromLayout(body));
  ParticleKlCpu pass;
  pass.resize(10, static_cast<uint32_t>(packed.blobs.size()) + 1);
  EXPECT_THROW(pass.setBody(packed), Error);
  EXPECT_THROW(pass.runPosed(), Error);
  pass.resize(10, static_cast<uint32_t>(packed.blobs.size()));
  for (const auto& broken : {std::function<void(PosedBody&)>([](PosedBody& b) { b.segments[3].links.x = 7; }),
                             std::function<void(PosedBody&)>([](PosedBody& b) { b.segments[3].links.y = 1, b.segments[3].links.z = b.pose_size; }),
                             std::function<void(PosedBody&)>([](PosedBody& b) { b.blobs[0].segment.x = 99; }),
                             std::function<void(PosedBody&)>([](PosedBody& b) { b.blobs[0].mean_weight.w = -1; }),
                             std::function<void(PosedBody&)>([](PosedBody& b) { b.pose_size = 3; })}) {
    PosedBody bad = packed;
    broken(bad);
    EXPECT_THROW(pass.setBody(bad), Error);
  }
  pass.setBody(packed);
  EXPECT_EQ(pass.poses().size(), 10u * body.poseSize());
  EXPECT_EQ(pass.segmentCount(), body.segments().size());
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
