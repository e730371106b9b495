// `pirouette compare SEQ --model MODEL -o DIR/`: the paper's §6 comparison in one command —
// the VLMM tracker and the two baselines (annealed particle filter, CONDENSATION) on the same
// sequence, likelihood and harness; each run in DIR/<filter>/ with its report, one table
// (compare.md, compare.json) and one plot with the three error curves (compare.svg/.png).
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
  bool force = false;
};

struct Run {
  std::string filter;
  int particles = 0;
  TrackSummary summary;
  io::Evaluation evaluation;
};

std::string markdownTable(const std::vector<Run>& runs) {
  std::string table =
      "| filter | particles | evaluations/frame | max joint error (mm, avg) | mean joint error (mm, avg) | lost frames | "
      "recoveries | fps |\n|---|---:|---:|---:|---:|---:|---:|---:|\n";
  for (const Run& r : runs) {
    table += fmt::format("| {} | {} | {:.0f} | {:.1f} | {:.1f} | {} | {} | {:.1f} |\n", r.filter, r.particles, r.summary.particle_evals,
                         r.evaluation.max_mm_avg, r.evaluation.mean_mm_avg, r.summary.lost, r.evaluation.recoveries, r.summary.fps);
  }
  return table;
}

void runCompare(const GlobalOptions& global, const CompareCli& cli) {
  const std::filesystem::path dir = cli.output;
  io::checkOutputFolder(dir, cli.force);
  std::vector<Run> runs;
  for (const std::string filter : {"vlmm", "apf", "condensation"}) {
    TrackSessionOptions options;
    options.sequence = cli.sequence;
    options.model = cli.model;
    options.foreground = cli.foreground;
    options.tracker.filter = tracking::parseFilterKind(filter);
    options.tracker.particles = defaultParticles(options.tracker.filter);
    options.tracker.observation.voxel = cli.voxel;
    options.tracker.seed = global.seed;
    TrackSession session(global, options);
    Run run{filter, options.tracker.particles, trackInto(session, cli.frames, dir / filter, cli.force), {}};
    run.evaluation = io::evaluateRun(dir / filter, cli.sequence);
    io::writeReport(run.evaluation, dir / filter, io::groundTruthPath(cli.sequence).string());
    fmt::print(stderr, "{}: {}\n", filter, io::summaryLine(run.evaluation));
    runs.push_back(std::move(run));
  }
  nlohmann::ordered_json json = {{"format", "pirouette-compare 1"}, {"sequence", cli.sequence}, {"model", cli.model}};
  std::vector<std::pair<std::string, const io::Evaluation*>> curves;
  for (const Run& r : runs) {
    json["runs"][r.filter] = {{"particles", r.particles},
                              {"particle_evals", r.summary.particle_evals},
                              {"max_joint_mm_avg", r.evaluation.max_mm_avg},
                              {"mean_joint_mm_avg", r.evaluation.mean_mm_avg},
                              {"lost_frames", r.summary.lost},
                              {"recoveries", r.evaluation.recoveries},
                              {"fps", r.summary.fps},
                              {"backend", r.summary.backend}};
    curves.push_back({r.filter, &r.evaluation});
  }
  io::writeFileAtomically(dir / "compare.json", json.dump(2) + "\n");
  io::writeFileAtomically(dir / "compare.md", markdownTable(runs));
  io::Plot plot = io::errorPlot(curves);
  io::writeFileAtomically(dir / "compare.svg", io::plotSvg(plot));
  if (!cv::imwrite((dir / "compare.png").string(), io::plotImage(plot)))
    throw Error(fmt::format("{}: cannot write", (dir / "compare.png").string()));
  fmt::print("{}", markdownTable(runs));
  fmt::print("compare max_joint_mm_avg vlmm={:.1f} apf={:.1f} condensation={:.1f}\n", runs[0].evaluation.max_mm_avg,
             runs[1].evaluation.max_mm_avg, runs[2].evaluation.max_mm_avg);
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
  compare->add_option("--foreground", cli->foreground, "auto | silhouettes | background")->capture_default_str();
  compare->add_flag("--force", cli->force, "Replace the files of an earlier comparison");
  compare->callback([cli, &global] { runCompare(global, *cli); });
}

}  // namespace pirouette::app
