// `pirouette blobs SEQ -o OUT/`: the observation half of the tracker on its own, at poses that
// are given — the sequence's ground truth, or a track — rather than estimated. It learns the
// appearance model from the first frames (fits at the known poses, split/merge; or takes it from
// --appearance, or keeps the body model's layout with --learn-frames 0), then fits the
// observed blobs G to every frame's hull from the previous frame's pose (what a tracker that was
// right one frame ago would start from), applies the failure test, and writes:
//   OUT/appearance.txt   the learned appearance model
//   OUT/blobs.jsonl      per frame: hull size, the fit's log-likelihood and gain, lost or not,
//                        every observed blob, and with ground truth each blob's distance to
//                        where the true pose puts its model blob
//   OUT/overlay.png      the observed blobs (2σ ellipses in their colours) over every camera
// and ends with one line:
//   blobs frames=… blobs=… split_merged=… lost_frames=… frames_within_3cm=… blobs_within_3cm=…
//   ms_per_fit=… backend=…
// With --refine every frame's given pose is also refined by articulated EM (the tracker's
// tracking/pose_refiner.h) with the appearance the tracker refines with (--refine-geometry,
// tracker.h refine_layout_geometry): how far the likelihood's optimum lies from the
// given pose, per joint and as the joints' mean offset (a bias of the appearance model shows
// as an offset at the true poses; with the layout, --learn-frames 0, the refinement holds the
// lean as the tracker's does); the line then ends with refine_joint_shift_mm_avg=… and
// refine_offset_mm=x,y,z.
// With --layout the appearance is learned without split/merge (colours are the clothes',
// geometry the body's) and OUT/layout.txt gets its geometry and weights as the blob lines of a
// body file: how assets/body/default.body's layout was measured (from the layout built into the
// binary: to measure from another, put it in that file and rebuild).
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "app/commands.h"
#include "app/frame_range.h"
#include "app/track_session.h"
#include "body/kinematics.h"
#include "core/error.h"
#include "core/progress.h"
#include "core/timer.h"
#include "io/render_sequence.h"
#include "io/track_output.h"
#include "pipelines/carve/observe.h"
#include "tracking/blob_observer.h"
#include "tracking/pose_refiner.h"
#include "tracking/tracker.h"
#include "vision/draw.h"

