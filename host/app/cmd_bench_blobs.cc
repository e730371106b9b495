// `pirouette bench blobs`: the blob_em pass on the Vulkan backend and on the CPU reference in the
// same run, on the same synthetic frame (voxels drawn from a known body-sized mixture, hypotheses
// the truth with growing noise on the means). Inputs are written once into each pass's own
// buffers; the timed region is run(): recording + submit + fence wait on Vulkan, the fit on the CPU.
// With --prune-after K it also times the tracker's schedule (tracking::ObserverOptions): every start K
// iterations on every --starts-stride-th voxel, then the best one alone for the rest, on every
// --coarse-stride-th voxel before --coarse-iterations and on every voxel after (a run per level,
// the initial blobs and the voxels written again, as the tracker writes them every frame).
#include <algorithm>
#include <memory>
#include <numeric>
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
#include "pipelines/blob_em/blob_em.h"
#include "pipelines/blob_em/blob_em_vulkan.h"
#include "tracking/blob_observer.h"

namespace pirouette::app {
namespace {

struct BenchBlobsOptions {
  uint32_t voxels = 12000;
  uint32_t blobs = 24;
  uint32_t hypotheses = 4;
  uint32_t iterations = 5;
  uint32_t prune_after = 1;  // 0: no pruned schedule
  uint32_t starts_stride = tracking::ObserverOptions().starts_stride;
  uint32_t coarse_stride = tracking::ObserverOptions().coarse_stride;
  uint32_t coarse_iterations = tracking::ObserverOptions().coarse_iterations;
  double seconds = 1.0;  // minimum measuring time per backend
  bool json = false;
};

Measurement measure(blob_em::BlobFitter& fitter, const blob_em::FitOptions& options, double min_seconds) {
  return app::measure([&] { fitter.run(options); }, [&] { return fitter.timings(); }, min_seconds);
}

// Every k-th of `all` voxels, each standing for itself and the k − 1 after it
// (tracking::ObserverOptions::coarse_stride), written into the fitter.
void writeEveryKth(blob_em::BlobFitter& fitter, const std::vector<blob_em::EmVoxel>& all, uint32_t k) {
  const std::span<blob_em::EmVoxel> slots = fitter.voxels();
  uint32_t count = 0;
  for (std::size_t i = 0; i < all.size(); i += k, ++count) {
    slots[count] = all[i];
    slots[count].position.w = 0.0f;
    for (std::size_t j = i; j < std::min<std::size_t>(i + k, all.size()); ++j) slots[count].position.w += all[j].position.w;
  }
  fitter.setVoxelCount(count);
}

// The tracker's schedule (tracking::BlobObserver::fit for a frame, tracking::ObserverOptions):
// `initial` written, every start for `prune_after` iterations on every starts_stride-th voxel, the
// best (largest L) alone for the rest, on every coarse_stride-th voxel before coarse_iterations
// (never the last) and on every voxel after. The voxels are written anew for each level, as the
// tracker writes them.
Measurement measurePruned(blob_em::BlobFitter& fitter, const blob_em::FitOptions& options, const BenchBlobsOptions& bench,
                          const std::vector<blob_em::EmBlob>& initial, double min_seconds) {
  const std::vector<blob_em::EmVoxel> all(fitter.voxels().begin(), fitter.voxels().begin() + fitter.voxelCount());
  tracking::ObserverOptions tracker;
  tracker.prune_after = static_cast<int>(bench.prune_after);
  tracker.starts_stride = static_cast<int>(bench.starts_stride);
  tracker.coarse_stride = static_cast<int>(bench.coarse_stride);
  tracker.coarse_iterations = static_cast<int>(bench.coarse_iterations);
  const std::vector<tracking::StrideLevel> levels = tracking::frameFitLevels(tracker, options.iterations, true);
  // Iterations [from, to) of the first `hypotheses`, each on its level's voxels.
  const auto iterate = [&](uint32_t from, uint32_t to, uint32_t hypotheses) {
    const blob_em::BlobFitResult* result = nullptr;
    for (const tracking::StrideLevel& level : levels) {
      if (level.end <= from) continue;
      if (from >= to) break;
      const uint32_t end = std::min(to, level.end);
      if (result != nullptr) {  // the same starts go on, on finer voxels
        std::vector<uint32_t> slots(hypotheses);
        std::iota(slots.begin(), slots.end(), 0u);
        fitter.continueFrom(slots);
      }
      writeEveryKth(fitter, all, level.stride);
      blob_em::FitOptions run = options;
      run.iterations = end - from;
      run.hypotheses = hypotheses;
      run.min_count *= level.stride;
      result = &fitter.run(run);
      from = end;
    }
    return result;
  };
  const auto schedule = [&] {
    std::copy(initial.begin(), initial.end(), fitter.initialBlobs().begin());
    fitter.continueFrom(iterate(0, bench.prune_after, fitter.hypothesisCount())->best);
    iterate(bench.prune_after, options.iterations, 1);
  };
  const Measurement measured = app::measure(schedule, [&] { return fitter.timings(); }, min_seconds);
  // The fitter's inputs as they were, for what is fitted or copied after.
  writeEveryKth(fitter, all, 1);
  std::copy(initial.begin(), initial.end(), fitter.initialBlobs().begin());
  return measured;
}

nlohmann::json prunedJson(const Measurement& m) {
  return {{"repeats", m.repeats}, {"median_ms", m.median_ms}, {"min_ms", m.min_ms}};
}

nlohmann::json toJson(const Measurement& m, const blob_em::BlobFitResult& result) {
  return {{"repeats", m.repeats},
          {"median_ms", m.median_ms},
          {"min_ms", m.min_ms},
          {"device_median_ms", m.device_median_ms},
          {"best_hypothesis", result.best},
          {"best_log_likelihood_per_voxel", result.hypotheses[result.best].log_likelihood_per_voxel}};
}

// How far the Vulkan fit strays from the reference: the largest blob-mean distance (m) and
// the largest relative difference of L over all hypotheses.
nlohmann::json differences(const blob_em::BlobFitResult& cpu, const blob_em::BlobFitResult& vulkan) {
  double mean_m = 0.0, log_likelihood = 0.0;
  for (std::size_t h = 0; h < cpu.hypotheses.size(); ++h) {
    const auto& a = cpu.hypotheses[h];
    const auto& b = vulkan.hypotheses[h];
    for (std::size_t j = 0; j < a.blobs.size(); ++j) mean_m = std::max(mean_m, (a.blobs[j].shape.mean - b.blobs[j].shape.mean).norm());
    log_likelihood = std::max(log_likelihood, std::abs(a.log_likelihood - b.log_likelihood) / std::max(1.0, std::abs(a.log_likelihood)));
  }
  return {{"max_mean_difference_m", mean_m}, {"max_log_likelihood_relative_difference", log_likelihood}};
}

void printRow(const char* name, const Measurement& m, const blob_em::BlobFitResult& result, const std::string& extra) {
  fmt::print("  {:<7} {:>9.2f} ms per fit  best {} (L/N {:.4f})  ({}{} runs)\n", name, m.median_ms, result.best,
             result.hypotheses[result.best].log_likelihood_per_voxel, extra, m.repeats);
}

void runBenchBlobs(const GlobalOptions& global, const BenchBlobsOptions& bench) {
  blob_em::FitOptions options;
  options.iterations = bench.iterations;
  auto cpu = blob_em::createBlobFitter(gpu::Backend::cpu());
  cpu->resize(bench.voxels, bench.hypotheses, bench.blobs);
  Rng rng(global.seed);
  blob_em::fillSyntheticProblem(*cpu, rng, bench.voxels);

  nlohmann::json report = {{"bench", "blob_em"},
                           {"voxels", bench.voxels},
                           {"blobs", bench.blobs},
                           {"hypotheses", bench.hypotheses},
                           {"iterations", bench.iterations},
                           {"machine", {{"hardware_threads", std::thread::hardware_concurrency()}}}};
  const bool pruned = bench.prune_after > 0 && bench.prune_after < bench.iterations && bench.hypotheses > 1;
  if (pruned) {
    report["prune_after"] = bench.prune_after;
    report["starts_stride"] = bench.starts_stride;
    report["coarse_stride"] = bench.coarse_stride;
    report["coarse_iterations"] = bench.coarse_iterations;
  }
  const std::vector<blob_em::EmBlob> initial(cpu->initialBlobs().begin(), cpu->initialBlobs().end());
  const Measurement cpu_result = measure(*cpu, options, bench.seconds);
  const blob_em::BlobFitResult cpu_fit = cpu->run(options);
  report["cpu"] = toJson(cpu_result, cpu_fit);
  report["cpu"]["threads"] = cpuThreadCount();
  std::optional<Measurement> cpu_pruned;
  if (pruned) {
    cpu_pruned = measurePruned(*cpu, options, bench, initial, bench.seconds);
    report["cpu"]["pruned"] = prunedJson(*cpu_pruned);
  }

  std::optional<Measurement> vulkan_result, vulkan_pruned;
  std::optional<blob_em::BlobFitResult> vulkan_fit;
  try {
    const gpu::Backend backend = gpu::Backend::open(gpu::BackendKind::kVulkan, contextOptions(global));
    auto vulkan = blob_em::createBlobFitter(backend);
    blob_em::copyInputs(*cpu, *vulkan);
    vulkan_result = measure(*vulkan, options, bench.seconds);
    vulkan_fit = vulkan->run(options);
    report["vulkan"] = toJson(*vulkan_result, *vulkan_fit);
    report["vulkan"]["dispatches_per_fit"] = blob_em::BlobFitterVulkan::dispatchesPerFit(bench.iterations);
    report["vulkan"]["device"] = backend.context()->info().name;
    report["vulkan"]["driver"] = backend.context()->info().driver_info;
    report["vulkan"]["vs_cpu"] = differences(cpu_fit, *vulkan_fit);
    report["cpu_over_vulkan_ms"] = cpu_result.median_ms / vulkan_result->median_ms;
    if (pruned) {
      vulkan_pruned = measurePruned(*vulkan, options, bench, initial, bench.seconds);
      report["vulkan"]["pruned"] = prunedJson(*vulkan_pruned);
    }
  } catch (const gpu::Unavailable& e) {
    report["vulkan"] = {{"unavailable", e.what()}};
  }

  if (bench.json) {
    fmt::print("{}\n", report.dump());
    return;
  }
  fmt::print("blob_em: {} voxels, {} hypotheses x {} blobs, {} iterations\n", bench.voxels, bench.hypotheses, bench.blobs,
             bench.iterations);
  printRow("cpu", cpu_result, cpu_fit, fmt::format("{} threads, ", cpuThreadCount()));
  if (vulkan_result) {
    printRow("vulkan", *vulkan_result, *vulkan_fit,
             fmt::format("{:.2f} ms on the device, {} dispatches, {}, ", vulkan_result->device_median_ms,
                         report["vulkan"]["dispatches_per_fit"].get<uint32_t>(), report["vulkan"]["device"].get<std::string>()));
    fmt::print("  ratio   cpu/vulkan time = {:.2f}; vulkan vs cpu: means within {:.2g} m, L within {:.2g} (relative)\n",
               report["cpu_over_vulkan_ms"].get<double>(), report["vulkan"]["vs_cpu"]["max_mean_difference_m"].get<double>(),
               report["vulkan"]["vs_cpu"]["max_log_likelihood_relative_difference"].get<double>());
  } else {
    fmt::print("  vulkan  unavailable: {}\n", report["vulkan"]["unavailable"].get<std::string>());
  }
  if (!pruned) return;
  fmt::print(
      "pruned (the tracker's schedule): every start {} iteration(s) on every {}-th voxel, then the best alone for {}, the "
      "iterations before {} on every {}-th voxel\n",
      bench.prune_after, bench.starts_stride, bench.iterations - bench.prune_after,
      std::max(bench.prune_after, std::min(bench.coarse_iterations, bench.iterations - 1)), bench.coarse_stride);
  fmt::print("  {:<7} {:>9.2f} ms per fit  ({} runs)\n", "cpu", cpu_pruned->median_ms, cpu_pruned->repeats);
  if (vulkan_pruned) fmt::print("  {:<7} {:>9.2f} ms per fit  ({} runs)\n", "vulkan", vulkan_pruned->median_ms, vulkan_pruned->repeats);
}

}  // namespace

void addBenchBlobsCommand(CLI::App& bench, const GlobalOptions& options) {
  auto* blobs = bench.add_subcommand("blobs", "The blob_em pass (paper §5.3) on both backends");
  auto opts = std::make_shared<BenchBlobsOptions>();
  blobs->add_option("--voxels", opts->voxels, "Voxels per frame")->check(CLI::Range(1u, 1u << 22))->capture_default_str();
  blobs->add_option("--blobs", opts->blobs, "Blobs per hypothesis")
      ->check(CLI::Range(1u, static_cast<uint32_t>(BLOB_EM_MAX_BLOBS)))
      ->capture_default_str();
  blobs->add_option("--hypotheses", opts->hypotheses, "Initial hypotheses fitted together")
      ->check(CLI::Range(1u, 1024u))
      ->capture_default_str();
  blobs->add_option("--iterations", opts->iterations, "EM iterations")->check(CLI::Range(0u, 1000u))->capture_default_str();
  blobs->add_option("--prune-after", opts->prune_after,
                    "Also time every start for this many iterations, then the best alone for the rest, as the tracker "
                    "fits (0: not)")
      ->check(CLI::Range(0u, 1000u))
      ->capture_default_str();
  blobs->add_option("--starts-stride", opts->starts_stride,
                    "The tracker's schedule: every start's first --prune-after iterations on every K-th voxel (weight K; 1: every voxel)")
      ->check(CLI::Range(1u, 16u))
      ->capture_default_str();
  blobs->add_option("--coarse-stride", opts->coarse_stride,
                    "The tracker's schedule: the best start's iterations before --coarse-iterations on every K-th voxel (1: every voxel)")
      ->check(CLI::Range(1u, 16u))
      ->capture_default_str();
  blobs->add_option("--coarse-iterations", opts->coarse_iterations,
                    "The tracker's schedule: the best start's iterations before this one (never the last) on every --coarse-stride-th voxel")
      ->check(CLI::Range(0u, 1000u))
      ->capture_default_str();
  blobs->add_option("--seconds", opts->seconds, "Minimum measuring time per backend")
      ->check(CLI::Range(0.0, 600.0))
      ->capture_default_str();
  blobs->add_flag("--json", opts->json, "Print one JSON object instead of a table");
  blobs->callback([&options, opts] { runBenchBlobs(options, *opts); });
}

}  // namespace pirouette::app
