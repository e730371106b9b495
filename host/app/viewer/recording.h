#pragma once
// A recorded run for the viewer: a sequence (cameras, images, ground truth when present) and
// optionally a `pirouette track` output folder (track.jsonl, run.json, appearance.txt), turned
// into the viewer's SceneInfo, Timeline and per-frame FrameData (scene.h). The voxels are carved
// with the hull code `pirouette hull` uses; the blobs are the model's, placed by forward
// kinematics at the tracked pose with the run's appearance model and subject proportions.
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "app/viewer/scene.h"
#include "body/body_model.h"
#include "io/sequence.h"
#include "io/track_output.h"
#include "pipelines/carve/carve.h"
#include "pipelines/carve/observe.h"
#include "vision/appearance.h"

namespace pirouette::viewer {

struct RecordingOptions {
  std::string sequence;
  std::string track;        // a `pirouette track` output folder; empty: the sequence alone
  double voxel = 0.02;      // of the carved hull
  std::string foreground = "auto";
};

class Recording {
 public:
  // `carver`: carves the 3-D view's voxels; null: no voxels. Throws Error for a missing
  // sequence, a track folder without track.jsonl, malformed files.
  Recording(const RecordingOptions& options, std::unique_ptr<carve::VoxelCarver> carver);
  ~Recording();

  const SceneInfo& info() const { return info_; }
  const Timeline& timeline() const { return timeline_; }
  const io::Sequence& sequence() const { return sequence_; }
  bool hasTrack() const { return !track_.empty(); }
  bool hasTruth() const { return !truth_.frames.empty(); }
  // The first tracked frame, else 0.
  int firstFrame() const;
  // The tracked frames, or every frame of the sequence without a track.
  std::vector<int> frames() const;

  // Throws Error for a frame outside the sequence. `voxels`: carve the hull (when a carver was given).
  FrameData frame(int frame, bool voxels = true);

 private:
  RecordingOptions options_;
  io::Sequence sequence_;
  body::BodyModel subject_;
  std::optional<vision::AppearanceModel> appearance_;
  std::map<int, io::TrackFrame> track_;
  io::JointTable truth_;
  std::unique_ptr<carve::VoxelCarver> carver_;
  std::optional<carve::Observation> observation_;
  std::optional<carve::HullCarver> hull_;  // on carver_ and observation_, made with them
  SceneInfo info_;
  Timeline timeline_;
};

}  // namespace pirouette::viewer
