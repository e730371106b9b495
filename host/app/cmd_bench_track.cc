// `pirouette bench track SEQ --model MODEL`: the whole per-frame pipeline, headless, on the
// Vulkan backend and on the CPU reference in one run, for several particle counts: per stage the
// median host milliseconds over the tracked frames (hull — image decoding, background test and
// carve —, propagate, blob EM, evaluate, resample; the searches of frame 0 and of lost frames
// separately), frames per second end to end, particle evaluations per second, and the Vulkan
// dispatches and submits per frame (ordinary frames and searches apart). Nothing is
// written but the report.
#include <map>
#include <memory>
#include <sstream>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "app/bench_timing.h"
#include "app/commands.h"
#include "app/frame_range.h"
#include "app/track_session.h"
#include "core/error.h"
#include "core/timer.h"
#include "gpu/backend.h"

namespace pirouette::app {
namespace {

struct BenchTrackCli {
  std::string sequence, model, frames = "0:20", particles = "250,1000,4000";
  double follow = TrackSessionOptions().follow;
  int em_block = tracking::ObserverOptions().fit_block;
  bool json = false;
};

std::vector<int> particleCounts(const std::string& text) {
  std::vector<int> counts;
  std::stringstream in(text);
  for (std::string item; std::getline(in, item, ',');) {
    try {
      std::size_t used = 0;
      const int n = std::stoi(item, &used);
      if (used != item.size() || n < 1) throw std::invalid_argument(item);
      counts.push_back(n);
    } catch (const std::exception&) {
      throw Error(fmt::format("--particles {}: expected positive counts separated by commas", text));
    }
  }
  if (counts.empty()) throw Error("--particles: no counts");
  return counts;
}

// One backend, one particle count: every frame tracked, the stages' medians.
// The pipeline stage a pass's device time belongs to (a search's blob EM is the search's).
std::string deviceStage(const std::string& pass, bool search) {
  if (pass == "carve") return "hull";
  if (pass == "particle_kl") return "evaluate";
  if (pass == "blob_em") return search ? "search" : "blob_em";
  return pass;
}

nlohmann::ordered_json benchOne(const GlobalOptions& global, const BenchTrackCli& cli, int particles) {
  TrackSessionOptions options;
  options.sequence = cli.sequence;
  options.model = cli.model;
  options.follow = cli.follow;
  options.tracker.particles = particles;
  options.tracker.observation.fit_block = cli.em_block;
  options.tracker.seed = global.seed;
  TrackSession session(global, options);
  const auto [first, end] = frameRange(cli.frames, session.sequence().frameCount());
  std::map<std::string, std::vector<double>> stages, device_stages;
  double total_ms = 0, evaluations = 0;
  int searches = 0;
  // Device work per frame: ordinary frames, and the searches (frame 0, lost frames) apart.
  std::vector<double> dispatches, submits, search_dispatches, search_submits;
  const Stopwatch watch;
  for (int frame = first; frame < end; ++frame) {
    const gpu::DeviceWork before = session.backend().work();
    const io::TrackFrame result = session.track(frame);
    const gpu::DeviceWork after = session.backend().work();
    for (const StageTiming& t : result.timings) stages[t.name].push_back(t.ms);
    const bool search = result.frame == first || result.lost;
    searches += search;
    (search ? search_dispatches : dispatches).push_back(static_cast<double>(after.dispatches - before.dispatches));
    (search ? search_submits : submits).push_back(static_cast<double>(after.submits - before.submits));
    for (const auto& [pass, ms] : after.device_ms) {
      const auto it = before.device_ms.find(pass);
      device_stages[deviceStage(pass, search)].push_back(ms - (it == before.device_ms.end() ? 0.0 : it->second));
    }
    total_ms += result.frame_ms;
    evaluations += static_cast<double>(result.particle_evaluations);
  }
  const double seconds = watch.seconds();
  nlohmann::ordered_json stage_ms;
  for (const auto& [name, values] : stages) stage_ms[name] = {{"median_ms", median(values)}, {"frames", values.size()}};
  nlohmann::ordered_json device_ms = nlohmann::ordered_json::object();
  for (const auto& [name, values] : device_stages) device_ms[name] = {{"median_ms", median(values)}, {"frames", values.size()}};
  return {{"particles", particles},
          {"frames", end - first},
          {"searches", searches},
          {"stages", stage_ms},
          {"device_stages", device_ms},
          {"device_work_per_frame",
           {{"dispatches_median", dispatches.empty() ? 0.0 : median(dispatches)},
            {"submits_median", submits.empty() ? 0.0 : median(submits)},
            {"search_dispatches_median", search_dispatches.empty() ? 0.0 : median(search_dispatches)},
            {"search_submits_median", search_submits.empty() ? 0.0 : median(search_submits)}}},
          {"fps", (end - first) / seconds},
          {"frame_ms_mean", total_ms / (end - first)},
          {"particle_evals_per_s", evaluations / seconds}};
}

void runBenchTrack(const GlobalOptions& global, const BenchTrackCli& cli) {
  const std::vector<int> counts = particleCounts(cli.particles);
  nlohmann::ordered_json report = {{"bench", "track"}, {"sequence", cli.sequence}, {"model", cli.model}, {"frames", cli.frames},
                                   {"follow_m", cli.follow}};
  for (const char* backend : {"vulkan", "cpu"}) {
    GlobalOptions options = global;
    options.backend = backend;
    nlohmann::ordered_json runs = nlohmann::ordered_json::array();
    try {
      for (const int n : counts) {
        runs.push_back(benchOne(options, cli, n));
        if (!cli.json) {
          const auto& r = runs.back();
          std::string line = fmt::format("{:<7} {:>5} particles  {:>5.1f} fps  {:>9.0f} evals/s ", backend, n, r["fps"].get<double>(),
                                         r["particle_evals_per_s"].get<double>());
          for (const auto& [name, stage] : r["stages"].items()) line += fmt::format(" {} {:.1f}", name, stage["median_ms"].get<double>());
          if (!r["device_stages"].empty()) {
            line += "  device";
            for (const auto& [name, stage] : r["device_stages"].items()) line += fmt::format(" {} {:.1f}", name, stage["median_ms"].get<double>());
          }
          const auto& work = r["device_work_per_frame"];
          fmt::print("{} (ms, medians; searches: {}; per frame {:.0f} dispatches in {:.0f} submits, searches {:.0f} in {:.0f})\n",
                     line, r["searches"].get<int>(), work["dispatches_median"].get<double>(), work["submits_median"].get<double>(),
                     work["search_dispatches_median"].get<double>(), work["search_submits_median"].get<double>());
        }
      }
      report[backend] = runs;
    } catch (const gpu::Unavailable& e) {
      report[backend] = {{"unavailable", e.what()}};
      if (!cli.json) fmt::print("{:<7} unavailable: {}\n", backend, e.what());
    }
  }
  if (cli.json) fmt::print("{}\n", report.dump());
}

}  // namespace

void addBenchTrackCommand(CLI::App& bench, const GlobalOptions& global) {
  auto cli = std::make_shared<BenchTrackCli>();
  CLI::App* track = bench.add_subcommand("track", "The whole tracking pipeline per frame, both backends, several particle counts");
  track->add_option("sequence", cli->sequence, "Sequence folder")->required()->check(CLI::ExistingDirectory);
  track->add_option("--model", cli->model, "Motion model from `pirouette learn`")->required();
  track->add_option("--frames", cli->frames, "A:B frames to track")->capture_default_str();
  track->add_option("--particles", cli->particles, "Particle counts, comma-separated")->capture_default_str();
  track->add_option("--follow", cli->follow, "Carve a box this wide (m) around the subject (0: the whole capture volume)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  track->add_option("--em-block", cli->em_block, "Blob EM fits blocks of K x K x K voxels, each as one weighted voxel (as in track)")
      ->check(CLI::Range(1, 8))
      ->capture_default_str();
  track->add_flag("--json", cli->json, "One JSON object on stdout");
  track->callback([cli, &global] { runBenchTrack(global, *cli); });
}

}  // namespace pirouette::app
