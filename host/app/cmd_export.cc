// `pirouette export TRACK_DIR --trc OUT.trc`: a tracking run's joint trajectories for
// biomechanics tools — TRC (io/trc.h: OpenSim's marker format, metres, Y up), from the run's
// joints3d.csv at the run's frame rate (run.json). `pirouette track` writes the same file as
// poses.trc; this is for runs made before it did, or to write it elsewhere.
#include <filesystem>
#include <memory>
#include <string>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "app/commands.h"
#include "core/error.h"
#include "core/text_lines.h"
#include "io/track_output.h"
#include "io/trc.h"

namespace pirouette::app {
namespace {
namespace fs = std::filesystem;

struct ExportCli {
  std::string track, trc;
  double fps = 0;  // 0: run.json's
};

double runFps(const fs::path& track) {
  const fs::path run = track / "run.json";
  if (!fs::exists(run)) {
    spdlog::warn("{}: none; the frame rate is taken as 30 fps (give --fps)", run.string());
    return 30.0;
  }
  try {
    const nlohmann::json json = nlohmann::json::parse(readTextFile(run));
    const double fps = json.at("fps").get<double>();
    if (!(fps > 0)) throw Error(fmt::format("{}: fps {} is not positive", run.string(), fps));
    return fps;
  } catch (const nlohmann::json::exception& e) {
    throw Error(fmt::format("{}: {}", run.string(), e.what()));
  }
}

void runExport(const ExportCli& cli) {
  const fs::path track = cli.track;
  if (!fs::is_directory(track)) throw Error(fmt::format("{}: no such folder (expected a `pirouette track` output)", cli.track));
  const fs::path joints = track / "joints3d.csv";
  if (!fs::exists(joints)) throw Error(fmt::format("{}: no joints3d.csv (not a `pirouette track` output)", cli.track));
  if (cli.trc.empty()) throw Error("nothing to export: give --trc OUT.trc");
  const fs::path out = cli.trc;
  const fs::path folder = out.parent_path().empty() ? fs::path(".") : out.parent_path();
  if (!fs::is_directory(folder)) throw Error(fmt::format("--trc {}: cannot write: no folder {}", cli.trc, folder.string()));
  const double fps = cli.fps > 0 ? cli.fps : runFps(track);
  const io::JointTable table = io::readJoints(joints);
  if (table.frames.empty()) throw Error(fmt::format("{}: no frames", joints.string()));
  io::writeTrc(out, fps, table.names, io::trcFrames(table));
  fmt::print("export trc={} frames={} markers={} fps={:g} units=m axes=Y-up\n", cli.trc, table.frames.size(), table.names.size(), fps);
}

}  // namespace

void addExportCommand(CLI::App& app, const GlobalOptions&) {
  auto cli = std::make_shared<ExportCli>();
  CLI::App* command = app.add_subcommand("export", "Export a tracking run's joint trajectories (TRC for OpenSim and biomechanics tools)");
  command->add_option("TRACK_DIR", cli->track, "Output folder of `pirouette track` (joints3d.csv, run.json)")->required();
  command->add_option("--trc", cli->trc, "TRC file to write (metres, Y up: OpenSim's axes)")->required();
  command->add_option("--fps", cli->fps, "Frame rate (default: run.json's)")->check(CLI::PositiveNumber);
  command->callback([cli] { runExport(*cli); });
}

}  // namespace pirouette::app
