// `pirouette render --motion CLIP.bvh -o SEQ/`: a motion-capture take retargeted onto the body
// model, performed by the studio's subject and filmed by a camera rig, written as a sequence
// folder with ground truth.
#include <memory>
#include <optional>
#include <string>

#include <fmt/format.h>

#include "app/bvh_input.h"
#include "app/commands.h"
#include "app/frame_range.h"
#include "body/body_model.h"
#include "body/retarget.h"
#include "body/take_table.h"
#include "core/error.h"
#include "core/log.h"
#include "core/progress.h"
#include "io/render_sequence.h"

namespace pirouette::app {
namespace {

struct RenderCli {
  BvhInputOptions input;
  std::string output;
  std::string rig = "paper4";
  int cameras = 0;
  std::string size;
  double fps = 30.0;
  std::string frames;
  std::optional<int> start;
  std::string fps_table;
  float noise = 2.0f;
  float flicker = 0.0f;
  int motion_blur = 1;
  int background_frames = 10;
  std::string format = "png";
  bool force = false;
};

std::pair<int, int> imageSize(const std::string& text) {
  int width = 0, height = 0;
  char separator = 0, rest = 0;
  if (std::sscanf(text.c_str(), "%dx%d%c", &width, &height, &rest) != 2 &&
      std::sscanf(text.c_str(), "%d%c%d", &width, &separator, &height) != 3)
    throw Error(fmt::format("--size {}: expected WIDTHxHEIGHT, e.g. 320x240", text));
  return {width, height};
}

io::Performance performanceOf(const RenderCli& cli) {
  body::TakeTable table;
  if (!cli.fps_table.empty()) {
    table = body::TakeTable::read(cli.fps_table);
  } else if (const auto found = body::TakeTable::discover(cli.input.file)) {
    table = body::TakeTable::read(*found);
    spdlog::info("frame rate and first frame from {}", found->string());
  }
  const std::optional<body::TakeTable::Entry> info = table.find(cli.input.file);
  BvhInputOptions input = cli.input;
  if (!input.source_fps && info && info->fps) input.source_fps = info->fps;
  const body::BvhMotion motion = readInput(input);
  const ResolvedSkeleton skeleton = resolveSkeleton(input, motion);
  body::RetargetOptions options;
  options.map = skeleton.map;
  options.fps = cli.fps;
  options.start_frame = cli.start ? *cli.start : (info && info->first_frame ? *info->first_frame : 0);
  if (!input.units.empty()) options.units = body::parseUnits(input.units);
  if (options.start_frame >= motion.frameCount())
    throw Error(fmt::format("{}: starts at frame {} but has {} frames", cli.input.file, options.start_frame, motion.frameCount()));
  std::unique_ptr<Progress> bar;
  options.progress = [&bar](int done, int total) {
    if (!bar) bar = std::make_unique<Progress>("retarget", total);
    bar->update(done);
  };
  body::Retargeted take = body::retarget(motion, body::BodyModel::builtin(), options);
  bar.reset();
  const auto [first, end] = frameRange(cli.frames, static_cast<int>(take.poses.size()));
  io::Performance performance{std::move(take.subject), {}, take.fps, cli.input.file};
  performance.poses.assign(take.poses.begin() + first, take.poses.begin() + end);
  return performance;
}

void runRender(const GlobalOptions& global, const RenderCli& cli) {
  io::RenderOptions options;
  options.rig = cli.rig;
  options.cameras = cli.cameras;
  if (!cli.size.empty()) {
    const auto [width, height] = imageSize(cli.size);
    options.width = width;
    options.height = height;
  }
  options.studio.seed = global.seed;
  options.studio.noise_sigma = cli.noise;
  options.studio.flicker = cli.flicker;
  options.studio.motion_blur_samples = cli.motion_blur;
  options.background_frames = cli.background_frames;
  options.image_format = cli.format;
  options.force = cli.force;
  // Refuse a non-empty output before the (long) retargeting, not after it.
  io::checkOutputFolder(cli.output, cli.force);
  const io::Performance performance = performanceOf(cli);
  std::unique_ptr<Progress> bar;
  options.progress = [&bar](long long done, long long total) {
    if (!bar) bar = std::make_unique<Progress>("render images", total);
    bar->update(done);
  };
  const io::RenderSummary summary = io::renderSequence(performance, options, cli.output);
  bar.reset();
  const auto& v = summary.volume;
  fmt::print("render frames={} cameras={} size={}x{} fps={:g} volume=[{:.2f},{:.2f},{:.2f},{:.2f},{:.2f},{:.2f}] seconds={:.1f} "
             "frames_per_s={:.1f}\n",
             summary.frames, summary.cameras, summary.width, summary.height, performance.fps, v.min.x(), v.min.y(), v.min.z(),
             v.max.x(), v.max.y(), v.max.z(), summary.seconds, summary.frames / std::max(summary.seconds, 1e-9));
  fmt::print("preview {}/preview.png\n", cli.output);
}

}  // namespace

void addRenderCommand(CLI::App& app, const GlobalOptions& options) {
  auto cli = std::make_shared<RenderCli>();
  auto* render = app.add_subcommand("render", "Render a take in the synthetic studio: a multi-camera sequence with ground truth");
  addInputOptions(render, cli->input, "--motion");
  render->add_option("-o,--output", cli->output, "Sequence folder to write")->required();
  render->add_option("--rig", cli->rig, "Camera rig: paper4, ring8 or a .rig file")->capture_default_str();
  render->add_option("--cameras", cli->cameras, "Use the rig's first N cameras (default: all)")->check(CLI::Range(1, 64));
  render->add_option("--size", cli->size, "Image size WIDTHxHEIGHT (default: the rig's)");
  render->add_option("--fps", cli->fps, "Frame rate of the sequence")->check(CLI::Range(1.0, 1000.0))->capture_default_str();
  render->add_option("--frames", cli->frames, "A:B renders frames A..B-1 (at --fps, after --start); A: to the end");
  render->add_option("--start", cli->start, "First frame of the BVH to use (default: the fps table's, else 0)")
      ->check(CLI::NonNegativeNumber);
  render->add_option("--fps-table", cli->fps_table,
                     "CSV with file, recorded_fps, first_usable_frame (default: a manifest.csv beside the BVH or above it)")
      ->check(CLI::ExistingFile);
  render->add_option("--noise", cli->noise, "Sensor noise, grey levels (σ)")->check(CLI::Range(0.0, 64.0))->capture_default_str();
  render->add_option("--flicker", cli->flicker, "Per-frame brightness change, as a fraction (e.g. 0.05)")
      ->check(CLI::Range(0.0, 0.9))
      ->capture_default_str();
  render->add_option("--motion-blur", cli->motion_blur, "Sub-frames averaged per frame (1 = none)")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  render->add_option("--background-frames", cli->background_frames, "Empty-scene frames per camera")
      ->check(CLI::Range(1, 1000))
      ->capture_default_str();
  render->add_option("--format", cli->format, "Image format")->check(CLI::IsMember({"png", "jpg", "bmp"}))->capture_default_str();
  render->add_flag("--force", cli->force, "Replace the output folder if it exists and is not empty");
  render->callback([&options, cli] { runRender(options, *cli); });
}

}  // namespace pirouette::app
