// `pirouette bench kl`: the particle_kl pass on the Vulkan backend and on the CPU reference in
// the same run, on the same inputs. Inputs are written once into each pass's own buffers; the
// timed region is run() (or, with --posed, runPosed(): the tracker's batch, forward kinematics
// included): dispatch + submit + fence wait on Vulkan, the evaluation on the CPU.
#include <algorithm>
#include <cmath>
#include <memory>
#include <optional>
#include <thread>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "app/bench_timing.h"
#include "app/commands.h"
#include "core/parallel.h"
#include "core/timer.h"
#include "gpu/context.h"
#include "pipelines/particle_kl/particle_kl.h"
#include "pipelines/particle_kl/random_batch.h"

namespace pirouette::app {
namespace {

struct BenchKlOptions {
  uint32_t particles = 1000;
  uint32_t blobs = 30;
  double seconds = 1.0;  // minimum measuring time per backend
  bool posed = false;    // the posed batch of the built-in body (its blob count, not --blobs)
  bool json = false;
};

std::span<const float> evaluate(particle_kl::ParticleKl& pass, bool posed) { return posed ? pass.runPosed() : pass.run(); }

Measurement measure(particle_kl::ParticleKl& pass, bool posed, double min_seconds) {
  return app::measure([&] { evaluate(pass, posed); }, [&] { return pass.timings(); }, min_seconds);
}

nlohmann::json toJson(const Measurement& m, uint32_t particles) {
  return {{"repeats", m.repeats},
          {"median_ms", m.median_ms},
          {"min_ms", m.min_ms},
          {"device_median_ms", m.device_median_ms},
          {"particles_per_s", particles / (m.median_ms * 1e-3)}};
}

void runBenchKl(const GlobalOptions& global, const BenchKlOptions& bench) {
  auto cpu = particle_kl::createParticleKl(gpu::Backend::cpu());
  Rng rng(global.seed);
  std::optional<particle_kl::PosedBody> body;
  if (bench.posed) {
    body = particle_kl::fillPerturbedPoses(*cpu, rng, bench.particles);
  } else {
    cpu->resize(bench.particles, bench.blobs);
    particle_kl::fillPerturbedBatch(*cpu, rng);
  }
  const uint32_t blobs = cpu->blobCount();

  nlohmann::json report = {{"bench", "particle_kl"},
                           {"batch", bench.posed ? "posed" : "placed"},
                           {"particles", bench.particles},
                           {"blobs", blobs},
                           {"machine", {{"hardware_threads", std::thread::hardware_concurrency()}}}};
  const Measurement cpu_result = measure(*cpu, bench.posed, bench.seconds);
  report["cpu"] = toJson(cpu_result, bench.particles);
  report["cpu"]["threads"] = cpuThreadCount();

  std::optional<Measurement> vulkan_result;
  try {
    const gpu::Backend backend = gpu::Backend::open(gpu::BackendKind::kVulkan, contextOptions(global));
    auto vulkan = particle_kl::createParticleKl(backend);
    particle_kl::copyInputs(*cpu, *vulkan, body ? &*body : nullptr);
    vulkan_result = measure(*vulkan, bench.posed, bench.seconds);
    report["vulkan"] = toJson(*vulkan_result, bench.particles);
    report["vulkan"]["device"] = backend.context()->info().name;
    report["vulkan"]["driver"] = backend.context()->info().driver_info;
    report["vulkan"]["max_relative_difference_vs_cpu"] = particle_kl::maxRelativeDifference(evaluate(*cpu, bench.posed), evaluate(*vulkan, bench.posed));
    report["vulkan_over_cpu"] = cpu_result.median_ms / vulkan_result->median_ms;
  } catch (const gpu::Unavailable& e) {
    report["vulkan"] = {{"unavailable", e.what()}};
  }

  if (bench.json) {
    fmt::print("{}\n", report.dump());
    return;
  }
  fmt::print("particle_kl: {} particles x {} blobs{}\n", bench.particles, blobs,
             bench.posed ? ", from poses of the built-in body (forward kinematics in the pass)" : "");
  fmt::print("  cpu     {:>10.3f} ms  {:>8.2f} M particles/s  ({} threads, {} runs)\n", cpu_result.median_ms,
             bench.particles / cpu_result.median_ms * 1e-3, cpuThreadCount(), cpu_result.repeats);
  if (vulkan_result) {
    fmt::print("  vulkan  {:>10.3f} ms  {:>8.2f} M particles/s  ({:.3f} ms on the device, {}, {} runs)\n",
               vulkan_result->median_ms, bench.particles / vulkan_result->median_ms * 1e-3,
               vulkan_result->device_median_ms, report["vulkan"]["device"].get<std::string>(), vulkan_result->repeats);
    fmt::print("  ratio   vulkan/cpu throughput = {:.2f}\n", report["vulkan_over_cpu"].get<double>());
  } else {
    fmt::print("  vulkan  unavailable: {}\n", report["vulkan"]["unavailable"].get<std::string>());
  }
}

}  // namespace

void addBenchCommand(CLI::App& app, const GlobalOptions& options) {
  auto* bench = app.add_subcommand("bench", "Time compute passes on the Vulkan and CPU backends");
  bench->require_subcommand(1);
  addBenchRenderCommand(*bench, options);
  addBenchHullCommand(*bench, options);
  addBenchBlobsCommand(*bench, options);
  addBenchTrackCommand(*bench, options);
  auto* kl = bench->add_subcommand("kl", "The particle_kl pass (paper eq. 6)");
  auto opts = std::make_shared<BenchKlOptions>();
  kl->add_option("--particles", opts->particles, "Particles per batch")->check(CLI::Range(1u, 1u << 22))->capture_default_str();
  kl->add_option("--blobs", opts->blobs, "Blobs per mixture")->check(CLI::Range(1u, 1024u))->capture_default_str();
  kl->add_option("--seconds", opts->seconds, "Minimum measuring time per backend")
      ->check(CLI::Range(0.0, 600.0))
      ->capture_default_str();
  kl->add_flag("--posed", opts->posed, "Time the tracker's batch: poses of the built-in body, forward kinematics in the pass (its 17 blobs)");
  kl->add_flag("--json", opts->json, "Print one JSON object instead of a table");
  kl->callback([&options, opts] { runBenchKl(options, *opts); });
}

}  // namespace pirouette::app
