// `pirouette compare SEQ --model MODEL -o DIR/`: the paper's §6 comparison in one command —
// the VLMM tracker and the two baselines (annealed particle filter, CONDENSATION) on the same
// sequence, likelihood and harness; each run in DIR/<filter>/ with its report, one table
// (compare.md, compare.json) and one plot with the three error curves (compare.svg/.png).
//
// `--seeds N` runs every filter with N seeds (--seed, --seed + 1, …) into DIR/<filter>-seed<S>/
// and puts their means in the table, with the range over seeds: a filter's error on one run
// can swing by 100 mm and more with the seed alone (CMU 135_04, VLMM, seeds 1–3: 219–402 mm), so a claim
// that one filter beats another needs more than one run. The plot shows the first seed's runs.
#include <algorithm>
#include <cstdint>
#include <filesystem>
#include <fstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "app/commands.h"
#include "app/track_session.h"
#include "core/error.h"
#include "io/report.h"

namespace pirouette::app {
namespace {

struct CompareCli {
  std::string sequence, model, output, frames, foreground = "auto";
  double voxel = 0.02;
  double follow = TrackSessionOptions().follow;
  int seeds = 1;
  bool refine = tracking::TrackerOptions().refine_estimate;
  tracking::PropagationOptions propagation;  // --attenuation, --density-exponent, --velocity-pull
  bool force = false;
};

struct Run {
  std::uint64_t seed = 0;
  TrackSummary summary;
  io::Evaluation evaluation;
};

// One filter's runs, one per seed.
struct FilterRuns {
  std::string filter;
  int particles = 0;
  std::vector<Run> runs;

  template <typename Value>
  std::vector<double> values(Value value) const {
    std::vector<double> out;
    for (const Run& run : runs) out.push_back(value(run));
    return out;
  }
};

double mean(const std::vector<double>& values) {
  double sum = 0;
  for (const double v : values) sum += v;
  return sum / static_cast<double>(values.size());
}

// "m" for one value, "m (lo–hi)" for several.
std::string meanAndRange(const std::vector<double>& values, int decimals) {
  const auto [lo, hi] = std::minmax_element(values.begin(), values.end());
  if (values.size() == 1) return fmt::format("{:.{}f}", values[0], decimals);
  return fmt::format("{:.{}f} ({:.{}f}–{:.{}f})", mean(values), decimals, *lo, decimals, *hi, decimals);
}

double maxJoint(const Run& r) { return r.evaluation.max_mm_avg; }
double meanJoint(const Run& r) { return r.evaluation.mean_mm_avg; }
double lostFrames(const Run& r) { return r.summary.lost; }
double recoveries(const Run& r) { return r.evaluation.recoveries; }
double framesPerSecond(const Run& r) { return r.summary.fps; }

std::string markdownTable(const std::vector<FilterRuns>& filters, int seeds) {
  std::string table =
      "| filter | particles | evaluations/frame | max joint error (mm, avg) | mean joint error (mm, avg) | lost frames | "
      "recoveries | fps |\n|---|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const FilterRuns& f : filters) {
    table += fmt::format("| {} | {} | {:.0f} | {} | {} | {} | {} | {} |\n", f.filter, f.particles, f.runs[0].summary.particle_evals,
                         meanAndRange(f.values(maxJoint), 1), meanAndRange(f.values(meanJoint), 1),
                         meanAndRange(f.values(lostFrames), seeds > 1 ? 1 : 0), meanAndRange(f.values(recoveries), seeds > 1 ? 1 : 0),
                         meanAndRange(f.values(framesPerSecond), 1));
  }
  if (seeds > 1) table += fmt::format("\nMeans over {} seeds, (lowest–highest) in brackets.\n", seeds);
  return table;
}

void runCompare(const GlobalOptions& global, const CompareCli& cli) {
  const std::filesystem::path dir = cli.output;
  io::checkOutputFolder(dir, cli.force);
  std::vector<FilterRuns> filters;
  for (const std::string filter : {"vlmm", "apf", "condensation"}) {
    TrackSessionOptions options;
    options.sequence = cli.sequence;
    options.model = cli.model;
    options.foreground = cli.foreground;
    options.follow = cli.follow;
    options.tracker.filter = tracking::parseFilterKind(filter);
    options.tracker.particles = defaultParticles(options.tracker.filter);
    options.tracker.observation.voxel = cli.voxel;
    options.tracker.refine_estimate = cli.refine;
    options.tracker.propagation = cli.propagation;
    FilterRuns& runs = filters.emplace_back(FilterRuns{filter, options.tracker.particles, {}});
    for (int s = 0; s < cli.seeds; ++s) {
      options.tracker.seed = global.seed + static_cast<std::uint64_t>(s);
      const std::filesystem::path out = dir / (cli.seeds == 1 ? filter : fmt::format("{}-seed{}", filter, options.tracker.seed));
      TrackSession session(global, options);
      Run run{options.tracker.seed, trackInto(session, cli.frames, out, cli.force), {}};
      run.evaluation = io::evaluateRun(out, cli.sequence);
      io::writeReport(run.evaluation, out, io::groundTruthPath(cli.sequence).string());
      fmt::print(stderr, "{} (seed {}): {}\n", filter, run.seed, io::summaryLine(run.evaluation));
      runs.runs.push_back(std::move(run));
    }
  }
  nlohmann::ordered_json json = {{"format", "pirouette-compare 1"}, {"sequence", cli.sequence}, {"model", cli.model}};
  std::vector<std::pair<std::string, const io::Evaluation*>> curves;
  for (const FilterRuns& f : filters) {
    nlohmann::ordered_json& entry = json["runs"][f.filter];
    entry = {{"particles", f.particles},
             {"particle_evals", f.runs[0].summary.particle_evals},
             {"max_joint_mm_avg", mean(f.values(maxJoint))},
             {"mean_joint_mm_avg", mean(f.values(meanJoint))},
             {"lost_frames", mean(f.values(lostFrames))},
             {"recoveries", mean(f.values(recoveries))},
             {"fps", mean(f.values(framesPerSecond))},
             {"backend", f.runs[0].summary.backend}};
    if (cli.seeds > 1) {
      for (const Run& r : f.runs) {
        entry["seeds"].push_back({{"seed", r.seed},
                                  {"max_joint_mm_avg", r.evaluation.max_mm_avg},
                                  {"mean_joint_mm_avg", r.evaluation.mean_mm_avg},
                                  {"lost_frames", r.summary.lost},
                                  {"recoveries", r.evaluation.recoveries},
                                  {"fps", r.summary.fps}});
      }
    }
    curves.push_back({f.filter, &f.runs[0].evaluation});
  }
  io::writeFileAtomically(dir / "compare.json", json.dump(2) + "\n");
  io::writeFileAtomically(dir / "compare.md", markdownTable(filters, cli.seeds));
  io::Plot plot = io::errorPlot(curves);
  io::writeFileAtomically(dir / "compare.svg", io::plotSvg(plot));
  if (!cv::imwrite((dir / "compare.png").string(), io::plotImage(plot)))
    throw Error(fmt::format("{}: cannot write", (dir / "compare.png").string()));
  fmt::print("{}", markdownTable(filters, cli.seeds));
  fmt::print("compare max_joint_mm_avg vlmm={:.1f} apf={:.1f} condensation={:.1f}\n", mean(filters[0].values(maxJoint)),
             mean(filters[1].values(maxJoint)), mean(filters[2].values(maxJoint)));
}

}  // namespace

