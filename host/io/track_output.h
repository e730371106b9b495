#pragma once
// What `pirouette track` writes into OUT/ (DESIGN §4):
//   track.jsonl   one JSON object per frame (the TrackFrame fields by name), flushed line by
//                 line so a live user can `tail -f` it
//   joints3d.csv  frame,joint,x,y,z (m, world Z up): the format of the renderer's
//                 groundtruth/joints3d.csv, so `pirouette eval` compares like with like
//   poses.bvh     the tracked motion on the body model's skeleton (Y up, cm; Blender imports it), one
//                 BVH frame per frame from the first tracked (frames never tracked hold the last pose)
//   poses.trc     the joint trajectories for biomechanics tools (OpenSim's TRC, io/trc.h: m, Y up)
//   run.json      what ran: filter, frame rate, pose and joint names, the subject's
//                 proportions, the caller's provenance, and whether the run finished
// and the readers of track.jsonl and joints CSV files.
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <nlohmann/json.hpp>

#include "body/body_model.h"
#include "core/colour_blob.h"
#include "core/timer.h"

namespace pirouette::io {

// One tracked frame. NaN means "not measured" (written as JSON null).
struct TrackFrame {
  int frame = 0;
  Eigen::VectorXd pose;                 // the body model's pose vector
  std::vector<Eigen::Vector3d> joints;  // in groundTruthPoints order (world, m)
  int cluster = -1;                     // behaviour-model cluster of the estimate; -1: none
  int vlmm_state = -1;                  // VLMM state of the estimate; -1: none
  double log_likelihood = std::numeric_limits<double>::quiet_NaN();  // blob fit, per voxel
  // The failure test's statistics (tracking::FrameEstimate): the blob fit's gain over one
  // Gaussian, nats per voxel (the search's on a frame that searched), and D_KL(F‖G) of the
  // frame's tracking fit (NaN on a frame that only searched).
  double fit_gain = std::numeric_limits<double>::quiet_NaN();
  double divergence = std::numeric_limits<double>::quiet_NaN();
  bool lost = false;
  bool recovered = false;  // the recovery search ran on this frame and took hold
  double effective_particles = std::numeric_limits<double>::quiet_NaN();
  long long particle_evaluations = 0;
  int voxels = 0;
  std::vector<StageTiming> timings;  // per stage, ms
  double frame_ms = std::numeric_limits<double>::quiet_NaN();  // the whole frame, wall clock
  // Optional: the observed blobs G the frame's fit found (tracking::FrameEstimate::observed),
  // written as "blobs" [{weight, mean, cov (xx xy xz yy yz zz), colour}] only when not empty;
  // the viewer draws them.
  std::vector<ColourBlob> observed;
};

// The run as run.json records it.
struct TrackRun {
  std::string filter;  // e.g. "vlmm", "condensation", "annealed"
  double fps = 30.0;
  // Whatever reproduces the run: sequence, motion model, seed, backend, particle counts, …
  nlohmann::json provenance = nlohmann::json::object();
};

// The files of one tracking run, written as the frames come.
class TrackWriter {
 public:
  // Refuses a file or a non-empty folder unless `force`; with `force` only the files a
  // track run and its evaluation write are replaced, nothing else in the folder is touched.
  TrackWriter(const std::filesystem::path& out, body::BodyModel subject, std::vector<std::string> joint_names, TrackRun run,
              bool force = false);

  // Appends the frame to track.jsonl and joints3d.csv and flushes both, and returns the
  // track.jsonl line written (without its newline: what a pose stream sends). Frames must come
  // in increasing order with a pose and joints of the sizes given at construction.
  std::string write(const TrackFrame& frame);
  // Writes poses.bvh, poses.trc and the final run.json (each atomically) and closes the files.
  void finish();

  int frames() const { return static_cast<int>(joints_by_frame_.size()); }  // frames written

 private:
  void writeRunJson(bool finished) const;

  std::filesystem::path out_;
  body::BodyModel subject_;
  std::vector<std::string> joint_names_;
  TrackRun run_;
  std::ofstream track_, joints_;
  std::vector<Eigen::VectorXd> poses_;
  std::vector<std::pair<int, std::vector<Eigen::Vector3d>>> joints_by_frame_;  // for poses.trc
  int last_frame_ = -1;
  bool finished_ = false;
};

// Reads track.jsonl back. Blank lines are skipped; unknown fields are ignored; frame, pose
// and joints are required, the other fields default as in TrackFrame. The first line's joint
// order is every frame's. Throws Error "path:line: what is wrong" on malformed input.
std::vector<TrackFrame> readTrack(const std::filesystem::path& path);
std::vector<TrackFrame> parseTrack(const std::string& text, const std::string& source_name);

// A joints CSV (frame,joint,x,y,z): the renderer's ground truth, `bvh retarget --csv`, ours.
struct JointTable {
  std::vector<std::string> names;                                   // first-seen order
  std::map<int, std::map<std::string, Eigen::Vector3d>> frames;     // frame → joint → position
};

// The rows of one frame, in the format every joints CSV of pirouette uses (6 decimals: µm).
std::string jointRows(int frame, const std::vector<std::string>& names, const std::vector<Eigen::Vector3d>& joints);
// Throws Error "path:line: what is wrong" on malformed input, and for a joint given twice in a frame.
JointTable readJoints(const std::filesystem::path& path);
JointTable parseJoints(const std::string& text, const std::string& source_name);

// A poses CSV (frame,<the body model's pose names>): the renderer's groundtruth/poses.csv.
// Returns frame → pose. Throws Error "path:line: what is wrong" on malformed input, for a header
// that is not this body model's, and for a frame given twice.
std::map<int, Eigen::VectorXd> readPoses(const std::filesystem::path& path, const body::BodyModel& body);
std::map<int, Eigen::VectorXd> parsePoses(const std::string& text, const std::string& source_name, const body::BodyModel& body);

// Writes `bytes` to a sibling temporary file and renames it over `path`, so readers see the
// old file or the new one, never half of one.
void writeFileAtomically(const std::filesystem::path& path, const std::string& bytes);

}  // namespace pirouette::io
