// `pirouette hull SEQ --frame N -o hull.ply`: one frame's colour visual hull as a PLY point
// cloud (and an overlay of it on the cameras); `pirouette bench hull SEQ`: the carve pass
// timed on the Vulkan backend and on the CPU reference in one run, on the same inputs, and the
// device time split by dispatch.
#include <algorithm>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "app/bench_timing.h"
#include "app/commands.h"
#include "core/error.h"
#include "core/timer.h"
#include "gpu/context.h"
#include "io/sequence.h"
#include "pipelines/carve/carve_cpu.h"
#include "pipelines/carve/carve_vulkan.h"
#include "pipelines/carve/observe.h"

namespace pirouette::app {
namespace {

struct HullCli {
  std::string sequence;
  int frame = 0;
  std::string output;
  std::string overlay;
  double voxel = 0.02;
  std::string foreground = "auto";
  double seconds = 1.0;
  bool json = false;
  double follow = 0;  // bench: carve the box that follows the subject (found on the frame before)
};

double intersectionOverUnion(const cv::Mat& a, const cv::Mat& b) {
  const double both = cv::countNonZero(a & b), either = cv::countNonZero(a | b);
  return either > 0 ? both / either : 1.0;
}

// The cameras side by side, the hull's silhouette tinted red over each image. With given
// silhouettes the tint says how the two agree: green where both cover a pixel, red where only
// the hull does, blue where only the mask does (what the IoU misses, at a glance).
cv::Mat overlayPicture(const io::Sequence& sequence, const carve::Observation& observation, const carve::CarveResult& hull, int frame) {
  constexpr int kTileHeight = 360;
  std::vector<cv::Mat> tiles;
  for (std::size_t c = 0; c < sequence.cameras().size(); ++c) {
    const vision::Camera& camera = sequence.cameras()[c];
    cv::Mat image = sequence.image(static_cast<int>(c), frame);
    const cv::Mat silhouette = carve::hullSilhouette(observation.grid, hull.voxels, camera);
    cv::Mat tinted = image.clone();
    if (sequence.hasMasks()) {
      const cv::Mat mask = sequence.mask(static_cast<int>(c), frame);
      tinted.setTo(cv::Scalar(0, 200, 0), silhouette & mask);
      tinted.setTo(cv::Scalar(0, 0, 255), silhouette & ~mask);
      tinted.setTo(cv::Scalar(255, 0, 0), mask & ~silhouette);
    } else {
      tinted.setTo(cv::Scalar(0, 0, 255), silhouette);
    }
    cv::addWeighted(image, 0.55, tinted, 0.45, 0.0, image);
    const double scale = double(kTileHeight) / camera.height;
    cv::resize(image, image, {}, scale, scale, cv::INTER_AREA);
    cv::putText(image, camera.name, {6, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    tiles.push_back(image);
  }
  cv::Mat sheet;
  cv::hconcat(tiles, sheet);
  return sheet;
}

void runHull(const GlobalOptions& global, const HullCli& cli) {
  const io::Sequence sequence = io::Sequence::open(cli.sequence);
  const carve::Observation observation = carve::observe(sequence, cli.voxel, carve::parseForegroundSource(cli.foreground));
  const gpu::Backend backend = openBackend(global);
  auto carver = carve::createVoxelCarver(backend);
  carve::HullCarver carving(*carver, sequence.cameras(), observation);
  const Stopwatch watch;
  const carve::CarveResult hull = carving.carveFrame(sequence, cli.frame);
  const double ms = watch.seconds() * 1e3;
  if (hull.overflow) throw Error("the hull overflowed its buffers: use a bigger --voxel or a smaller capture volume");
  carve::writePly(cli.output, observation.grid, hull.voxels);
  std::string iou;
  if (sequence.hasMasks()) {
    for (std::size_t c = 0; c < sequence.cameras().size(); ++c)
      iou += fmt::format("{}{:.3f}", iou.empty() ? "" : ",",
                         intersectionOverUnion(carve::hullSilhouette(observation.grid, hull.voxels, sequence.cameras()[c]),
                                               sequence.mask(static_cast<int>(c), cli.frame)));
  }
  if (!cli.overlay.empty() && !cv::imwrite(cli.overlay, overlayPicture(sequence, observation, hull, cli.frame)))
    throw Error(fmt::format("{}: cannot write", cli.overlay));
  fmt::print("hull frame={} voxels={} voxel_m={:g} layout={} cameras={} backend={} ms={:.1f}{}\n", cli.frame, hull.voxels.size(),
             cli.voxel, sequence.layout(), sequence.cameras().size(), carver->name(), ms,
             iou.empty() ? "" : " mask_iou=" + iou);
  fmt::print("foreground: {}\n", observation.foreground);
}

struct Timing {
  double median_ms = 0, device_ms = 0;
  std::size_t voxels = 0, repeats = 0;
  std::vector<StageTiming> stages;  // each device stage's median, in the carver's order
};

Timing timeCarver(carve::VoxelCarver& carver, double seconds) {
  carver.run();  // warm
  std::vector<double> wall, device;
  std::vector<std::string> names;
  std::map<std::string, std::vector<double>> stage_ms;
  std::size_t voxels = 0;
  const Stopwatch total;
  while (wall.size() < 5 || total.seconds() < seconds) {
    const Stopwatch watch;
    voxels = carver.run().voxels.size();
    wall.push_back(watch.seconds() * 1e3);
    const auto timings = carver.timings();
    double sum = 0;
    for (const StageTiming& stage : timings) {
      if (!stage_ms.count(stage.name)) names.push_back(stage.name);
      stage_ms[stage.name].push_back(stage.ms);
      sum += stage.ms;
    }
    device.push_back(timings.empty() ? wall.back() : sum);
  }
  Timing timing{median(wall), median(device), voxels, wall.size(), {}};
  for (const std::string& name : names) timing.stages.push_back({name, median(stage_ms[name])});
  return timing;
}

void runBenchHull(const GlobalOptions& global, const HullCli& cli) {
  const io::Sequence sequence = io::Sequence::open(cli.sequence);
  carve::Observation observation = carve::observe(sequence, cli.voxel, carve::parseForegroundSource(cli.foreground));
  observation.follow = cli.follow;
  carve::CarveCpu cpu;
  carve::HullCarver carving(cpu, sequence.cameras(), observation);
  if (cli.follow > 0 && cli.frame > 0) carving.carveFrame(sequence, cli.frame - 1);  // where the subject was
  carving.carveFrame(sequence, cli.frame);  // packs this frame's inputs (on the box when following)
  const Eigen::Vector3d carved = carving.lastGrid().coarse.cast<double>() * carving.lastGrid().coarseSize();
  nlohmann::json report = {{"bench", "carve"},
                           {"sequence", cli.sequence},
                           {"frame", cli.frame},
                           {"cameras", sequence.cameras().size()},
                           {"voxel_m", cli.voxel},
                           {"levels", observation.grid.levels},
                           {"follow_m", cli.follow},
                           {"carved_volume_m", {carved.x(), carved.y(), carved.z()}},
                           {"foreground", observation.foreground}};
  const Timing cpu_timing = timeCarver(cpu, cli.seconds);
  report["cpu"] = {{"median_ms", cpu_timing.median_ms}, {"voxels", cpu_timing.voxels}, {"runs", cpu_timing.repeats}};
  std::optional<Timing> vulkan_timing, dispatch_timing;
  try {
    const gpu::Backend backend = gpu::Backend::open(gpu::BackendKind::kVulkan, contextOptions(global));
    carve::CarveVulkan vulkan(backend.context());
    vulkan.setInputs(cpu.params(), cpu.cameras(), cpu.pixels(), cpu.background());
    vulkan_timing = timeCarver(vulkan, cli.seconds);
    // Then where the device time goes, dispatch by dispatch (a second timing: the timestamps
    // between dispatches are not free).
    vulkan.timeEachDispatch(true);
    dispatch_timing = timeCarver(vulkan, std::min(cli.seconds, 1.0));
    nlohmann::ordered_json dispatches = nlohmann::ordered_json::object();
    for (const StageTiming& stage : dispatch_timing->stages) dispatches[stage.name] = stage.ms;
    report["vulkan"] = {{"median_ms", vulkan_timing->median_ms},
                        {"device_ms", vulkan_timing->device_ms},
                        {"voxels", vulkan_timing->voxels},
                        {"runs", vulkan_timing->repeats},
                        {"dispatches_per_frame", vulkan.dispatchesPerFrame()},
                        {"device_ms_per_dispatch", dispatches},
                        {"device", backend.context()->info().name}};
    report["cpu_over_vulkan_ms"] = cpu_timing.median_ms / vulkan_timing->median_ms;
  } catch (const gpu::Unavailable& e) {
    report["vulkan"] = {{"unavailable", e.what()}};
  }
  if (cli.json) {
    fmt::print("{}\n", report.dump());
    return;
  }
  fmt::print("carve: {} cameras, {} m voxels, {} levels, frame {}, {:.2f} x {:.2f} x {:.2f} m carved{} ({})\n",
             sequence.cameras().size(), cli.voxel, observation.grid.levels, cli.frame, carved.x(), carved.y(), carved.z(),
             cli.follow > 0 ? " (following the subject)" : "", observation.foreground);
  fmt::print("  cpu     {:>9.2f} ms per frame  {} voxels  ({} runs)\n", cpu_timing.median_ms, cpu_timing.voxels, cpu_timing.repeats);
  if (vulkan_timing) {
    fmt::print("  vulkan  {:>9.2f} ms per frame  {} voxels  ({:.2f} ms on the device, {} dispatches, {} runs)\n",
               vulkan_timing->median_ms, vulkan_timing->voxels, vulkan_timing->device_ms,
               report["vulkan"]["dispatches_per_frame"].get<int>(), vulkan_timing->repeats);
    std::string split;
    for (const StageTiming& stage : dispatch_timing->stages) split += fmt::format("{}{} {:.2f}", split.empty() ? "" : ", ", stage.name, stage.ms);
    fmt::print("          device ms per dispatch (medians, timed apart): {}\n", split);
  } else {
    fmt::print("  vulkan  unavailable: {}\n", report["vulkan"]["unavailable"].get<std::string>());
  }
}

void addCommonOptions(CLI::App* command, HullCli& cli) {
  command->add_option("SEQ", cli.sequence, "Sequence folder (pirouette/EasyMocap, PARSEC or Pose2Sim layout)")
      ->required()
      ->check(CLI::ExistingDirectory);
  command->add_option("--frame", cli.frame, "Frame index")->check(CLI::NonNegativeNumber)->capture_default_str();
  command->add_option("--voxel", cli.voxel, "Finest voxel size (m)")->check(CLI::Range(0.002, 0.5))->capture_default_str();
  command->add_option("--foreground", cli.foreground,
                      "auto (PARSEC: its FG masks; else background frames, else a temporal median), silhouettes, background")
      ->check(CLI::IsMember({"auto", "silhouettes", "background"}))
      ->capture_default_str();
}

}  // namespace

void addHullCommand(CLI::App& app, const GlobalOptions& options) {
  auto cli = std::make_shared<HullCli>();
  auto* hull = app.add_subcommand("hull", "One frame's colour visual hull as a PLY point cloud");
  addCommonOptions(hull, *cli);
  hull->add_option("-o,--output", cli->output, "PLY file to write")->required();
  hull->add_option("--overlay", cli->overlay, "PNG: the hull's silhouette over every camera's image");
  hull->callback([&options, cli] { runHull(options, *cli); });
}

void addBenchHullCommand(CLI::App& bench, const GlobalOptions& options) {
  auto cli = std::make_shared<HullCli>();
  auto* hull = bench.add_subcommand("hull", "The carve pass (background test + hierarchical hull) on both backends");
  addCommonOptions(hull, *cli);
  hull->add_option("--seconds", cli->seconds, "Minimum measuring time per backend")->check(CLI::PositiveNumber)->capture_default_str();
  hull->add_flag("--json", cli->json, "One JSON object on stdout");
  hull->add_option("--follow", cli->follow,
                   "Time the box this wide (m) that follows the subject, placed from the frame before (0: the whole volume)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  hull->callback([&options, cli] { runBenchHull(options, *cli); });
}

}  // namespace pirouette::app
