// `pirouette track SEQ --model MODEL -o OUT/`: the tracker over a recorded sequence — per frame
// the colour visual hull (carve), blob EM and the particle filter — writing track.jsonl,
// joints3d.csv and poses.bvh as the frames come (io/track_output.h), and the learned
// appearance model.
#include <cmath>
#include <filesystem>
#include <fstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "app/commands.h"
#include "app/track_session.h"
#include "core/error.h"

namespace pirouette::app {
namespace {

struct TrackCli {
  std::string sequence, model, output, frames, appearance, foreground = "auto";
  std::string filter = "vlmm";
  int particles = 0;  // 0: the filter's default
  double voxel = 0.02;
  int em_iterations = tracking::ObserverOptions().em_iterations;
  bool force = false;
};

void runTrack(const GlobalOptions& global, const TrackCli& cli) {
  io::checkOutputFolder(cli.output, cli.force);
  TrackSessionOptions options;
  options.sequence = cli.sequence;
  options.model = cli.model;
  options.appearance = cli.appearance;
  options.foreground = cli.foreground;
  options.tracker.filter = tracking::parseFilterKind(cli.filter);
  options.tracker.particles = cli.particles > 0 ? cli.particles : defaultParticles(options.tracker.filter);
  options.tracker.observation.voxel = cli.voxel;
  options.tracker.observation.em_iterations = cli.em_iterations;
  options.tracker.seed = global.seed;
  TrackSession session(global, options);
  const TrackSummary summary = trackInto(session, cli.frames, cli.output, cli.force);
  fmt::print("track frames={} filter={} particles={} lost_frames={} recoveries={} particle_evals={:.0f} fps={:.1f} backend={}\n",
             summary.frames, cli.filter, options.tracker.particles, summary.lost, summary.recoveries, summary.particle_evals,
             summary.fps, summary.backend);
}

}  // namespace

void addTrackCommand(CLI::App& app, const GlobalOptions& global) {
  auto cli = std::make_shared<TrackCli>();
  CLI::App* track = app.add_subcommand("track", "Track the body through a sequence (hull, blob EM, particle filter)");
  track->add_option("sequence", cli->sequence, "Sequence folder (pirouette/EasyMocap, PARSEC or Pose2Sim)")->required();
  track->add_option("--model", cli->model, "Motion model from `pirouette learn`")->required();
  track->add_option("-o,--output", cli->output, "Output folder (track.jsonl, joints3d.csv, poses.bvh)")->required();
  track->add_option("--filter", cli->filter, "vlmm (paper), condensation or apf (baselines)")->capture_default_str();
  track->add_option("--particles", cli->particles, "Particles (default: vlmm 1000, condensation 5000, apf 1000 x 5 layers)");
  track->add_option("--frames", cli->frames, "A:B tracks frames A..B-1; A: to the end");
  track->add_option("--voxel", cli->voxel, "Visual hull voxel size (m)")->capture_default_str();
  track->add_option("--em-iterations", cli->em_iterations, "Blob EM iterations per frame")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  track->add_option("--foreground", cli->foreground, "auto | silhouettes | background")->capture_default_str();
  track->add_option("--appearance", cli->appearance, "Start from this appearance model instead of learning one");
  track->add_flag("--force", cli->force, "Replace the track files in a non-empty output folder");
  track->callback([cli, &global] { runTrack(global, *cli); });
}

}  // namespace pirouette::app
