// `pirouette track SEQ --model MODEL -o OUT/`: the tracker over a recorded sequence — per frame
// the colour visual hull (carve), blob EM and the particle filter — writing track.jsonl,
// joints3d.csv and poses.bvh as the frames come (io/track_output.h), and the learned
// appearance model.
// `pirouette track --live SOURCES… --calib DIR --model MODEL -o OUT/`: the same over cameras,
// videos or image folders as they come (io/live_source.h), with the empty scene learned first,
// stale frame sets dropped, the poses streamed, and Ctrl-C ending the run with every file whole.
#include <algorithm>
#include <atomic>
#include <csignal>
#include <filesystem>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "app/commands.h"
#include "app/track_session.h"
#include "core/error.h"
#include "io/frame_sync.h"
#include "io/live_source.h"
#include "io/pose_stream.h"
#ifdef PIROUETTE_HAVE_GLFW
#include "app/viewer/window.h"
#include "body/kinematics.h"
#endif

namespace pirouette::app {
namespace {
namespace fs = std::filesystem;

struct TrackCli {
  std::string sequence, model, output, frames, appearance, foreground = "auto";
  std::string filter = "vlmm";
  int particles = 0;  // 0: the filter's default
  double voxel = 0.02;
  double follow = TrackSessionOptions().follow;
  int em_iterations = tracking::ObserverOptions().em_iterations;
  int em_block = tracking::ObserverOptions().fit_block;
  int starts_stride = tracking::ObserverOptions().starts_stride;
  int coarse_stride = tracking::ObserverOptions().coarse_stride;
  int coarse_iterations = tracking::ObserverOptions().coarse_iterations;
  int hypotheses = tracking::TrackerOptions().hypotheses;
  int search_keep = tracking::ObserverOptions().search_keep;
  int search_prune_after = tracking::ObserverOptions().search_prune_after;
  int search_stride = tracking::ObserverOptions().search_stride;
  int search_starts_stride = tracking::ObserverOptions().search_starts_stride;
  int search_refine = tracking::TrackerOptions().refine_starts;
  double max_divergence = tracking::ObserverOptions().max_divergence;
  double lost_gain = tracking::ObserverOptions().lost_gain;
  bool refine = tracking::TrackerOptions().refine_estimate;
  bool limb_search = tracking::TrackerOptions().limb_search;
  std::string refine_geometry = tracking::TrackerOptions().refine_layout_geometry ? "layout" : "learned";
  tracking::RefineOptions refine_options;  // --ghost-sigma, --silhouette-*
  tracking::PropagationOptions propagation;  // --attenuation, --density-exponent, --velocity-pull
  bool force = false;
  // --live
  std::vector<std::string> live;
  std::string calib, background, stream;
  int background_frames = 10;
  bool realtime = true;
  double fps = 0;
  int queue = 2;
  int throttle_ms = 0;
  bool view = false;
};

TrackSessionOptions sessionOptions(const GlobalOptions& global, const TrackCli& cli) {
  TrackSessionOptions options;
  options.sequence = cli.sequence;
  options.model = cli.model;
  options.appearance = cli.appearance;
  options.foreground = cli.foreground;
  options.follow = cli.follow;
  options.tracker.filter = tracking::parseFilterKind(cli.filter);
  options.tracker.particles = cli.particles > 0 ? cli.particles : defaultParticles(options.tracker.filter);
  options.tracker.observation.voxel = cli.voxel;
  options.tracker.observation.em_iterations = cli.em_iterations;
  options.tracker.observation.fit_block = cli.em_block;
  options.tracker.observation.starts_stride = cli.starts_stride;
  options.tracker.observation.coarse_stride = cli.coarse_stride;
  options.tracker.observation.coarse_iterations = cli.coarse_iterations;
  options.tracker.hypotheses = cli.hypotheses;
  options.tracker.observation.search_keep = cli.search_keep;
  options.tracker.observation.search_prune_after = cli.search_prune_after;
  options.tracker.observation.search_stride = cli.search_stride;
  options.tracker.observation.search_starts_stride = cli.search_starts_stride;
  options.tracker.refine_starts = cli.search_refine;
  options.tracker.observation.max_divergence = cli.max_divergence;
  options.tracker.observation.lost_gain = cli.lost_gain;
  options.tracker.refine_estimate = cli.refine;
  options.tracker.limb_search = cli.limb_search;
  options.tracker.refine_layout_geometry = cli.refine_geometry == "layout";
  options.tracker.refine = cli.refine_options;
  options.tracker.propagation = cli.propagation;
  options.tracker.seed = global.seed;
  return options;
}

std::string summaryLine(const TrackCli& cli, int particles, const TrackSummary& summary) {
  return fmt::format("track frames={} filter={} particles={} lost_frames={} recoveries={} particle_evals={:.0f} fps={:.1f} backend={}",
                     summary.frames, cli.filter, particles, summary.lost, summary.recoveries, summary.particle_evals, summary.fps,
                     summary.backend);
}

// --view: the viewer's window fed one frame at a time as the frames are tracked — the cameras
// with the tracked skeleton and the model blobs, the 3-D view of the frame's hull with the
// observed blobs, the timeline of tracked and lost frames. Closing the window ends the run
// (every file written, as at the end of the frames).
FrameHook viewerHook(TrackSession& session, int frames, const std::string& title) {
#ifdef PIROUETTE_HAVE_GLFW
  if (!viewer::displayNamed())
    throw Error("--view: no display to open the window on (DISPLAY or WAYLAND_DISPLAY); `pirouette view` draws "
                "snapshots of a finished run without one");
  auto view = std::make_shared<viewer::Viewer>(
      viewer::makeSceneInfo(session.calibration().cameras, session.jointNames(), session.tracker().subject(),
                            session.observation().volume, frames, session.run().fps, title),
      cv::Size(1280, 720), "pirouette track " + title);
  auto timeline = std::make_shared<viewer::Timeline>();
  return [&session, view, timeline](const io::TrackFrame& result, const std::vector<cv::Mat>& images) {
    viewer::FrameData data;
    data.frame = result.frame;
    data.images = images;
    data.tracked = result.joints;
    data.blobs = session.tracker().appearance().place(body::forwardKinematics(session.tracker().subject(), result.pose));
    data.observed = result.observed;
    data.voxels = session.voxels().positions;
    data.voxel_colours = session.voxels().colours;
    data.voxel_size = session.observation().grid.voxel;
    data.status = result.lost ? (result.recovered ? "lost, recovered" : "LOST") : "";
    timeline->tracked_frames.push_back(result.frame);
    if (result.lost) timeline->lost_frames.push_back(result.frame);
    return !view->show(data, *timeline).quit;
  };
#else
  (void)session, (void)frames, (void)title;
  throw Error("--view: this build has no window (GLFW was not found when it was configured: apt-get install libglfw3-dev)");
#endif
}

void runTrack(const GlobalOptions& global, const TrackCli& cli) {
  io::checkOutputFolder(cli.output, cli.force);
  const TrackSessionOptions options = sessionOptions(global, cli);
  TrackSession session(global, options);
  const std::string title = fs::path(cli.sequence).filename().string();
  const FrameHook hook = cli.view ? viewerHook(session, session.sequence().frameCount(), title) : FrameHook();
  const TrackSummary summary = trackInto(session, cli.frames, cli.output, cli.force, hook);
  fmt::print("{}\n", summaryLine(cli, options.tracker.particles, summary));
}

// --- live ---------------------------------------------------------------------------------------

// Set by SIGINT/SIGTERM; the tracking loop looks at it between frame sets. Lock-free, so a
// signal handler may store to it.
std::atomic<bool> g_stop{false};
static_assert(std::atomic<bool>::is_always_lock_free);

void requestStop(int number) {
  g_stop.store(true);
  std::signal(number, SIG_DFL);  // a second Ctrl-C ends the process at once
}

// The empty scene per camera: the plates in DIR/<camera>/ (--background), else the first
// frames of every source.
LiveInput liveInput(const TrackCli& cli, std::vector<std::unique_ptr<io::LiveSource>>& sources, io::Calibration calibration) {
  LiveInput live;
  std::vector<std::vector<cv::Mat>> frames;
  if (!cli.background.empty()) {
    for (const vision::Camera& camera : calibration.cameras) {
      const fs::path folder = fs::path(cli.background) / camera.name;
      if (!fs::is_directory(folder))
        throw Error(fmt::format("--background {}: no folder {} of empty-scene images for camera '{}'", cli.background, folder.string(),
                                camera.name));
      io::LiveSource plates(folder.string());
      if (plates.size() != cv::Size(camera.width, camera.height))
        throw Error(fmt::format("{}: plates are {}x{} but camera '{}' is calibrated for {}x{}", folder.string(), plates.size().width,
                                plates.size().height, camera.name, camera.width, camera.height));
      frames.emplace_back();
      for (cv::Mat plate; plates.read(plate);) frames.back().push_back(plate.clone());
    }
    live.foreground = fmt::format("background model from the empty-scene images in {}", cli.background);
  } else {
    spdlog::info("background capture: the first {} frames of every source are the empty scene", cli.background_frames);
    frames = io::readFrames(sources, cli.background_frames);
    live.foreground = fmt::format("background model from the first {} frames of every source", cli.background_frames);
  }
  for (const std::vector<cv::Mat>& plates : frames) live.backgrounds.push_back(vision::BackgroundModel::learn(plates));
  live.calibration = std::move(calibration);
  return live;
}

nlohmann::json liveProvenance(const TrackCli& cli) {
  return {{"live", cli.live},
          {"realtime", cli.realtime},
          {"queue", cli.queue},
          {"background", cli.background.empty() ? fmt::format("first {} frames", cli.background_frames) : cli.background}};
}

void runLive(const GlobalOptions& global, const TrackCli& cli) {
  io::checkOutputFolder(cli.output, cli.force);
  // The stream first: a port in use is found before the long preparations.
  const std::unique_ptr<io::PoseStream> stream = cli.stream.empty() ? nullptr : io::PoseStream::open(cli.stream);
  io::Calibration calibration = io::openCalibration(cli.calib);
  std::vector<std::unique_ptr<io::LiveSource>> sources = io::openSources(cli.live, calibration);
  const TrackSessionOptions options = sessionOptions(global, cli);
  TrackSession session(global, options, liveInput(cli, sources, std::move(calibration)));

  const bool devices = std::any_of(sources.begin(), sources.end(), [](const auto& s) { return s->isDevice(); });
  io::FrameSync sync(static_cast<int>(sources.size()), devices ? io::FrameSync::Match::kTimestamp : io::FrameSync::Match::kIndex,
                     static_cast<std::size_t>(cli.queue), devices || cli.realtime);
  std::signal(SIGINT, requestStop);
  std::signal(SIGTERM, requestStop);
  LiveTrackOptions live{cli.output, cli.force, liveProvenance(cli), stream.get(), cli.throttle_ms, &g_stop, {}};
  // A live run has no known length: the timeline spans its first minute.
  if (cli.view) live.hook = viewerHook(session, 1800, "live");
  LiveSummary summary;
  {
    io::LiveCapture capture(sources, sync, {cli.realtime, cli.fps});
    summary = trackLiveInto(session, sync, live);
  }
  spdlog::info("live run ended: {}", summary.ended.empty() ? "no frame set came" : summary.ended);
  // With the poses on stdout, the summary goes to stderr so stdout stays JSON lines.
  std::FILE* to = cli.stream == "-" ? stderr : stdout;
  fmt::print(to, "{} dropped={} latency_ms_median={:.1f} latency_ms_p95={:.1f}\n", summaryLine(cli, options.tracker.particles, summary),
             summary.dropped, summary.latency_median_ms, summary.latency_p95_ms);
}

void checkMode(const TrackCli& cli, const CLI::App& track) {
  if (cli.live.empty()) {
    if (cli.sequence.empty()) throw CLI::RequiredError("SEQ or --live SOURCES…");
    for (const char* option : {"--calib", "--background", "--background-frames", "--stream", "--queue", "--realtime", "--fps"})
      if (track.count(option) > 0) throw CLI::ValidationError(option, "applies to --live only");
    return;
  }
  if (!cli.sequence.empty()) throw CLI::ValidationError("--live", "tracks sources, not a sequence: give one or the other");
  if (cli.calib.empty()) throw CLI::RequiredError("--calib (with --live)");
  for (const char* option : {"--frames", "--foreground"})
    if (track.count(option) > 0) throw CLI::ValidationError(option, "applies to recorded sequences only");
  if (track.count("--background") > 0 && track.count("--background-frames") > 0)
    throw CLI::ValidationError("--background", "give --background or --background-frames, not both");
}

}  // namespace

void addTrackCommand(CLI::App& app, const GlobalOptions& global) {
  auto cli = std::make_shared<TrackCli>();
  CLI::App* track = app.add_subcommand("track", "Track the body through a sequence or live sources (hull, blob EM, particle filter)");
  track->add_option("sequence", cli->sequence, "Sequence folder (pirouette/EasyMocap, PARSEC or Pose2Sim)");
  track->add_option("--model", cli->model, "Motion model from `pirouette learn`")->required();
  track->add_option("-o,--output", cli->output, "Output folder (track.jsonl, joints3d.csv, poses.bvh)")->required();
  track->add_option("--filter", cli->filter, "vlmm (paper), condensation or apf (baselines)")->capture_default_str();
  track->add_option("--particles", cli->particles, "Particles (default: vlmm 1000, condensation 5000, apf 1000 x 5 layers)");
  track->add_option("--frames", cli->frames, "A:B tracks frames A..B-1; A: to the end");
  track->add_option("--voxel", cli->voxel, "Visual hull voxel size (m)")->capture_default_str();
  track->add_option("--follow", cli->follow, "Carve a box this wide (m) around the subject instead of the whole capture volume (0: the whole)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  track->add_option("--em-iterations", cli->em_iterations, "Blob EM iterations per frame")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  track->add_option("--em-block", cli->em_block, "Blob EM fits blocks of K x K x K voxels, each as one weighted voxel (1: every voxel)")
      ->check(CLI::Range(1, 8))
      ->capture_default_str();
  track->add_option("--starts-stride", cli->starts_stride,
                    "Blob EM per frame: the --hypotheses starts' iteration before the best is chosen fits every K-th voxel (weight K; 1: every voxel)")
      ->check(CLI::Range(1, 16))
      ->capture_default_str();
  addCoarseFitOptions(track, cli->coarse_stride, cli->coarse_iterations);
  track->add_option("--hypotheses", cli->hypotheses, "Blob EM starts per frame: the last estimate and the clusters the VLMM predicts next")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  track->add_option("--max-divergence", cli->max_divergence,
                    "Failure test: a frame is lost when its chosen start's D_KL(F||G) is above this (blob EM had to pull every start "
                    "this far)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  track->add_option("--lost-gain", cli->lost_gain,
                    "Failure test: a frame is lost when its blob mixture explains the voxels less than this much better than one "
                    "Gaussian (nats per voxel)")
      ->check(CLI::Range(0.0, 100.0))
      ->capture_default_str();
  track->add_option("--search-keep", cli->search_keep,
                    "Searches (frame 0, lost frames): fit every start --search-prune-after EM iterations, then only the best K (0: every start all the way)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  track->add_option("--search-prune-after", cli->search_prune_after, "Searches: EM iterations every start gets before --search-keep")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  track->add_option("--search-stride", cli->search_stride, "Searches: fit every start on every K-th voxel (weight K), then the best on every voxel")
      ->check(CLI::Range(1, 16))
      ->capture_default_str();
  track->add_option("--search-starts-stride", cli->search_starts_stride,
                    "Searches on frames lost while tracking: the --search-prune-after iterations that rank the starts fit every K-th of "
                    "the search's voxels (weight K; 1: the search's voxels)")
      ->check(CLI::Range(1, 16))
      ->capture_default_str();
  track->add_option("--search-refine", cli->search_refine, "Searches: refine the best K starts by articulated EM; the best refined leads (0: none, and a lost frame's tracked pose does not compete)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  track->add_option("--foreground", cli->foreground, "auto | silhouettes | background")->capture_default_str();
  track->add_flag("--refine,!--no-refine", cli->refine,
                  "Refine each frame's estimate by articulated EM on the voxels and move a tenth of the particles onto it "
                  "(default); --no-refine: the estimate is the particles' weighted mean, as in the paper");
  track->add_flag("--limb-search,!--no-limb-search", cli->limb_search,
                  fmt::format("Before articulated EM refines the estimate or a search's best starts, try every limb of the pose at the "
                              "limb angles of every behaviour-model cluster centre (and, for the estimate, of the {} heaviest "
                              "particles) and keep the likeliest (default); --no-limb-search: refine from the poses as they are",
                              tracking::TrackerOptions().limb_particles));
  track->add_option("--refine-geometry", cli->refine_geometry,
                    "Blob geometry the refinement and the limb search place: layout (the body file's offsets, sizes and weights "
                    "with the learned colours) or learned (the appearance as blob EM fits it)")
      ->check(CLI::IsMember({"layout", "learned"}))
      ->capture_default_str();
  addRefineOptions(track, cli->refine_options);
  addPropagationOptions(track, cli->propagation);
  track->add_option("--appearance", cli->appearance, "Start from this appearance model instead of learning one");
  track->add_flag("--force", cli->force, "Replace the track files in a non-empty output folder");
  track->add_option("--live", cli->live, "Track these sources as they come, one per camera of --calib: /dev/videoN or an index, a video, an image folder")
      ->expected(1, -1);
  track->add_option("--calib", cli->calib, "With --live: a sequence folder, or a folder with intri.yml and extri.yml");
  track->add_option("--background", cli->background, "With --live: empty-scene images in DIR/<camera>/ (instead of --background-frames)");
  track->add_option("--background-frames", cli->background_frames, "With --live: the first K frames of every source are the empty scene")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  track->add_flag("--realtime,!--no-realtime", cli->realtime,
                  "With --live: play files at their frame rate, dropping frame sets the tracker has no time for (default); "
                  "--no-realtime: as fast as the tracker goes, none dropped");
  track->add_option("--fps", cli->fps, "With --live: the frame rate files are played at (default: the video's, else 30)")
      ->check(CLI::PositiveNumber);
  track->add_option("--queue", cli->queue, "With --live: frame sets waiting for the tracker at most")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  track->add_option("--stream", cli->stream, "With --live: the track.jsonl lines also to - (stdout) or tcp://127.0.0.1:PORT");
  track->add_flag("--view", cli->view, "Watch the tracking in the viewer's window (pirouette view); closing it ends the run");
  // Tests only: a slower tracker, to make frame sets drop.
  track->add_option("--throttle-ms", cli->throttle_ms)->check(CLI::NonNegativeNumber)->group("");
  track->callback([cli, &global, track] {
    checkMode(*cli, *track);
    if (cli->live.empty()) {
      runTrack(global, *cli);
    } else {
      runLive(global, *cli);
    }
  });
}

}  // namespace pirouette::app
