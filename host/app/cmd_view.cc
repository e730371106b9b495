// `pirouette view SEQ [TRACK_DIR]`: the viewer (host/app/viewer/). The picture — the cameras
// with the tracked (magenta) and ground-truth (green) skeletons and the model blobs, a 3-D view
// of the hull's voxels, the skeletons and the camera frusta, a timeline with the error curve —
// is composed on the CPU and shown in a GLFW window through one OpenGL texture. `--snapshot`
// writes that picture for one frame and exits: through the window's own drawing (a hidden
// window, an off-screen framebuffer, the pixels read back) when a display is named, else
// straight from the CPU, which needs no display at all; the pixels are the same. `--overlay`
// writes the cameras with the skeleton drawn, every frame, as a video.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <unistd.h>

#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/videoio.hpp>
#include <spdlog/spdlog.h>

#include "app/commands.h"
#include "app/frame_range.h"
#include "app/viewer/recording.h"
#include "app/viewer/scene.h"
#include "core/error.h"
#include "core/progress.h"
#include "core/timer.h"
#ifdef PIROUETTE_HAVE_GLFW
#include "app/viewer/window.h"
#endif

namespace pirouette::app {
namespace {
namespace fs = std::filesystem;

struct ViewCli {
  std::string sequence, track, snapshot, overlay, size, frames, foreground = "auto";
  int frame = -1;  // -1: the first tracked frame (or 0)
  double voxel = 0.02;
  bool no_voxels = false;
};

cv::Size parseSize(const std::string& text) {
  int w = 0, h = 0;
  char x = 0, rest = 0;
  if (std::sscanf(text.c_str(), "%d%c%d%c", &w, &x, &h, &rest) != 3 || (x != 'x' && x != 'X') || w <= 0 || h <= 0)
    throw Error(fmt::format("--size {}: expected WxH, e.g. 1280x720", text));
  return {w, h};
}

std::string lowerExtension(const fs::path& path) {
  std::string ext = path.extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ext;
}

// Refuses an output whose folder does not exist or is not writable, before any long work.
void checkWritable(const fs::path& path, const std::string& option) {
  const fs::path folder = path.parent_path().empty() ? fs::path(".") : path.parent_path();
  if (!fs::is_directory(folder)) throw Error(fmt::format("{} {}: cannot write: no folder {}", option, path.string(), folder.string()));
  if (fs::is_directory(path)) throw Error(fmt::format("{} {}: cannot write: it is a folder", option, path.string()));
  if (::access(folder.c_str(), W_OK) != 0) throw Error(fmt::format("{} {}: cannot write into {}", option, path.string(), folder.string()));
}

void writeImage(const fs::path& path, const cv::Mat& picture) {
  bool written = false;
  try {
    written = cv::imwrite(path.string(), picture);
  } catch (const cv::Exception&) {
    written = false;
  }
  if (!written) throw Error(fmt::format("{}: cannot write", path.string()));
}

std::unique_ptr<carve::VoxelCarver> carverFor(const gpu::Backend& backend, bool no_voxels) {
  return no_voxels ? nullptr : carve::createVoxelCarver(backend);
}

void runSnapshot(const ViewCli& cli, viewer::Recording& recording) {
  const int frame = cli.frame >= 0 ? cli.frame : recording.firstFrame();
  const cv::Size size = cli.size.empty() ? cv::Size(1280, 720) : parseSize(cli.size);
  const viewer::Layout layout = viewer::layoutFor(recording.info(), size);
  const viewer::FrameData data = recording.frame(frame);
  cv::Mat picture = viewer::compose(recording.info(), recording.timeline(), data, viewer::fitOrbit(recording.info(), layout.view3d.size()), layout);
  std::string via = "cpu";
#ifdef PIROUETTE_HAVE_GLFW
  if (viewer::displayNamed()) {
    viewer::Window window("pirouette view (snapshot)", size, /*visible=*/false);
    picture = window.render(picture);
    via = "opengl";
  }
#endif
  writeImage(cli.snapshot, picture);
  fmt::print("view snapshot={} frame={} size={}x{} via={} voxels={} tiles={}\n", cli.snapshot, frame, size.width, size.height, via,
             data.voxels.size(), viewer::describeTiles(recording.info(), layout));
}

void runOverlay(const ViewCli& cli, viewer::Recording& recording) {
  const std::string ext = lowerExtension(cli.overlay);
  int fourcc = 0;
  if (ext == ".mp4")
    fourcc = cv::VideoWriter::fourcc('m', 'p', '4', 'v');
  else if (ext == ".avi")
    fourcc = cv::VideoWriter::fourcc('M', 'J', 'P', 'G');
  else
    throw Error(fmt::format("--overlay {}: expected a .mp4 (MPEG-4 part 2) or .avi (Motion JPEG) file", cli.overlay));
  const viewer::SceneInfo& info = recording.info();
  std::vector<int> frames = recording.frames();
  if (!cli.frames.empty()) {
    const auto [first, end] = frameRange(cli.frames, info.frames);
    std::erase_if(frames, [&](int f) { return f < first || f >= end; });
  }
  if (frames.empty()) throw Error("--overlay: no frames to write");
  cv::Size size;
  if (!cli.size.empty()) {
    size = parseSize(cli.size);
  } else {  // the cameras at their own size, in a near-square grid
    const int n = static_cast<int>(info.cameras.size());
    const int cols = static_cast<int>(std::ceil(std::sqrt(double(n)))), rows = (n + cols - 1) / cols;
    size = {cols * info.cameras.front().width, rows * info.cameras.front().height};
  }
  size.width += size.width % 2;  // codecs want even sizes
  size.height += size.height % 2;
  const viewer::Layout layout = viewer::layoutFor(info, size, {.view3d = false, .timeline = false});
  cv::VideoWriter writer;
  for (const int api : {int(cv::CAP_FFMPEG), int(cv::CAP_ANY)}) {
    try {
      if (writer.open(cli.overlay, api, fourcc, info.fps, size, true)) break;
    } catch (const cv::Exception&) {
    }
  }
  if (!writer.isOpened()) throw Error(fmt::format("--overlay {}: cannot write (OpenCV could not open a {} writer)", cli.overlay, ext));
  const Stopwatch watch;
  Progress progress("overlay", static_cast<long long>(frames.size()));
  for (std::size_t i = 0; i < frames.size(); ++i) {
    writer.write(viewer::compose(info, recording.timeline(), recording.frame(frames[i], false), viewer::Orbit(), layout));
    progress.update(static_cast<long long>(i + 1));
  }
  writer.release();
  if (!fs::exists(cli.overlay) || fs::file_size(cli.overlay) == 0) throw Error(fmt::format("--overlay {}: cannot write", cli.overlay));
  fmt::print("view overlay={} frames={} size={}x{} fps={:g} codec={} seconds={:.1f}\n", cli.overlay, frames.size(), size.width, size.height,
             info.fps, ext == ".mp4" ? "mp4v" : "MJPG", watch.seconds());
}

// Refuses the interactive viewer where no window can open, before loading anything.
void checkWindow() {
#ifdef PIROUETTE_HAVE_GLFW
  if (!viewer::displayNamed()) throw Error("no display (DISPLAY is not set): use --snapshot FILE.png to render off-screen");
#else
  throw Error("this pirouette was built without GLFW (libglfw3-dev): only --snapshot and --overlay work");
#endif
}

void runWindow(const ViewCli& cli, viewer::Recording& recording) {
#ifdef PIROUETTE_HAVE_GLFW
  const cv::Size size = cli.size.empty() ? cv::Size(1280, 720) : parseSize(cli.size);
  viewer::layoutFor(recording.info(), size);  // refuses a size too small before opening
  viewer::Viewer viewer(recording.info(), size, fmt::format("pirouette view {}", recording.info().title));
  const int last = recording.info().frames - 1;
  int frame = cli.frame >= 0 ? cli.frame : recording.firstFrame();
  bool playing = false;
  viewer::Viewer::Command command = viewer.show(recording.frame(frame), recording.timeline());
  for (;;) {
    if (command.quit) return;
    if (command.toggle_play) playing = !playing;
    int next = frame;
    if (command.seek) next = *command.seek;
    next += command.step;
    const bool navigated = command.seek || command.step != 0;
    if (playing && !navigated && !command.toggle_play) next = frame + 1;
    if (next > last) next = last, playing = false;
    next = std::max(0, next);
    if (next != frame) {
      frame = next;
      spdlog::debug("view: frame {}{}", frame, playing ? " (playing)" : "");
      command = viewer.show(recording.frame(frame), recording.timeline(), playing ? 1.0 / recording.info().fps : 0.0);
    } else {
      command = viewer.wait(playing ? 1.0 / recording.info().fps : 0.5);
    }
  }
#else
  (void)cli;
  (void)recording;
  throw Error("this pirouette was built without GLFW (libglfw3-dev): only --snapshot and --overlay work");
#endif
}

void runView(const GlobalOptions& global, const ViewCli& cli) {
  if (!fs::is_directory(cli.sequence)) throw Error(fmt::format("{}: no such sequence folder", cli.sequence));
  if (!cli.snapshot.empty()) {
    const std::string ext = lowerExtension(cli.snapshot);
    if (ext != ".png" && ext != ".jpg" && ext != ".jpeg") throw Error(fmt::format("--snapshot {}: expected a .png (or .jpg) file", cli.snapshot));
    checkWritable(cli.snapshot, "--snapshot");
  }
  if (!cli.overlay.empty()) checkWritable(cli.overlay, "--overlay");
  if (!cli.size.empty()) viewer::checkPictureSize(parseSize(cli.size), {.view3d = cli.overlay.empty() || !cli.snapshot.empty(),
                                                                        .timeline = cli.overlay.empty() || !cli.snapshot.empty()});
  if (cli.snapshot.empty() && cli.overlay.empty()) checkWindow();
  const bool overlay_only = !cli.overlay.empty() && cli.snapshot.empty();
  const gpu::Backend backend = overlay_only || cli.no_voxels ? gpu::Backend::cpu() : openBackend(global);
  viewer::Recording recording({cli.sequence, cli.track, cli.voxel, cli.foreground}, carverFor(backend, overlay_only || cli.no_voxels));
  if (cli.frame >= recording.info().frames)
    throw Error(fmt::format("--frame {}: the sequence has {} frames (0..{})", cli.frame, recording.info().frames, recording.info().frames - 1));
  if (!cli.overlay.empty() && !recording.hasTrack()) spdlog::info("no TRACK_DIR: the overlay shows the ground truth (when there is one)");
  if (!cli.snapshot.empty()) runSnapshot(cli, recording);
  if (!cli.overlay.empty()) runOverlay(cli, recording);
  if (cli.snapshot.empty() && cli.overlay.empty()) runWindow(cli, recording);
}

}  // namespace

void addViewCommand(CLI::App& app, const GlobalOptions& global) {
  auto cli = std::make_shared<ViewCli>();
  CLI::App* view = app.add_subcommand("view", "Watch a sequence and a tracking run: cameras, 3-D view, timeline (GLFW window)");
  view->add_option("SEQ", cli->sequence, "Sequence folder (pirouette/EasyMocap, PARSEC or Pose2Sim)")->required();
  view->add_option("TRACK_DIR", cli->track, "Output folder of `pirouette track` (track.jsonl, run.json, appearance.txt)");
  view->add_option("--snapshot", cli->snapshot, "Write the picture of one frame to this PNG and exit (no display needed)");
  view->add_option("--frame", cli->frame, "Frame to show first or to snapshot (default: the first tracked frame)")
      ->check(CLI::NonNegativeNumber);
  view->add_option("--size", cli->size, "Window / snapshot size WxH (default 1280x720); overlay: default the cameras' own size");
  view->add_option("--overlay", cli->overlay, "Write the cameras with the skeleton drawn, every frame, as a video (.mp4: mp4v, .avi: MJPG)");
  view->add_option("--frames", cli->frames, "A:B: the overlay's frames (default: the tracked frames, or all)");
  view->add_option("--voxel", cli->voxel, "Voxel size of the 3-D view's hull (m)")->check(CLI::Range(0.002, 0.5))->capture_default_str();
  view->add_option("--foreground", cli->foreground, "auto | silhouettes | background (as `pirouette hull`)")
      ->check(CLI::IsMember({"auto", "silhouettes", "background"}))
      ->capture_default_str();
  view->add_flag("--no-voxels", cli->no_voxels, "Do not carve the hull for the 3-D view");
  view->callback([cli, &global] { runView(global, *cli); });
}

}  // namespace pirouette::app
