// Micro benchmarks of the likelihood's building blocks, both backends in one run:
//   build/pirouette_micro --benchmark_format=json
// (`pirouette bench kl` is the end-user view of the same pass.)
#include <benchmark/benchmark.h>

#include <memory>
#include <vector>

#include "body/kinematics.h"
#include "core/gaussian.h"
#include "gpu/backend.h"
#include "pipelines/particle_kl/particle_kl.h"
#include "pipelines/particle_kl/random_batch.h"

namespace pirouette {
namespace {

void BM_KlDivergencePair(benchmark::State& state) {
  Rng rng(1);
  const Gaussian3 f{Eigen::Vector3d::Zero(), randomCovariance(rng, 0.02, 0.1)};
  const WhitenedGaussian3 g = whiten({Eigen::Vector3d(0.01, 0.02, 0.0), randomCovariance(rng, 0.02, 0.1)});
  for (auto _ : state) benchmark::DoNotOptimize(klDivergence(f, g));
}
BENCHMARK(BM_KlDivergencePair);

void runParticleKl(benchmark::State& state, gpu::BackendKind kind) {
  const auto particles = static_cast<uint32_t>(state.range(0));
  const auto blobs = static_cast<uint32_t>(state.range(1));
  std::unique_ptr<particle_kl::ParticleKl> pass;
  try {
    pass = particle_kl::createParticleKl(gpu::Backend::open(kind));
  } catch (const gpu::Unavailable& e) {
    state.SkipWithError(e.what());
    return;
  }
  pass->resize(particles, blobs);
  Rng rng(1);
  particle_kl::fillPerturbedBatch(*pass, rng);
  pass->run();
  for (auto _ : state) benchmark::DoNotOptimize(pass->run().data());
  state.SetItemsProcessed(state.iterations() * particles);
  state.SetLabel(pass->name());
}

void BM_ParticleKl_Cpu(benchmark::State& state) { runParticleKl(state, gpu::BackendKind::kCpu); }
void BM_ParticleKl_Vulkan(benchmark::State& state) { runParticleKl(state, gpu::BackendKind::kVulkan); }
BENCHMARK(BM_ParticleKl_Cpu)->Args({1000, 30})->Args({5000, 30})->Unit(benchmark::kMicrosecond)->UseRealTime();
BENCHMARK(BM_ParticleKl_Vulkan)->Args({1000, 30})->Args({5000, 30})->Unit(benchmark::kMicrosecond)->UseRealTime();

// The tracker's evaluation of a frame's particles, from their poses (fillPerturbedPoses: the
// built-in body's 17 blobs): placed by forward kinematics on the host and uploaded (Placed), or
// the poses uploaded and the forward kinematics done in the pass (Posed, what the tracker does).
struct PosedBatch {
  const body::BodyModel& body = body::BodyModel::builtin();
  vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  std::vector<Eigen::VectorXd> poses;
  std::unique_ptr<particle_kl::ParticleKl> pass;

  bool open(benchmark::State& state, gpu::BackendKind kind, uint32_t particles) {
    try {
      pass = particle_kl::createParticleKl(gpu::Backend::open(kind));
    } catch (const gpu::Unavailable& e) {
      state.SkipWithError(e.what());
      return false;
    }
    Rng rng(1);
    particle_kl::fillPerturbedPoses(*pass, rng, particles);
    for (uint32_t p = 0; p < particles; ++p) {
      const std::span<const float> pose = pass->pose(p);
      poses.push_back(Eigen::Map<const Eigen::VectorXf>(pose.data(), static_cast<Eigen::Index>(pose.size())).cast<double>());
    }
    state.SetLabel(pass->name());
    return true;
  }
};

void BM_PlacedParticleKl(benchmark::State& state, gpu::BackendKind kind) {
  PosedBatch batch;
  if (!batch.open(state, kind, static_cast<uint32_t>(state.range(0)))) return;
  std::vector<Blob> shapes(batch.appearance.size());
  for (auto _ : state) {
    for (std::size_t p = 0; p < batch.poses.size(); ++p) {
      batch.appearance.placeShapes(body::forwardKinematics(batch.body, batch.poses[p]), shapes);
      for (std::size_t b = 0; b < shapes.size(); ++b)
        batch.pass->modelBlob(static_cast<uint32_t>(p), static_cast<uint32_t>(b)) = particle_kl::packModelBlob(shapes[b]);
    }
    benchmark::DoNotOptimize(batch.pass->run().data());
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

void BM_PosedParticleKl(benchmark::State& state, gpu::BackendKind kind) {
  PosedBatch batch;
  if (!batch.open(state, kind, static_cast<uint32_t>(state.range(0)))) return;
  for (auto _ : state) {
    for (std::size_t p = 0; p < batch.poses.size(); ++p) batch.pass->setPose(static_cast<uint32_t>(p), batch.poses[p]);
    benchmark::DoNotOptimize(batch.pass->runPosed().data());
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

BENCHMARK_CAPTURE(BM_PlacedParticleKl, Cpu, gpu::BackendKind::kCpu)->Arg(1000)->Unit(benchmark::kMicrosecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_PlacedParticleKl, Vulkan, gpu::BackendKind::kVulkan)->Arg(1000)->Arg(4000)->Unit(benchmark::kMicrosecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_PosedParticleKl, Cpu, gpu::BackendKind::kCpu)->Arg(1000)->Unit(benchmark::kMicrosecond)->UseRealTime();
BENCHMARK_CAPTURE(BM_PosedParticleKl, Vulkan, gpu::BackendKind::kVulkan)->Arg(1000)->Arg(4000)->Unit(benchmark::kMicrosecond)->UseRealTime();

}  // namespace
}  // namespace pirouette

BENCHMARK_MAIN();
