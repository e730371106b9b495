#pragma once
// Everything one tracking run holds, so `track` (recorded or live), `compare` and `bench track`
// run the same pipeline: the cameras and their observation (foreground source, capture volume, voxel grid),
// the backend's three passes (carve, blob EM, particle KL), the subject's body model, the motion
// and appearance models, and the tracker.
#include <atomic>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "app/commands.h"
#include "core/timer.h"
#include "io/frame_sync.h"
#include "io/live_source.h"
#include "io/render_sequence.h"
#include "io/sequence.h"
#include "io/pose_stream.h"
#include "io/track_output.h"
#include "motion/motion_model.h"
#include "pipelines/blob_em/blob_em.h"
#include "pipelines/carve/observe.h"
#include "pipelines/particle_kl/particle_kl.h"
#include "tracking/tracker.h"

namespace pirouette::app {

struct TrackSessionOptions {
  std::string sequence, model;
  std::string appearance;  // a saved appearance model; empty: learn one from the first frames
  std::string foreground = "auto";
  // m: carve a box this wide around the subject (carve::Observation::follow); 0: the whole
  // volume. Measured on CMU 60_12, 135_04, 94_13 (VLMM, seed 1, 150 frames): the same results to
  // the digit as the whole volume, at 7.9 / 4.1 / 4.1 fps instead of 7.0 / 3.7 / 4.0.
  double follow = 2.4;
  tracking::TrackerOptions tracker;
};

// A carved hull as the tracker's voxels: centres (m) and colours in [0, 1], and where the cameras that
// carved it stand (the refinement's ghosts need them, tracking::RefineOptions::ghost_sigma).
tracking::Voxels voxelsOf(const carve::CarveGrid& grid, const carve::CarveResult& hull, const std::vector<vision::Camera>& cameras);

// Particles per filter when none are asked for: the paper's §6 set-up.
int defaultParticles(tracking::FilterKind filter);

// --coarse-stride and --coarse-iterations (tracking::ObserverOptions::coarse_stride,
// coarse_iterations), for the commands that fit blobs to frames.
void addCoarseFitOptions(CLI::App* command, int& coarse_stride, int& coarse_iterations);
// --ghost-sigma and --silhouette-weight, -sigma, -pull (tracking::RefineOptions), for the
// commands that refine poses.
void addRefineOptions(CLI::App* command, tracking::RefineOptions& refine);
// --attenuation, --density-exponent and --velocity-pull (tracking::PropagationOptions), for the
// commands that track with the behaviour model.
void addPropagationOptions(CLI::App* command, tracking::PropagationOptions& propagation);

// The subject's proportions: FOLDER/meta.json's "subject" segments when present (what a
// calibration session would measure), else the built-in body model.
body::BodyModel subjectOf(const std::filesystem::path& folder);
inline body::BodyModel subjectOf(const io::Sequence& sequence) { return subjectOf(sequence.folder()); }

// Frames that come from elsewhere than a recorded sequence (`track --live`): the calibration
// the sources were checked against and the background models learned when the run started.
struct LiveInput {
  io::Calibration calibration;
  std::vector<vision::BackgroundModel> backgrounds;  // one per camera
  std::string foreground;                            // how they were learned, in words
};

class TrackSession {
 public:
  // Without `live`, opens options.sequence and tracks its frames by index.
  TrackSession(const GlobalOptions& global, const TrackSessionOptions& options, std::optional<LiveInput> live = std::nullopt);

  // Carves and tracks one frame (frames must come in increasing order): the sequence's frame
  // `frame`, or the given images (one per camera, the calibration's size) numbered `frame`.
  io::TrackFrame track(int frame);
  io::TrackFrame track(int frame, const std::vector<cv::Mat>& images);

  const io::Sequence& sequence() const;  // a recorded session's; throws Error for a live one
  tracking::Tracker& tracker() { return *tracker_; }
  std::vector<std::string> jointNames() const;
  io::TrackRun run() const { return run_; }
  std::string backendName() const { return carver_->name(); }
  const gpu::Backend& backend() const { return backend_; }
  const io::Calibration& calibration() const { return calibration_; }
  const carve::Observation& observation() const { return observation_; }
  const tracking::Voxels& voxels() const { return voxels_; }  // the last tracked frame's hull
  const carve::HullCarver& hullCarver() const { return *hull_; }

 private:
  io::TrackFrame estimate(int frame, const carve::CarveResult& hull, Stopwatch& watch);

  std::optional<io::Sequence> sequence_;  // none when live
  io::Calibration calibration_;
  carve::Observation observation_;
  gpu::Backend backend_;
  std::unique_ptr<carve::VoxelCarver> carver_;
  std::optional<carve::HullCarver> hull_;  // on carver_, calibration_.cameras and observation_
  std::unique_ptr<blob_em::BlobFitter> fitter_;
  std::unique_ptr<particle_kl::ParticleKl> evaluator_;
  motion::MotionModel model_;
  std::unique_ptr<tracking::Tracker> tracker_;
  std::vector<std::pair<std::string, body::ModelPoint>> points_;
  tracking::Voxels voxels_;
  io::TrackRun run_;
};

// Called after every tracked frame with the images it was tracked on (BGR, one per camera);
// returns false to end the run there (e.g. the viewer's window was closed).
using FrameHook = std::function<bool(const io::TrackFrame& result, const std::vector<cv::Mat>& images)>;

struct TrackSummary {
  int frames = 0, lost = 0, recoveries = 0;
  double particle_evals = 0;  // per frame
  double fps = 0;             // frames per second of wall clock, writing included
  std::string backend;
};

// Tracks frames [first, end) of the session's sequence into `out` (io::TrackWriter), with a
// progress line, and saves the learned appearance model beside the track.
TrackSummary trackInto(TrackSession& session, const std::string& frames, const std::filesystem::path& out, bool force,
                       const FrameHook& hook = {});

struct LiveTrackOptions {
  std::filesystem::path out;
  bool force = false;
  nlohmann::json provenance;        // added to the session's (the sources, the capture settings)
  io::PoseStream* stream = nullptr;  // every track.jsonl line also goes here
  int throttle_ms = 0;               // a slower tracker, to test dropping
  const std::atomic<bool>* stop = nullptr;  // set (by a signal handler) to end the run
  FrameHook hook;                           // optional
};

struct LiveSummary : TrackSummary {
  long dropped = 0;  // frame sets the tracker never saw
  double latency_median_ms = 0, latency_p95_ms = 0;  // frame set grabbed → its pose written
  std::string ended;  // why the run ended, in words
};

// Tracks the frame sets of `sync` as they come, until it finishes or *options.stop is set,
// into options.out (as trackInto), and saves the learned appearance model beside the track.
LiveSummary trackLiveInto(TrackSession& session, io::FrameSync& sync, const LiveTrackOptions& options);

}  // namespace pirouette::app