namespace pirouette::app {
namespace {
namespace fs = std::filesystem;
using Json = nlohmann::ordered_json;

constexpr double kNearM = 0.03;  // the "within 3 cm"

struct BlobsCli {
  std::string sequence, output, frames, poses = "truth", appearance, foreground = "auto";
  double voxel = 0.02;
  int learn_frames = 8;
  int em_iterations = tracking::ObserverOptions().em_iterations;
  int em_block = tracking::ObserverOptions().fit_block;
  int coarse_stride = tracking::ObserverOptions().coarse_stride;
  int coarse_iterations = tracking::ObserverOptions().coarse_iterations;
  int overlay_frame = -1;  // -1: the first fitted frame
  bool refine = false;
  std::string refine_geometry = tracking::TrackerOptions().refine_layout_geometry ? "layout" : "learned";
  tracking::RefineOptions refine_options;  // --ghost-sigma, --silhouette-*
  bool layout = false;  // learn without split/merge; write the geometry to OUT/layout.txt
  bool force = false;
};

using PoseTable = std::map<int, Eigen::VectorXd>;

PoseTable truthPoses(const io::Sequence& sequence, const body::BodyModel& subject) {
  const fs::path path = sequence.folder() / "groundtruth" / "poses.csv";
  return fs::exists(path) ? io::readPoses(path, subject) : PoseTable{};
}

// The poses to fit at: the ground truth (`truth`, already read), or a track's.
PoseTable givenPoses(const BlobsCli& cli, const PoseTable& truth) {
  if (cli.poses == "truth") {
    if (truth.empty())
      throw Error(fmt::format("{}: no groundtruth/poses.csv; give the poses with --poses TRACK_DIR (a `pirouette track` output)",
                              cli.sequence));
    return truth;
  }
  PoseTable poses;
  for (const io::TrackFrame& frame : io::readTrack(fs::path(cli.poses) / "track.jsonl")) poses[frame.frame] = frame.pose;
  return poses;
}

const Eigen::VectorXd& poseAt(const PoseTable& poses, int frame, const std::string& source) {
  const auto it = poses.find(frame);
  if (it == poses.end()) throw Error(fmt::format("{}: no pose for frame {}", source, frame));
  return it->second;
}

// The cameras side by side, each cropped to the subject, each observed blob a translucent
// ellipse in its own colour.
cv::Mat overlayPicture(const io::Sequence& sequence, int frame, const std::vector<ColourBlob>& blobs) {
  constexpr int kTileHeight = 360;
  std::vector<cv::Mat> tiles;
  for (std::size_t c = 0; c < sequence.cameras().size(); ++c) {
    const vision::Camera& camera = sequence.cameras()[c];
    cv::Mat image = sequence.image(static_cast<int>(c), frame);
    const cv::Rect subject = vision::drawBlobs(image, camera, blobs);
    // The subject with a margin of half its height, as a 3:4 tile, inside the image.
    const int height = std::min(image.rows, std::max(subject.height * 3 / 2, 64));
    const int width = std::min(image.cols, height * 3 / 4);
    const cv::Point centre = subject.area() > 0 ? (subject.tl() + subject.br()) / 2 : cv::Point(image.cols / 2, image.rows / 2);
    const cv::Rect crop(std::clamp(centre.x - width / 2, 0, image.cols - width), std::clamp(centre.y - height / 2, 0, image.rows - height),
                        width, height);
    cv::Mat tile;
    cv::resize(image(crop), tile, cv::Size(kTileHeight * 3 / 4, kTileHeight), 0, 0, cv::INTER_LINEAR);
    cv::putText(tile, camera.name, {6, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.6, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    tiles.push_back(tile);
  }
  cv::Mat sheet;
  cv::hconcat(tiles, sheet);
  return sheet;
}

Json blobJson(const ColourBlob& blob, const std::string& segment) {
  const Eigen::Matrix3d& c = blob.shape.cov;
  const Eigen::Vector3d& m = blob.shape.mean;
  const Eigen::Vector3d& colour = blob.colour_mean;
  return {{"segment", segment},
          {"weight", blob.weight},
          {"voxels", blob.count},
          {"mean", {m.x(), m.y(), m.z()}},
          {"cov", {c(0, 0), c(0, 1), c(0, 2), c(1, 1), c(1, 2), c(2, 2)}},
          {"colour", {colour.x(), colour.y(), colour.z()}}};
}

struct Totals {
  int frames = 0, lost = 0, scored = 0, frames_near = 0;
  long long blobs_scored = 0, blobs_near = 0;
  double fit_ms = 0;
  int fits = 0;
  int refined = 0;
  double refine_shift_m = 0;                                  // Σ over frames of the joints' mean shift
  Eigen::Vector3d refine_offset_m = Eigen::Vector3d::Zero();  // Σ over frames of their mean offset
  int errors = 0;                                             // frames refined from a track's pose with ground truth
  double error_given_m = 0, error_refined_m = 0;              // Σ over them of the points' mean error
  double worst_given_m = 0, worst_refined_m = 0;              // Σ over them of the points' largest error
  int truth_above_given = 0, truth_above_refined = 0;          // of them, where the truth scores higher
};

class BlobsRun {
 public:
  BlobsRun(const GlobalOptions& global, const BlobsCli& cli)
      : cli_(cli),
        sequence_(io::Sequence::open(cli.sequence)),
        observation_(carve::observe(sequence_, cli.voxel, carve::parseForegroundSource(cli.foreground))),
        backend_(openBackend(global)),
        carver_(carve::createVoxelCarver(backend_)),
        hull_(*carver_, sequence_.cameras(), observation_),
        fitter_(blob_em::createBlobFitter(backend_)),
        subject_(subjectOf(sequence_)),
        truth_(truthPoses(sequence_, subject_)),
        poses_(givenPoses(cli, truth_)),
        observer_(subject_,
                  cli.appearance.empty() ? vision::AppearanceModel::fromLayout(subject_)
                                         : vision::AppearanceModel::load(cli.appearance, subject_),
                  *fitter_, observerOptions(cli)) {}

  void run() {
    const auto [first, end] = frameRange(cli_.frames, sequence_.frameCount());
    const fs::path out(cli_.output);
    fs::create_directories(out);
    const int learn_end = std::min(end, first + cli_.learn_frames);
    const int changes = cli_.appearance.empty() && cli_.learn_frames > 0 ? learn(first, learn_end) : 0;
    observer_.appearance().save(out / "appearance.txt", subject_);
    if (cli_.layout) writeLayout(out / "layout.txt", first, learn_end);
    std::ofstream jsonl(out / "blobs.jsonl", std::ios::trunc);
    if (!jsonl) throw Error(fmt::format("{}: cannot write", (out / "blobs.jsonl").string()));
    const int overlay_frame = cli_.overlay_frame >= 0 ? cli_.overlay_frame : first;
    Progress progress("blobs", end - first);
    for (int frame = first; frame < end; ++frame) {
      const Json line = fitFrame(frame, frame == overlay_frame ? out / "overlay.png" : fs::path());
      jsonl << line.dump() << '\n' << std::flush;
      progress.update(frame - first + 1);
    }
    if (!jsonl) throw Error(fmt::format("{}: cannot write", (out / "blobs.jsonl").string()));
    const auto share = [](long long part, long long whole) { return whole > 0 ? fmt::format("{:.3f}", double(part) / whole) : "n/a"; };
    fmt::print("blobs frames={} blobs={} split_merged={} lost_frames={} frames_within_3cm={} blobs_within_3cm={} "
               "ms_per_fit={:.1f} backend={}",
               totals_.frames, observer_.appearance().size(), changes, totals_.lost, share(totals_.frames_near, totals_.scored),
               share(totals_.blobs_near, totals_.blobs_scored), totals_.fits > 0 ? totals_.fit_ms / totals_.fits : 0.0,
               carver_->name());
    if (cli_.refine && totals_.refined > 0) {
      const Eigen::Vector3d offset = totals_.refine_offset_m * 1e3 / totals_.refined;
      fmt::print(" refine_joint_shift_mm_avg={:.1f} refine_offset_mm={:.1f},{:.1f},{:.1f}", totals_.refine_shift_m * 1e3 / totals_.refined,
                 offset.x(), offset.y(), offset.z());
      if (totals_.errors > 0)
        fmt::print(" refine_truth_error_mm={:.1f}->{:.1f} refine_truth_max_mm={:.1f}->{:.1f}", totals_.error_given_m * 1e3 / totals_.errors,
                   totals_.error_refined_m * 1e3 / totals_.errors, totals_.worst_given_m * 1e3 / totals_.errors,
                   totals_.worst_refined_m * 1e3 / totals_.errors);
      if (totals_.errors > 0)
        fmt::print(" truth_scores_higher={}/{}:{}/{}", totals_.truth_above_given, totals_.errors, totals_.truth_above_refined,
                   totals_.errors);
    }
    fmt::print("\n");
  }

 private:
  static tracking::ObserverOptions observerOptions(const BlobsCli& cli) {
    tracking::ObserverOptions options;
    options.voxel = cli.voxel;
    options.em_iterations = cli.em_iterations;
    options.fit_block = cli.em_block;
    options.coarse_stride = cli.coarse_stride;
    options.coarse_iterations = cli.coarse_iterations;
    return options;
  }

  tracking::Voxels carve(int frame) {
    return voxelsOf(observation_.grid, hull_.carveFrame(sequence_, frame), sequence_.cameras());
  }

  int learn(int first, int end) {
    std::vector<tracking::Voxels> frames;
    std::vector<Eigen::VectorXd> poses;
    for (int frame = first; frame < end; ++frame) {
      frames.push_back(carve(frame));
      poses.push_back(poseAt(poses_, frame, cli_.poses));
    }
    vision::SplitMergeOptions split_merge;
    split_merge.split = !cli_.layout;
    return observer_.learnAppearance(frames, poses, split_merge);
  }

  void writeLayout(const fs::path& path, int first, int end) const {
    std::ofstream out(path);
    out << fmt::format("# The layout measured by `pirouette blobs {} --frames {}:{} --learn-frames {} --poses {} --voxel {} --layout`:\n"
                       "# one EM step per frame from the layout built into that binary, averaged in the bones' frames.\n",
                       cli_.sequence, first, end, end - first, cli_.poses, cli_.voxel)
        << observer_.appearance().layoutLines(subject_);
    if (!out.flush()) throw Error(fmt::format("{}: cannot write", path.string()));
  }

  Json fitFrame(int frame, const fs::path& overlay) {
    const tracking::Voxels voxels = carve(frame);
    Json line = {{"frame", frame}, {"voxels", voxels.size()}};
    ++totals_.frames;
    const tracking::Presence presence = observer_.load(voxels);
    if (presence != tracking::Presence::kBody) {
      ++totals_.lost;
      line["lost"] = true;
      line["reason"] = tracking::toString(presence);
      if (!voxels.dark_cameras.empty()) line["dark_cameras"] = voxels.dark_cameras;
      return line;
    }
    const Eigen::VectorXd& start = poseAt(poses_, poses_.count(frame - 1) ? frame - 1 : frame, cli_.poses);
    const Stopwatch watch;
    const tracking::BlobFit fit = observer_.fit({start});
    totals_.fit_ms += watch.seconds() * 1e3;
    ++totals_.fits;
    const std::string reason = observer_.lostReason(fit);
    totals_.lost += !reason.empty();
    line["lost"] = !reason.empty();
    if (!reason.empty()) line["reason"] = reason;
    line["log_likelihood"] = fit.log_likelihood;
    line["gain"] = fit.gain;
    line["divergence"] = fit.divergence;
    Json blobs = Json::array();
    const auto& model = observer_.appearance().blobs();
    for (std::size_t b = 0; b < fit.blobs.size(); ++b) blobs.push_back(blobJson(fit.blobs[b], subject_.segments()[model[b].segment].name));
    if (const auto truth = truth_.find(frame); truth != truth_.end()) line["error_m"] = score(fit, truth->second, blobs);
    line["blobs"] = std::move(blobs);
    if (const auto given = poses_.find(frame); cli_.refine && given != poses_.end()) line["refine"] = refineGiven(voxels, given->second, frame);
    if (!overlay.empty() && !cv::imwrite(overlay.string(), overlayPicture(sequence_, frame, fit.blobs)))
      throw Error(fmt::format("{}: cannot write", overlay.string()));
    return line;
  }

  // Articulated EM from the frame's given pose: where each joint moves, and the likelihoods.
  Json refineGiven(const tracking::Voxels& voxels, const Eigen::VectorXd& given, int frame) {
    const vision::AppearanceModel& appearance =
        cli_.refine_geometry == "layout" ? observer_.skeletalAppearance() : observer_.appearance();
    const tracking::PoseRefiner refiner(subject_, appearance, voxels, cli_.refine_options);
    double refined_score = 0;
    const Eigen::VectorXd refined = refiner.refine(given, &refined_score);
    const double given_score = refiner.score(given);
    const auto from = body::forwardKinematics(subject_, given), to = body::forwardKinematics(subject_, refined);
    Json shifts = Json::object();
    Eigen::Vector3d offset = Eigen::Vector3d::Zero();
    double shift = 0;
    for (std::size_t s = 0; s < from.size(); ++s) {
      const Eigen::Vector3d d = to[s].joint - from[s].joint;
      shifts[subject_.segments()[s].name] = {d.x(), d.y(), d.z()};
      offset += d / static_cast<double>(from.size());
      shift += d.norm() / static_cast<double>(from.size());
    }
    Json result;
    if (const auto truth = truth_.find(frame); truth != truth_.end() && cli_.poses != "truth") {
      // How far the given and the refined poses are from the true one: the mean and the largest
      // distance over every segment's joint and end.
      const auto joints = body::forwardKinematics(subject_, truth->second);
      double given_error = 0, refined_error = 0, given_worst = 0, refined_worst = 0;
      for (std::size_t s = 0; s < joints.size(); ++s) {
        for (const auto& [f, t, w] : {std::tuple{from[s].joint, to[s].joint, joints[s].joint}, std::tuple{from[s].end, to[s].end, joints[s].end}}) {
          const double g = (f - w).norm(), r = (t - w).norm();
          given_error += g / static_cast<double>(2 * joints.size()), refined_error += r / static_cast<double>(2 * joints.size());
          given_worst = std::max(given_worst, g), refined_worst = std::max(refined_worst, r);
        }
      }
      result["error_given_m"] = given_error;
      result["error_refined_m"] = refined_error;
      result["worst_given_m"] = given_worst;
      result["worst_refined_m"] = refined_worst;
      // Whether the refiner's score tells the truth from the given pose (a track's): above both.
      const double truth_score = refiner.score(truth->second);
      result["score_truth"] = truth_score;
      totals_.truth_above_given += truth_score > given_score;
      totals_.truth_above_refined += truth_score > refined_score;
      totals_.error_given_m += given_error, totals_.error_refined_m += refined_error, ++totals_.errors;
      totals_.worst_given_m += given_worst, totals_.worst_refined_m += refined_worst;
    }
    ++totals_.refined;
    totals_.refine_shift_m += shift;
    totals_.refine_offset_m += offset;
    result["log_likelihood_given"] = refiner.logLikelihood(given);
    result["log_likelihood_refined"] = refiner.logLikelihood(refined);
    result["score_given"] = given_score;  // L less the silhouettes' term: what the refinement climbs
    result["score_refined"] = refined_score;
    result["joint_shift_m"] = shift;
    result["offset_m"] = {offset.x(), offset.y(), offset.z()};
    result["joints_m"] = std::move(shifts);
    return result;
  }

  // Each observed blob's distance to its model blob placed at the true pose; the frame's largest.
  double score(const tracking::BlobFit& fit, const Eigen::VectorXd& truth, Json& blobs) {
    const std::vector<ColourBlob> expected = observer_.appearance().place(body::forwardKinematics(subject_, truth));
    double worst = 0;
    for (std::size_t b = 0; b < fit.blobs.size(); ++b) {
      const double error = (fit.blobs[b].shape.mean - expected[b].shape.mean).norm();
      blobs[b]["error_m"] = error;
      worst = std::max(worst, error);
      totals_.blobs_near += error <= kNearM;
      ++totals_.blobs_scored;
    }
    ++totals_.scored;
    totals_.frames_near += worst <= kNearM;
    return worst;
  }

  BlobsCli cli_;
  io::Sequence sequence_;
  carve::Observation observation_;
  gpu::Backend backend_;
  std::unique_ptr<carve::VoxelCarver> carver_;
  carve::HullCarver hull_;
  std::unique_ptr<blob_em::BlobFitter> fitter_;
  body::BodyModel subject_;
  PoseTable truth_, poses_;  // truth_ first: poses_ may be a copy of it
  tracking::BlobObserver observer_;
  Totals totals_;
};

}  // namespace

void addBlobsCommand(CLI::App& app, const GlobalOptions& global) {
  auto cli = std::make_shared<BlobsCli>();
  CLI::App* blobs = app.add_subcommand("blobs", "Learn the appearance and fit the observed blobs at given poses");
  blobs->add_option("sequence", cli->sequence, "Sequence folder (pirouette/EasyMocap, PARSEC or Pose2Sim)")->required();
  blobs->add_option("-o,--output", cli->output, "Output folder (appearance.txt, blobs.jsonl, overlay.png)")->required();
  blobs->add_option("--frames", cli->frames, "A:B fits frames A..B-1; A: to the end");
  blobs->add_option("--poses", cli->poses, "truth (the sequence's groundtruth/poses.csv) or a `pirouette track` output folder")
      ->capture_default_str();
  blobs->add_option("--appearance", cli->appearance, "Use this appearance model instead of learning one");
  blobs->add_option("--learn-frames", cli->learn_frames, "Frames the appearance is learned from (0: the body model's layout, never learned)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  blobs->add_option("--em-iterations", cli->em_iterations, "Blob EM iterations per frame")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  blobs->add_option("--em-block", cli->em_block, "Blob EM fits blocks of K x K x K voxels, each as one weighted voxel (1: every voxel)")
      ->check(CLI::Range(1, 8))
      ->capture_default_str();
  addCoarseFitOptions(blobs, cli->coarse_stride, cli->coarse_iterations);
  blobs->add_option("--overlay-frame", cli->overlay_frame, "Frame of overlay.png (default: the first)");
  blobs->add_option("--voxel", cli->voxel, "Visual hull voxel size (m)")->check(CLI::Range(0.002, 0.5))->capture_default_str();
  blobs->add_option("--foreground", cli->foreground, "auto | silhouettes | background")->capture_default_str();
  blobs->add_flag("--refine", cli->refine, "Also refine every given pose by articulated EM and report how far the joints move");
  blobs->add_option("--refine-geometry", cli->refine_geometry,
                    "--refine places layout (the body file's geometry with the learned colours, as track does) or learned blobs")
      ->check(CLI::IsMember({"layout", "learned"}))
      ->capture_default_str();
  addRefineOptions(blobs, cli->refine_options);
  blobs->add_flag("--layout", cli->layout,
                  "Learn the appearance without split/merge and write its geometry as a body file's blob lines, OUT/layout.txt");
  blobs->add_flag("--force", cli->force, "Write into a non-empty output folder");
  blobs->callback([cli, &global] {
    if (cli->layout && (!cli->appearance.empty() || cli->learn_frames == 0))
      throw Error("blobs: --layout learns the layout, so it takes neither --appearance nor --learn-frames 0");
    io::checkOutputFolder(cli->output, cli->force);
    BlobsRun(global, *cli).run();
  });
}

}  // namespace pirouette::app
