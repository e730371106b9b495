// `pirouette bvh info FILE` and `pirouette bvh retarget FILE -o OUT.bvh`: motion capture in,
// the body model's motion out.
#include <algorithm>
#include <cmath>
#include <fstream>
#include <memory>
#include <optional>
#include <vector>

#include <fmt/format.h>
#include <fmt/os.h>

#include "app/bvh_input.h"
#include "app/commands.h"
#include "body/body_model.h"
#include "body/bvh.h"
#include "body/retarget.h"
#include "body/skeleton_map.h"
#include "core/error.h"
#include "core/progress.h"

namespace pirouette::app {
namespace {

void runInfo(const BvhInputOptions& input) {
  const body::BvhMotion motion = readInput(input);
  fmt::print("file         {}\n", input.file);
  fmt::print("joints       {} ({} End Sites)\n", motion.joints.size(),
             std::count_if(motion.joints.begin(), motion.joints.end(), [](const auto& j) { return j.end_site.has_value(); }));
  fmt::print("channels     {} per frame\n", motion.channel_count);
  fmt::print("frames       {} at {:.6f} s ({:.2f} fps), {:.2f} s\n", motion.frameCount(), motion.frame_time,
             1.0 / motion.frame_time, motion.frameCount() * motion.frame_time);
  try {
    const ResolvedSkeleton skeleton = resolveSkeleton(input, motion);
    const double units = input.units.empty() ? body::detectUnits(motion, *skeleton.map) : body::parseUnits(input.units);
    fmt::print("convention   {}\n", skeleton.map->name);
    fmt::print("units        {} ({} m per unit){}\n", body::unitName(units), units, input.units.empty() ? ", detected" : "");
    if (motion.frameCount() > 0) {
      const int root = 0;
      Eigen::Vector3d low = Eigen::Vector3d::Constant(INFINITY), high = -low;
      for (int f = 0; f < motion.frameCount(); ++f) {
        const Eigen::Vector3d p = units * (skeleton.map->axes * body::bvhGlobalTransforms(motion, f)[root].translation());
        low = low.cwiseMin(p);
        high = high.cwiseMax(p);
      }
      fmt::print("root extent  x {:.2f}..{:.2f}  y {:.2f}..{:.2f}  z {:.2f}..{:.2f} m (world, Z up)\n", low.x(), high.x(),
                 low.y(), high.y(), low.z(), high.z());
    }
  } catch (const Error& e) {
    fmt::print("convention   unknown ({})\n", e.what());
  }
  fmt::print("joint list  ");
  for (const auto& joint : motion.joints) {
    fmt::print(" {}[", joint.name);
    for (std::size_t c = 0; c < joint.channels.size(); ++c) fmt::print("{}{}", c ? " " : "", body::toString(joint.channels[c]));
    fmt::print("]");
  }
  fmt::print("\n");
}

struct RetargetCliOptions {
  BvhInputOptions input;
  std::string output;
  std::optional<double> fps;
  int start = 0;
  std::string csv;
  std::string residuals;
  std::string body;  // body model file; empty: the built-in one
};

double percentile(std::vector<double> values, double p) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const std::size_t index = std::min(values.size() - 1, static_cast<std::size_t>(std::ceil(p * values.size())) - 1);
  return values[index];
}

void runRetarget(const RetargetCliOptions& cli) {
  const body::BvhMotion motion = readInput(cli.input);
  const ResolvedSkeleton skeleton = resolveSkeleton(cli.input, motion);
  body::RetargetOptions options;
  options.map = skeleton.map;
  options.fps = cli.fps;
  options.start_frame = cli.start;
  if (!cli.input.units.empty()) options.units = body::parseUnits(cli.input.units);
  if (cli.start >= motion.frameCount()) throw Error(fmt::format("--start {}: the take has {} frames", cli.start, motion.frameCount()));
  std::unique_ptr<Progress> bar;
  options.progress = [&bar](int done, int total) {
    if (!bar) bar = std::make_unique<Progress>("retarget", total);
    bar->update(done);
  };
  const body::BodyModel model = cli.body.empty() ? body::BodyModel::builtin() : body::BodyModel::load(cli.body);
  const body::Retargeted result = body::retarget(motion, model, options);

  body::writeBvh(body::modelToBvh(result.subject, result.poses, result.fps), cli.output);
  if (!cli.csv.empty()) {
    auto out = fmt::output_file(cli.csv);
    out.print("frame,joint,x,y,z\n");
    for (std::size_t f = 0; f < result.truth.size(); ++f) {
      for (std::size_t i = 0; i < result.points.size(); ++i) {
        const auto& p = result.truth[f][i];
        out.print("{},{},{:.6f},{:.6f},{:.6f}\n", f, result.point_names[i], p.x(), p.y(), p.z());
      }
    }
  }
  std::vector<double> all;
  std::optional<fmt::ostream> residual_file;
  if (!cli.residuals.empty()) {
    residual_file.emplace(fmt::output_file(cli.residuals));
    residual_file->print("frame,mean_mm,max_mm");
    for (const auto& name : result.point_names) residual_file->print(",{}_mm", name);
    residual_file->print("\n");
  }
  for (std::size_t f = 0; f < result.residuals.size(); ++f) {
    const auto& r = result.residuals[f];
    double sum = 0.0, worst = 0.0;
    for (const double d : r) {
      all.push_back(d * 1e3);
      sum += d;
      worst = std::max(worst, d);
    }
    if (residual_file) {
      residual_file->print("{},{:.3f},{:.3f}", f, 1e3 * sum / r.size(), 1e3 * worst);
      for (const double d : r) residual_file->print(",{:.3f}", 1e3 * d);
      residual_file->print("\n");
    }
  }
  double mean = 0.0;
  for (const double d : all) mean += d / all.size();
  fmt::print("convention={} units={} frames={} fps={:g} points={}\n", result.convention, body::unitName(result.units),
             result.poses.size(), result.fps, result.points.size());
  fmt::print("residual_mm mean={:.2f} p95={:.2f} max={:.2f}\n", mean, percentile(all, 0.95),
             all.empty() ? 0.0 : *std::max_element(all.begin(), all.end()));
}

}  // namespace

