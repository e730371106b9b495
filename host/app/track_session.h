#pragma once
// Everything one tracking run holds, so `track`, `compare` and `bench track` run the same
// pipeline: the sequence and its observation (foreground source, capture volume, voxel grid),
// the backend's three passes (carve, blob EM, particle KL), the subject's body model, the motion
// and appearance models, and the tracker.
#include <memory>
#include <string>
#include <vector>

#include "app/commands.h"
#include "io/render_sequence.h"
#include "io/sequence.h"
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
  tracking::TrackerOptions tracker;
};

// A carved hull as the tracker's voxels: centres (m) and colours in [0, 1].
tracking::Voxels voxelsOf(const carve::CarveGrid& grid, const carve::CarveResult& hull);

// Particles per filter when none are asked for: the paper's §6 set-up.
int defaultParticles(tracking::FilterKind filter);

// The subject's proportions: SEQ/meta.json's "subject" segments when present (what a
// calibration session would measure), else the built-in body model.
body::BodyModel subjectOf(const io::Sequence& sequence);

class TrackSession {
 public:
  TrackSession(const GlobalOptions& global, const TrackSessionOptions& options);

  // Carves and tracks one frame (frames must come in increasing order).
  io::TrackFrame track(int frame);

  const io::Sequence& sequence() const { return sequence_; }
  tracking::Tracker& tracker() { return *tracker_; }
  std::vector<std::string> jointNames() const;
  io::TrackRun run() const { return run_; }
  std::string backendName() const { return carver_->name(); }
  const gpu::Backend& backend() const { return backend_; }

 private:
  io::Sequence sequence_;
  carve::Observation observation_;
  gpu::Backend backend_;
  std::unique_ptr<carve::VoxelCarver> carver_;
  std::unique_ptr<blob_em::BlobFitter> fitter_;
  std::unique_ptr<particle_kl::ParticleKl> evaluator_;
  motion::MotionModel model_;
  std::unique_ptr<tracking::Tracker> tracker_;
  std::vector<std::pair<std::string, body::ModelPoint>> points_;
  tracking::Voxels voxels_;
  io::TrackRun run_;
};

struct TrackSummary {
  int frames = 0, lost = 0, recoveries = 0;
  double particle_evals = 0;  // per frame
  double fps = 0;             // frames per second of wall clock, writing included
  std::string backend;
};

// Tracks frames [first, end) of the session's sequence into `out` (io::TrackWriter), with a
// progress line, and saves the learned appearance model beside the track.
TrackSummary trackInto(TrackSession& session, const std::string& frames, const std::filesystem::path& out, bool force);

}  // namespace pirouette::app
