// `pirouette eval`: scoring on synthetic cases whose errors are known exactly (the ground
// truth moved by known vectors), the failure and speed figures from track.jsonl, the plots,
// and the command line as a user meets it.
#include "io/report.h"

#include <filesystem>
#include <fstream>
#include <unistd.h>

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include "body/kinematics.h"
#include "core/error.h"
#include "core/text_lines.h"
#include "io/render_sequence.h"
#include "support/error_of.h"
#include "support/run_cli.h"

namespace pirouette::io {
namespace {

namespace fs = std::filesystem;

using testing::errorOf;

// Known errors: every joint is off by (3, −4, 12) mm (|·| = 13 mm), the first joint by twice
// that, so each frame's max is 26 mm and its mean (26 + 18·13) / 19 mm.
const Eigen::Vector3d kOffset(0.003, -0.004, 0.012);
constexpr double kMax = 26.0, kMean = (26.0 + 18 * 13.0) / 19;
constexpr int kJoints = 19;

JointTable truthTable(int frames) {
  JointTable table;
  for (int j = 0; j < kJoints; ++j) table.names.push_back(fmt::format("j{}", j));
  for (int f = 0; f < frames; ++f)
    for (int j = 0; j < kJoints; ++j) table.frames[f][table.names[j]] = Eigen::Vector3d(0.1 * j, 0.05 * f, 1.0 + 0.01 * j);
  return table;
}

JointTable offsetTable(const JointTable& truth) {
  JointTable tracked = truth;
  for (auto& [frame, joints] : tracked.frames)
    for (auto& [name, p] : joints) p += name == "j0" ? 2 * kOffset : kOffset;
  return tracked;
}

// Frames 0..10: lost on 3–4 (recovered on 5) and from 8 to the end; 1000 + 100·f particle
// evaluations (average 1500); 20 ms each (50 fps).
std::vector<TrackFrame> trackFrames() {
  std::vector<TrackFrame> track;
  for (int f = 0; f <= 10; ++f) {
    TrackFrame frame;
    frame.frame = f;
    frame.lost = f == 3 || f == 4 || f >= 8;
    frame.recovered = f == 5;
    frame.particle_evaluations = 1000 + 100 * f;
    frame.frame_ms = 20.0;
    track.push_back(frame);
  }
  return track;
}

// The known case with one tracked frame (10) and two truth frames (11, 12) the other lacks,
// and a joint only the track has.
Evaluation knownCase() {
  const JointTable truth = truthTable(13);
  JointTable tracked = offsetTable(truth);
  tracked.frames.erase(11);
  tracked.frames.erase(12);
  JointTable truth_without_10 = truth;
  truth_without_10.frames.erase(10);
  tracked.names.push_back("extra");
  tracked.frames[0]["extra"] = Eigen::Vector3d::Zero();
  return evaluate(tracked, truth_without_10, trackFrames());
}

TEST(Evaluate, KnownOffsetsGiveExactMillimetres) {
  const Evaluation e = knownCase();
  ASSERT_EQ(e.frames.size(), 10u);
  for (std::size_t i = 0; i < e.frames.size(); ++i) {
    EXPECT_EQ(e.frames[i], static_cast<int>(i));
    EXPECT_NEAR(e.max_mm[i], kMax, 1e-9);
    EXPECT_NEAR(e.mean_mm[i], kMean, 1e-9);
  }
  EXPECT_NEAR(e.max_mm_avg, kMax, 1e-9);
  EXPECT_NEAR(e.mean_mm_avg, kMean, 1e-9);
  EXPECT_EQ(e.joints.size(), static_cast<std::size_t>(kJoints));
  EXPECT_EQ(e.joints_only_tracked, std::vector<std::string>{"extra"});
  EXPECT_TRUE(e.joints_only_truth.empty());
  EXPECT_EQ(e.frames_only_tracked, 1);
  EXPECT_EQ(e.frames_only_truth, 2);
  EXPECT_EQ(e.lost, (std::vector<bool>{false, false, false, true, true, false, false, false, true, true}));
}

// A frame lost and found again by its own search (the tracker's drift test) is a loss of one
// frame that ended in a recovery: two in a row are two losses, as the tracker counts them.
TEST(Evaluate, AFrameLostAndRecoveredAtOnceIsOneRecoveredLoss) {
  std::vector<TrackFrame> track = trackFrames();
  for (TrackFrame& frame : track) frame.lost = frame.frame == 6 || frame.frame == 7, frame.recovered = frame.lost;
  const JointTable truth = truthTable(11);
  const Evaluation e = evaluate(offsetTable(truth), truth, track);
  ASSERT_EQ(e.losses.size(), 2u);
  EXPECT_EQ(e.losses[0].first_frame, 6);
  EXPECT_EQ(e.losses[0].frames, 1);
  EXPECT_TRUE(e.losses[0].recovered);
  EXPECT_EQ(e.losses[1].first_frame, 7);
  EXPECT_EQ(e.recoveries, 2);
  EXPECT_EQ(e.lost_frames, (std::vector<int>{6, 7}));
}

TEST(Evaluate, LossesRecoveriesParticlesAndSpeedComeFromTheTrack) {
  const Evaluation e = knownCase();
  EXPECT_EQ(e.lost_frames, (std::vector<int>{3, 4, 8, 9, 10}));
  ASSERT_EQ(e.losses.size(), 2u);
  EXPECT_EQ(e.losses[0].first_frame, 3);
  EXPECT_EQ(e.losses[0].frames, 2);
  EXPECT_TRUE(e.losses[0].recovered);
  EXPECT_EQ(e.losses[1].first_frame, 8);
  EXPECT_EQ(e.losses[1].frames, 3);
  EXPECT_FALSE(e.losses[1].recovered);
  EXPECT_EQ(e.recoveries, 1);
  EXPECT_DOUBLE_EQ(e.particle_evals, 1500.0);
  EXPECT_DOUBLE_EQ(e.fps, 50.0);
  EXPECT_EQ(summaryLine(e),
            "max_joint_mm_avg=26.00 mean_joint_mm_avg=13.68 lost_frames=5 recoveries=1 particle_evals=1500.0 fps=50.0");
}

TEST(Evaluate, NothingInCommonIsAClearError) {
  const JointTable truth = truthTable(3);
  JointTable renamed;
  renamed.names = {"head"};
  renamed.frames[0]["head"] = Eigen::Vector3d::Zero();
  EXPECT_NE(errorOf([&] { evaluate(renamed, truth, {}); }).find("no joint in common: the track has head, the ground truth j0,"),
            std::string::npos);
  JointTable later = offsetTable(truth);
  later.frames = {{7, later.frames[0]}};
  EXPECT_NE(errorOf([&] { evaluate(later, truth, {}); }).find("no frame in common: the track has frames 7..7, the ground truth 0..2"),
            std::string::npos);
  EXPECT_NE(errorOf([&] { groundTruthPath("/nonexistent/seq"); }).find("/nonexistent/seq/groundtruth/joints3d.csv: no ground truth"),
            std::string::npos);
}

TEST(Evaluate, ATrackWithoutTimingsHasNoSpeed) {
  std::vector<TrackFrame> track = trackFrames();
  for (TrackFrame& frame : track) frame.frame_ms = std::numeric_limits<double>::quiet_NaN();
  const JointTable truth = truthTable(11);
  const Evaluation e = evaluate(offsetTable(truth), truth, track);
  EXPECT_TRUE(std::isnan(e.fps));
  EXPECT_TRUE(reportJson(e, "out", "gt")["summary"]["fps"].is_null());
  EXPECT_NE(summaryLine(e).find(" fps=nan"), std::string::npos);
}

TEST(Report, JsonHasTheSummaryAndPerFrameArrays) {
  const auto report = nlohmann::json::parse(reportJson(knownCase(), "out/", "seq/groundtruth/joints3d.csv").dump());
  EXPECT_EQ(report["format"], "pirouette-report 1");
  EXPECT_EQ(report["groundtruth"], "seq/groundtruth/joints3d.csv");
  const auto& summary = report["summary"];
  EXPECT_EQ(summary["frames"], 10);
  EXPECT_DOUBLE_EQ(summary["max_joint_mm_avg"].get<double>(), 26.0);
  EXPECT_NEAR(summary["mean_joint_mm_avg"].get<double>(), kMean, 1e-3);
  EXPECT_EQ(summary["lost_frames"], 5);
  EXPECT_EQ(summary["recoveries"], 1);
  EXPECT_EQ(summary["particle_evals"], 1500.0);
  EXPECT_EQ(summary["fps"], 50.0);
  EXPECT_EQ(summary["frames_only_tracked"], 1);
  EXPECT_EQ(summary["frames_only_truth"], 2);
  EXPECT_EQ(report["losses"][1], (nlohmann::json{{"first_frame", 8}, {"frames", 3}, {"recovered", false}}));
  for (const char* array : {"frame", "max_mm", "mean_mm", "lost"}) EXPECT_EQ(report["per_frame"][array].size(), 10u) << array;
  EXPECT_EQ(report["per_frame"]["lost"][3], true);
}

TEST(Plot, SvgAndPictureShowTheCurvesTheAxesAndTheLostFrames) {
  const Evaluation e = knownCase();
  Plot plot = errorPlot({{"", &e}});
  ASSERT_EQ(plot.series.size(), 2u);
  EXPECT_EQ(plot.series[0].name, "max");
  EXPECT_TRUE(plot.series[1].dashed);
  ASSERT_EQ(plot.bands.size(), 2u);  // frames 3–4 and 8–10
  EXPECT_EQ(plot.bands[1].from, 7.5);
  EXPECT_EQ(plot.bands[1].to, 10.5);
  plot.title = "errors <&> \"quoted\"";

  const std::string svg = plotSvg(plot);
  EXPECT_EQ(svg.rfind("<svg xmlns=\"http://www.w3.org/2000/svg\"", 0), 0u);
  EXPECT_EQ(svg.substr(svg.size() - 7), "</svg>\n");
  EXPECT_NE(svg.find("errors &lt;&amp;&gt; &quot;quoted&quot;"), std::string::npos);
  EXPECT_NE(svg.find(">joint error (mm)</text>"), std::string::npos);
  EXPECT_NE(svg.find(">frame</text>"), std::string::npos);
  EXPECT_NE(svg.find(">30</text>"), std::string::npos);  // the error axis rounds 26 mm up to a tick
  EXPECT_NE(svg.find(">lost</text>"), std::string::npos);
  EXPECT_EQ(std::count(svg.begin(), svg.end(), '<') , std::count(svg.begin(), svg.end(), '>'));
  std::size_t polylines = 0;
  for (std::size_t at = svg.find("<polyline"); at != std::string::npos; at = svg.find("<polyline", at + 1)) ++polylines;
  EXPECT_EQ(polylines, 2u);

  const cv::Mat image = plotImage(plot);
  ASSERT_EQ(image.size(), cv::Size(plot.width, plot.height));
  // Somewhere the max curve's colour (tab10 blue, BGR) is drawn; the picture is not blank.
  cv::Mat blue;
  cv::inRange(image, cv::Scalar(170, 110, 20), cv::Scalar(200, 130, 40), blue);
  EXPECT_GT(cv::countNonZero(blue), 100);
}

TEST(Plot, SeveralRunsShareOnePicture) {
  const Evaluation a = knownCase();
  const JointTable truth = truthTable(11);
  const Evaluation b = evaluate(truth, truth, {});
  const Plot plot = errorPlot({{"vlmm", &a}, {"condensation", &b}});
  ASSERT_EQ(plot.series.size(), 4u);
  EXPECT_EQ(plot.series[2].name, "condensation max");
  EXPECT_EQ(plot.series[2].colour, 1);
  EXPECT_EQ(plot.bands.front().colour, 0);  // the lost frames in their run's colour
  const std::string svg = plotSvg(plot);
  EXPECT_NE(svg.find(">condensation mean</text>"), std::string::npos);
  EXPECT_EQ(plotImage(plot).cols, plot.width);
}

// ---- files and the command line --------------------------------------------------------

class TempDir {
 public:
  explicit TempDir(const std::string& name)
      : path_(fs::temp_directory_path() / ("pirouette_" + name + "_" + std::to_string(::getpid()))) {
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

// A TrackWriter run of the rest pose walking along x, and the ground truth it would be
// scored against: the same joints moved by the known offsets, one frame longer.
void writeKnownRun(const fs::path& out, const fs::path& seq) {
  const body::BodyModel& model = body::BodyModel::builtin();
  std::vector<std::string> names;
  for (const auto& [name, point] : groundTruthPoints(model)) names.push_back(name);
  TrackWriter writer(out, model, names, TrackRun{"vlmm", 30.0});
  fs::create_directories(seq / "groundtruth");
  std::ofstream truth(seq / "groundtruth" / "joints3d.csv");
  truth << "frame,joint,x,y,z\n";
  std::vector<TrackFrame> track = trackFrames();
  for (int f = 0; f <= 11; ++f) {
    Eigen::VectorXd pose = model.restPose();
    pose[0] = 0.02 * f;
    pose[2] = 1.0;
    std::vector<Eigen::Vector3d> joints, moved;
    for (const auto& [name, point] : groundTruthPoints(model)) {
      joints.push_back(body::pointPosition(body::forwardKinematics(model, pose), point));
      moved.push_back(joints.back() - (moved.empty() ? 2 * kOffset : kOffset));
    }
    truth << jointRows(f, names, moved);
    if (f > 10) continue;
    track[f].pose = pose;
    track[f].joints = joints;
    writer.write(track[f]);
  }
  writer.finish();
}

TEST(EvaluateRun, APerfectTrackOfARenderedSequenceScoresZero) {
  // The renderer's ground truth and the tracker's joints3d.csv are one format: the track
  // that reproduces the performance's poses scores 0 mm (to the 6 written decimals).
  const TempDir dir("eval_rendered");
  Performance performance{body::BodyModel::builtin(), {}, 30.0, "test"};
  for (int f = 0; f < 3; ++f) {
    Eigen::VectorXd pose = performance.subject.restPose();
    pose.head<3>() = Eigen::Vector3d(0.1 * f, 0, 1.0);
    pose[performance.subject.poseIndex("l_shin.flex")] = 0.3 * f;
    performance.poses.push_back(pose);
  }
  RenderOptions options;
  options.cameras = 1;
  options.width = 32;
  options.height = 24;
  options.background_frames = 1;
  renderSequence(performance, options, dir.path() / "seq");
  std::vector<std::string> names;
  for (const auto& [name, point] : groundTruthPoints(performance.subject)) names.push_back(name);
  TrackWriter writer(dir.path() / "out", performance.subject, names, TrackRun{"vlmm", 30.0});
  for (int f = 0; f < 3; ++f) {
    TrackFrame frame;
    frame.frame = f;
    frame.pose = performance.poses[f];
    const auto segments = body::forwardKinematics(performance.subject, frame.pose);
    for (const auto& [name, point] : groundTruthPoints(performance.subject)) frame.joints.push_back(body::pointPosition(segments, point));
    writer.write(frame);
  }
  writer.finish();
  const Evaluation e = evaluateRun(dir.path() / "out", dir.path() / "seq");
  EXPECT_EQ(e.frames.size(), 3u);
  EXPECT_EQ(e.joints, names);
  EXPECT_LT(e.max_mm_worst, 2e-3);
}

TEST(CliEval, WritesTheReportAndPlotsAndEndsWithOneSummaryLine) {
  const TempDir dir("eval_cli");
  writeKnownRun(dir.path() / "out", dir.path() / "seq");
  const auto result = testing::runCli("eval " + (dir.path() / "out").string() + " " + (dir.path() / "seq").string());
  ASSERT_EQ(result.exit_code, 0) << result.err;
  // Written with 6 decimals (µm), so the figures are the known ones to the printed digits.
  EXPECT_EQ(result.out, "max_joint_mm_avg=26.00 mean_joint_mm_avg=13.68 lost_frames=5 recoveries=1 particle_evals=1500.0 fps=50.0\n");
  EXPECT_NE(result.err.find("1 ground-truth frame(s) were not tracked"), std::string::npos) << result.err;
  const auto report = nlohmann::json::parse(readTextFile(dir.path() / "out" / "report.json"));
  EXPECT_EQ(report["summary"]["frames"], 11);
  EXPECT_EQ(readTextFile(dir.path() / "out" / "error.svg").rfind("<svg", 0), 0u);
  const cv::Mat png = cv::imread((dir.path() / "out" / "error.png").string());
  EXPECT_EQ(png.cols, 800);
  EXPECT_EQ(png.rows, 360);
  // A joints CSV given directly is ground truth too (e.g. from `bvh retarget --csv`).
  const auto direct = testing::runCli("eval " + (dir.path() / "out").string() + " " +
                                      (dir.path() / "seq" / "groundtruth" / "joints3d.csv").string());
  EXPECT_EQ(direct.exit_code, 0) << direct.err;
  EXPECT_EQ(direct.out, result.out);
}

TEST(CliEval, MissingGroundTruthOrTrackIsAOneLineError) {
  const TempDir dir("eval_cli_bad");
  writeKnownRun(dir.path() / "out", dir.path() / "seq");
  fs::create_directories(dir.path() / "bare");
  const std::pair<std::string, std::string> cases[] = {
      {"eval " + (dir.path() / "out").string() + " " + (dir.path() / "bare").string(), "groundtruth/joints3d.csv: no ground truth"},
      {"eval " + (dir.path() / "bare").string() + " " + (dir.path() / "seq").string(), "joints3d.csv: missing"},
  };
  for (const auto& [args, message] : cases) {
    const auto result = testing::runCli(args);
    EXPECT_EQ(result.exit_code, 1) << args;
    EXPECT_NE(result.err.find(message), std::string::npos) << result.err;
    EXPECT_EQ(std::count(result.err.begin(), result.err.end(), '\n'), 1) << result.err;
  }
}

}  // namespace
}  // namespace pirouette::io