void addBvhCommand(CLI::App& app, const GlobalOptions&) {
  auto* bvh = app.add_subcommand("bvh", "Motion capture files: inspect, retarget onto the body model");
  bvh->require_subcommand(1);

  auto info_options = std::make_shared<BvhInputOptions>();
  auto* info = bvh->add_subcommand("info", "Joints, channels, frames, frame time, convention, units, extent");
  addInputOptions(info, *info_options);
  info->callback([info_options] { runInfo(*info_options); });

  auto retarget_options = std::make_shared<RetargetCliOptions>();
  auto* retarget = bvh->add_subcommand("retarget", "Fit the body model to every frame; write its motion as BVH");
  addInputOptions(retarget, retarget_options->input);
  retarget->add_option("-o,--output", retarget_options->output, "Output BVH (the model's skeleton)")->required();
  retarget->add_option("--fps", retarget_options->fps, "Output frame rate (default: the take's)")->check(CLI::PositiveNumber);
  retarget->add_option("--start", retarget_options->start, "First frame of the take to use")->check(CLI::NonNegativeNumber);
  retarget->add_option("--csv", retarget_options->csv, "Ground-truth joints (frame,joint,x,y,z; m, Z up)");
  retarget->add_option("--residuals", retarget_options->residuals, "Per-frame fit residuals (frame,mean_mm,max_mm, then one column per point)");
  retarget->add_option("--body", retarget_options->body, "Body model file (default: the built-in assets/body/default.body)")
      ->check(CLI::ExistingFile);
  retarget->callback([retarget_options] { runRetarget(*retarget_options); });
}

}  // namespace pirouette::app
