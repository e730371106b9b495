// Micro benchmarks of the likelihood's building blocks, both backends in one run:
//   build/pirouette_micro --benchmark_format=json
// (`pirouette bench kl` is the end-user view of the same pass.)
#include <benchmark/benchmark.h>

#include <memory>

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

}  // namespace
}  // namespace pirouette

BENCHMARK_MAIN();
