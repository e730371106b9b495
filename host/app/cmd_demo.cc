// `pirouette demo`: the main job on the built-in default. Today that is one particle_kl batch
// (paper eq. 6) on the chosen backend with a known answer: particle p is the observed mixture
// perturbed by noise growing with p, so the divergence must start at 0 and grow with p. On
// Vulkan the batch is also checked against the CPU reference.
#include <algorithm>
#include <cmath>
#include <memory>
#include <numeric>
#include <vector>

#include <fmt/format.h>

#include "app/commands.h"
#include "core/timer.h"
#include "pipelines/particle_kl/particle_kl.h"
#include "pipelines/particle_kl/random_batch.h"

namespace pirouette::app {
namespace {

std::vector<double> ranks(std::span<const double> values) {
  std::vector<std::size_t> order(values.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return values[a] < values[b]; });
  std::vector<double> rank(values.size());
  for (std::size_t r = 0; r < order.size(); ++r) rank[order[r]] = static_cast<double>(r);
  return rank;
}

// Spearman's rank correlation (no tie correction: the inputs here are continuous).
double spearman(std::span<const double> a, std::span<const double> b) {
  const auto ra = ranks(a);
  const auto rb = ranks(b);
  const double n = static_cast<double>(a.size());
  double d2 = 0.0;
  for (std::size_t i = 0; i < ra.size(); ++i) d2 += (ra[i] - rb[i]) * (ra[i] - rb[i]);
  return 1.0 - 6.0 * d2 / (n * (n * n - 1.0));
}

struct DemoOptions {
  uint32_t particles = 1000;
  uint32_t blobs = 30;
};

void runDemo(const GlobalOptions& global, const DemoOptions& demo) {
  const gpu::Backend backend = openBackend(global);
  auto pass = particle_kl::createParticleKl(backend);
  pass->resize(demo.particles, demo.blobs);
  Rng rng(global.seed);
  const std::vector<double> noise = particle_kl::fillPerturbedBatch(*pass, rng);

  // The first run includes cold caches; report the median of a few.
  constexpr int kRuns = 21;
  std::vector<double> wall_ms, device_ms;
  std::span<const float> result;
  for (int run = 0; run < kRuns; ++run) {
    const Stopwatch watch;
    result = pass->run();
    wall_ms.push_back(watch.seconds() * 1e3);
    const auto timings = pass->timings();
    device_ms.push_back(timings.empty() ? wall_ms.back() : timings.front().ms);
  }
  std::sort(wall_ms.begin(), wall_ms.end());
  std::sort(device_ms.begin(), device_ms.end());
  const double median_ms = wall_ms[kRuns / 2];
  const std::vector<double> divergence(result.begin(), result.end());

  fmt::print("pirouette demo: particle KL batch, D_KL(F||G) of paper eq. 6, {} particles x {} blobs\n",
             demo.particles, demo.blobs);
  fmt::print("  backend  {}\n", backend.describe());
  fmt::print("  time     {:.3f} ms per batch ({:.3f} ms on the device), {:.2f} M particles/s; median of {} runs\n",
             median_ms, device_ms[kRuns / 2], demo.particles / median_ms * 1e-3, kRuns);
  const auto [lo, hi] = std::minmax_element(divergence.begin(), divergence.end());
  fmt::print("  result   min {:.4g} (particle {}), max {:.4g} (particle {}); particle 0 is unperturbed\n", *lo,
             lo - divergence.begin(), *hi, hi - divergence.begin());
  fmt::print("  check    D_KL rises with the perturbation: Spearman rho = {:.4f}\n", spearman(divergence, noise));

  if (backend.isVulkan()) {
    auto reference = particle_kl::createParticleKl(gpu::Backend::cpu());
    particle_kl::copyInputs(*pass, *reference);
    fmt::print("  check    Vulkan vs CPU reference: max relative difference {:.2e}\n",
               particle_kl::maxRelativeDifference(reference->run(), result));
  }
}

}  // namespace

void addDemoCommand(CLI::App& app, const GlobalOptions& options) {
  auto* command = app.add_subcommand("demo", "Evaluate one built-in particle batch (the last step of `make demo`)");
  auto demo = std::make_shared<DemoOptions>();
  command->add_option("--particles", demo->particles, "Particles in the batch")
      ->check(CLI::Range(1u, 1u << 22))
      ->capture_default_str();
  command->add_option("--blobs", demo->blobs, "Blobs per mixture")->check(CLI::Range(1u, 1024u))->capture_default_str();
  command->callback([&options, demo] { runDemo(options, *demo); });
}

}  // namespace pirouette::app