void addCompareCommand(CLI::App& app, const GlobalOptions& global) {
  auto cli = std::make_shared<CompareCli>();
  CLI::App* compare = app.add_subcommand("compare", "Track one sequence with the VLMM tracker and both baselines; one table, one plot");
  compare->add_option("sequence", cli->sequence, "Sequence folder with ground truth")->required();
  compare->add_option("--model", cli->model, "Motion model from `pirouette learn`")->required();
  compare->add_option("-o,--output", cli->output, "Output folder (one subfolder per filter, compare.md/.json/.svg/.png)")->required();
  compare->add_option("--frames", cli->frames, "A:B compares on frames A..B-1; A: to the end");
  compare->add_option("--voxel", cli->voxel, "Visual hull voxel size (m)")->capture_default_str();
  compare->add_option("--follow", cli->follow, "Carve a box this wide (m) around the subject (0: the whole capture volume)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  compare->add_option("--foreground", cli->foreground, "auto | silhouettes | background")->capture_default_str();
  compare->add_option("--seeds", cli->seeds, "Runs per filter, seeds --seed, --seed + 1, ...: the table gives their means and ranges")
      ->check(CLI::Range(1, 100))
      ->capture_default_str();
  compare->add_flag("--refine,!--no-refine", cli->refine,
                    "Refine every filter's estimate by articulated EM and move a tenth of its particles onto it (default); "
                    "--no-refine: the estimates are the particles' weighted means, as in the paper");
  addPropagationOptions(compare, cli->propagation);
  compare->add_flag("--force", cli->force, "Replace the files of an earlier comparison");
  compare->callback([cli, &global] { runCompare(global, *cli); });
}

}  // namespace pirouette::app
