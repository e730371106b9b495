// `pirouette eval OUT/ SEQ/`: a tracking run scored against the sequence's ground truth —
// OUT/report.json, OUT/error.svg and OUT/error.png — ending with one summary line.
#include <memory>
#include <string>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <spdlog/spdlog.h>

#include "app/commands.h"
#include "io/report.h"

namespace pirouette::app {
namespace {

struct EvalCli {
  std::string out;
  std::string sequence;
};

// What could not be scored, said once each: a track of part of a sequence is normal, so
// these are not errors.
void warnUnscored(const io::Evaluation& e) {
  if (e.frames_only_tracked > 0) spdlog::warn("{} tracked frame(s) have no ground truth: not scored", e.frames_only_tracked);
  if (e.frames_only_truth > 0) spdlog::warn("{} ground-truth frame(s) were not tracked: not scored", e.frames_only_truth);
  if (!e.joints_only_tracked.empty()) spdlog::warn("not in the ground truth, not scored: {}", fmt::join(e.joints_only_tracked, ", "));
  if (!e.joints_only_truth.empty()) spdlog::warn("not in the track, not scored: {}", fmt::join(e.joints_only_truth, ", "));
  if (e.missing_entries > 0)
    spdlog::warn("{} joint position(s) in only one file of a scored frame: left out of that frame's error", e.missing_entries);
}

void runEval(const EvalCli& cli) {
  const io::Evaluation evaluation = io::evaluateRun(cli.out, cli.sequence);
  warnUnscored(evaluation);
  io::writeReport(evaluation, cli.out, io::groundTruthPath(cli.sequence).string());
  fmt::print("{}\n", io::summaryLine(evaluation));
}

}  // namespace

void addEvalCommand(CLI::App& app, const GlobalOptions&) {
  auto cli = std::make_shared<EvalCli>();
  auto* eval = app.add_subcommand("eval", "Score a tracking run against ground truth: report.json, error.svg, error.png");
  eval->add_option("OUT", cli->out, "Output folder of `pirouette track` (joints3d.csv, track.jsonl)")
      ->required()
      ->check(CLI::ExistingDirectory);
  eval->add_option("SEQ", cli->sequence, "Sequence folder with groundtruth/joints3d.csv, or a joints CSV (frame,joint,x,y,z)")
      ->required()
      ->check(CLI::ExistingPath);
  eval->callback([cli] { runEval(*cli); });
}

}  // namespace pirouette::app
