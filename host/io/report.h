#pragma once
// `pirouette eval OUT/ SEQ/`: a tracking run scored against ground truth — per frame the max
// and mean Euclidean joint error (mm), their averages over frames, lost frames and recoveries,
// particle evaluations and speed — written as OUT/report.json and plotted like the paper's
// Figure 3 (error.svg, hand-written SVG; error.png, the same picture drawn with OpenCV).
// The plot takes any number of named series, so several runs share one picture.
#include <filesystem>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include "io/track_output.h"

namespace pirouette::io {

// A run of lost frames; `frames` is how long it lasted (to the end of the track when not
// recovered).
struct Loss {
  int first_frame = 0;
  int frames = 0;
  bool recovered = false;
};

struct Evaluation {
  std::vector<std::string> joints;  // the joints scored: named in both files
  // Per scored frame (a frame in both files), in frame order.
  std::vector<int> frames;
  std::vector<double> max_mm, mean_mm;
  std::vector<bool> lost;
  // What could not be scored.
  int frames_only_tracked = 0, frames_only_truth = 0;
  std::vector<std::string> joints_only_tracked, joints_only_truth;
  int missing_entries = 0;  // a scored joint absent from one file in a scored frame
  // Averages over the scored frames.
  double max_mm_avg = std::numeric_limits<double>::quiet_NaN();
  double mean_mm_avg = std::numeric_limits<double>::quiet_NaN();
  double max_mm_worst = std::numeric_limits<double>::quiet_NaN();
  // From track.jsonl, over all its frames.
  int tracked_frames = 0;
  std::vector<int> lost_frames;  // frame numbers
  std::vector<Loss> losses;
  int recoveries = 0;  // lost → tracked transitions
  double particle_evals = std::numeric_limits<double>::quiet_NaN();  // average per frame
  double fps = std::numeric_limits<double>::quiet_NaN();  // frames / Σ frame_ms
};

// Matches `tracked` against `truth` by frame and joint name. Throws Error when they have no
// joint or no frame in common.
Evaluation evaluate(const JointTable& tracked, const JointTable& truth, const std::vector<TrackFrame>& track);

// SEQ/groundtruth/joints3d.csv, or `sequence` itself when it is a file (e.g. `bvh retarget
// --csv`); throws Error naming the path when there is none.
std::filesystem::path groundTruthPath(const std::filesystem::path& sequence);

// OUT/joints3d.csv and OUT/track.jsonl against the sequence's ground truth.
Evaluation evaluateRun(const std::filesystem::path& out, const std::filesystem::path& sequence);

// report.json: {"format", "track", "groundtruth", "joints", "summary", "losses", "per_frame"}.
nlohmann::ordered_json reportJson(const Evaluation& evaluation, const std::string& track, const std::string& groundtruth);
// "max_joint_mm_avg=… mean_joint_mm_avg=… lost_frames=… recoveries=… particle_evals=… fps=…"
std::string summaryLine(const Evaluation& evaluation);

// ---- plots ---------------------------------------------------------------------------------

struct PlotSeries {
  std::string name;          // legend entry
  std::vector<double> x, y;  // a NaN y breaks the curve
  int colour = 0;            // index into the palette
  bool dashed = false;
};

struct PlotBand {  // a shaded x range, e.g. lost frames
  double from = 0, to = 0;
  int colour = -1;  // palette index; -1: grey
};

struct Plot {
  std::string title, x_label, y_label;
  std::vector<PlotSeries> series;
  std::vector<PlotBand> bands;
  std::string band_label;   // legend entry of the bands ("" = none)
  bool integer_x = false;   // x ticks on whole numbers (frames)
  int width = 800, height = 360;
};

// Figure 3 for one or more runs: per run its max error (solid) and mean error (dashed) in the
// run's colour, its lost frames shaded. One unnamed run gets plain "max"/"mean" legends.
Plot errorPlot(const std::vector<std::pair<std::string, const Evaluation*>>& runs);

std::string plotSvg(const Plot& plot);
cv::Mat plotImage(const Plot& plot);  // BGR, plot.width × plot.height

// report.json, error.svg and error.png into `out`, each written atomically.
void writeReport(const Evaluation& evaluation, const std::filesystem::path& out, const std::string& groundtruth);

}  // namespace pirouette::io
