// The tracker end to end, as a user runs it: the built-in choreography learned, its test phrase
// filmed in the studio, tracked with no ground truth, then scored against the ground truth.
#include <filesystem>
#include <fstream>
#include <iterator>
#include <regex>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "support/run_cli.h"

namespace pirouette {
namespace {

using testing::runCli;

constexpr int kFrames = 60;
constexpr int kBlackoutFirst = 30, kBlackoutEnd = 40;  // the lights go out for a third of a second
// The jump cut: from frame kCut on, the film shows the phrase from kCutTo on (0.7 m away).
constexpr int kCut = 30, kCutTo = 300;
constexpr int kRecoveryFrames = 5;  // the stated bound: tracking again within this many frames

class CliTrack : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = std::filesystem::temp_directory_path() / ("pirouette_track_cli_" + std::to_string(::getpid()));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
    const std::string d = dir_.string();
    const auto run = [](const std::string& step) {
      const auto result = runCli(step);
      ASSERT_EQ(result.exit_code, 0) << step << "\n" << result.err;
    };
    run("choreo training --duration 120 -o " + d + "/training.bvh");
    run("learn -o " + d + "/model.motion " + d + "/training.bvh");
    run("choreo test -o " + d + "/test.bvh");
    run("render --motion " + d + "/test.bvh -o " + d + "/seq --frames 0:" + std::to_string(kFrames) + " --background-frames 5");
    writeJumpCut(dir_ / "test.bvh", dir_ / "cut.bvh");
    run("render --motion " + d + "/cut.bvh -o " + d + "/cut --background-frames 5");
  }
  static void TearDownTestSuite() { std::filesystem::remove_all(dir_); }

  static double summaryValue(const std::string& line, const std::string& key) {
    std::smatch match;
    const std::regex pattern(key + "=([0-9.]+)");
    if (!std::regex_search(line, match, pattern)) return NAN;
    return std::stod(match[1]);
  }

  static std::vector<nlohmann::json> track(const std::filesystem::path& out) {
    std::vector<nlohmann::json> frames;
    std::ifstream in(out / "track.jsonl");
    for (std::string line; std::getline(in, line);) frames.push_back(nlohmann::json::parse(line));
    return frames;
  }

  // The take with a jump cut: frames [0, kCut) of `take`, then frames from kCutTo on, as one
  // BVH (so one render films both parts with one rig, framed to hold them both).
  static void writeJumpCut(const std::filesystem::path& take, const std::filesystem::path& cut) {
    std::ifstream in(take);
    std::ofstream out(cut);
    std::string line;
    while (std::getline(in, line) && line.rfind("Frames:", 0) != 0) out << line << '\n';
    std::getline(in, line);
    out << "Frames: " << kFrames << '\n' << line << '\n';  // the frame time
    std::vector<std::string> frames;
    while (std::getline(in, line)) frames.push_back(line);
    for (int f = 0; f < kFrames; ++f) out << frames.at(f < kCut ? f : kCutTo + f - kCut) << '\n';
  }

  static inline std::filesystem::path dir_;
};

// The accuracy bounds are what the tracker reaches today with some margin — measured 120 mm
// average max-joint and 54 mm mean-joint error on lavapipe — not the paper's 13 mm: they guard
// against regressions and against a tracker that is not on the body at all (the rest pose at
// the origin scores > 700 mm here). On an ordinary sequence a
// frame may still be lost when every blob EM start was wrong (the estimate drifted off), but the
// search finds the body again in that same frame.
TEST_F(CliTrack, TracksTheTestPhraseWithoutGroundTruthAndScoresIt) {
  const std::string d = dir_.string();
  const auto tracked = runCli("track " + d + "/seq --model " + d + "/model.motion -o " + d + "/out");
  ASSERT_EQ(tracked.exit_code, 0) << tracked.err;
  EXPECT_NE(tracked.out.find("track frames=60 filter=vlmm particles=1000"), std::string::npos) << tracked.out;
  for (const char* file : {"track.jsonl", "joints3d.csv", "poses.bvh", "run.json", "appearance.txt"})
    EXPECT_TRUE(std::filesystem::exists(dir_ / "out" / file)) << file;
  const auto frames = track(dir_ / "out");
  EXPECT_EQ(frames.size(), static_cast<std::size_t>(kFrames));
  for (const auto& frame : frames) {
    if (frame.at("lost").get<bool>()) {
      EXPECT_TRUE(frame.at("recovered").get<bool>()) << "frame " << frame.at("frame");
    }
  }
  const auto scored = runCli("eval " + d + "/out " + d + "/seq");
  ASSERT_EQ(scored.exit_code, 0) << scored.err;
  EXPECT_LT(summaryValue(scored.out, "max_joint_mm_avg"), 200) << scored.out;
  EXPECT_LT(summaryValue(scored.out, "mean_joint_mm_avg"), 80) << scored.out;
  EXPECT_LE(summaryValue(scored.out, "lost_frames"), kFrames / 10) << scored.out;
  EXPECT_TRUE(std::filesystem::exists(dir_ / "out" / "error.png"));
  EXPECT_TRUE(std::filesystem::exists(dir_ / "out" / "report.json"));
}

TEST_F(CliTrack, ABlackoutIsFlaggedLostAndRecoveredFrom) {
  const std::filesystem::path seq = dir_ / "dark";
  std::filesystem::copy(dir_ / "seq", seq, std::filesystem::copy_options::recursive);
  for (const auto& camera : std::filesystem::directory_iterator(seq / "images")) {
    for (int f = kBlackoutFirst; f < kBlackoutEnd; ++f) {
      const auto path = camera.path() / cv::format("%06d.png", f);
      cv::Mat image = cv::imread(path.string());
      image.setTo(cv::Scalar::all(0));
      ASSERT_TRUE(cv::imwrite(path.string(), image));
    }
  }
  const auto tracked = runCli("track " + seq.string() + " --model " + dir_.string() + "/model.motion -o " +
                              (dir_ / "dark_out").string());
  ASSERT_EQ(tracked.exit_code, 0) << tracked.err;
  const auto frames = track(dir_ / "dark_out");
  ASSERT_EQ(frames.size(), static_cast<std::size_t>(kFrames));
  for (const auto& frame : frames) {
    const int f = frame.at("frame");
    if (f < kBlackoutFirst) {  // lost only when its own search found the body again (above)
      if (frame.at("lost").get<bool>()) {
        EXPECT_TRUE(frame.at("recovered").get<bool>()) << "frame " << f;
      }
    } else if (f < kBlackoutEnd) {
      EXPECT_TRUE(frame.at("lost").get<bool>()) << "frame " << f;
      EXPECT_FALSE(frame.at("recovered").get<bool>()) << "frame " << f;
    }
  }
  // The recovery search runs on the first frame with light again and takes hold there.
  EXPECT_TRUE(frames[kBlackoutEnd].at("recovered").get<bool>());
  EXPECT_FALSE(frames[kBlackoutEnd].at("lost").get<bool>());
  EXPECT_NE(tracked.err.find("recovered"), std::string::npos) << tracked.err;
}

// A jump cut puts the subject 0.7 m away, leaning into an arabesque, from one frame to the
// next: the failure test flags it within kRecoveryFrames frames of the cut.
TEST_F(CliTrack, AJumpCutIsFlagged) {
  const auto tracked = runCli("track " + (dir_ / "cut").string() + " --model " + dir_.string() + "/model.motion -o " +
                              (dir_ / "cut_out").string());
  ASSERT_EQ(tracked.exit_code, 0) << tracked.err;
  const auto frames = track(dir_ / "cut_out");
  ASSERT_EQ(frames.size(), static_cast<std::size_t>(kFrames));
  bool flagged = false;
  for (int f = kCut; f < kCut + kRecoveryFrames; ++f) flagged = flagged || frames[f].at("lost").get<bool>();
  EXPECT_TRUE(flagged) << "the cut was not flagged within " << kRecoveryFrames << " frames";
}

// What recovering from the cut means: within kRecoveryFrames frames the error is back to that of
// ordinary tracking (the bound of the first test). Measured on lavapipe: 136 mm average
// max-joint after the recovery. (Before the search refined its starts by articulated EM it
// found the place but not the heading or the forward lean, and stayed at 600–950 mm.)
TEST_F(CliTrack, AfterAJumpCutTheErrorReturnsToOrdinaryTracking) {
  const std::string out = (dir_ / "cut_out_scored").string(), seq = (dir_ / "cut").string();
  ASSERT_EQ(runCli("track " + seq + " --model " + dir_.string() + "/model.motion -o " + out).exit_code, 0);
  ASSERT_EQ(runCli("eval " + out + " " + seq).exit_code, 0);
  std::ifstream report(std::filesystem::path(out) / "report.json");
  const auto per_frame = nlohmann::json::parse(report).at("per_frame");
  double sum = 0;
  int count = 0;
  for (std::size_t i = 0; i < per_frame.at("frame").size(); ++i) {
    if (per_frame.at("frame")[i].get<int>() >= kCut + kRecoveryFrames) sum += per_frame.at("max_mm")[i].get<double>(), ++count;
  }
  ASSERT_GT(count, 0);
  EXPECT_LT(sum / count, 200) << "average max-joint error after the recovery";
}

// --view shows the frames in the viewer's window as they are tracked (under Xvfb here) and
// changes nothing in what is tracked; without a display it says so before writing anything.
TEST_F(CliTrack, ViewWatchesTheTrackingWithoutChangingIt) {
  const std::string d = dir_.string(), args = "track " + d + "/seq --model " + d + "/model.motion --frames 0:6 --particles 100 -o ";
  const auto blind = runCli(args + d + "/view_none --view", "-u DISPLAY -u WAYLAND_DISPLAY");
  EXPECT_EQ(blind.exit_code, 1);
  EXPECT_NE(blind.err.find("display"), std::string::npos) << blind.err;
  EXPECT_FALSE(std::filesystem::exists(dir_ / "view_none" / "track.jsonl"));
  if (std::system("command -v xvfb-run >/dev/null 2>&1") != 0) GTEST_SKIP() << "xvfb-run is not installed (Debian: xvfb, xauth)";
  const auto viewed = runCli(args + d + "/viewed --view", "xvfb-run -a -s '-screen 0 1280x1024x24'");
  ASSERT_EQ(viewed.exit_code, 0) << viewed.err;
  ASSERT_EQ(runCli(args + d + "/plain").exit_code, 0);
  const auto with_view = track(dir_ / "viewed"), without = track(dir_ / "plain");
  ASSERT_EQ(with_view.size(), 6u);
  ASSERT_EQ(with_view.size(), without.size());
  for (std::size_t f = 0; f < without.size(); ++f) EXPECT_EQ(with_view[f].at("pose"), without[f].at("pose")) << "frame " << f;
}

// The benchmark's report holds both backends' runs with the pipeline's stages (times are not
// asserted: they are measured, not tested).
TEST_F(CliTrack, BenchTrackReportsEveryStageOnBothBackends) {
  const std::string d = dir_.string();
  const auto bench = runCli("bench track " + d + "/seq --model " + d + "/model.motion --frames 0:3 --particles 50,80 --json");
  ASSERT_EQ(bench.exit_code, 0) << bench.err;
  const nlohmann::json report = nlohmann::json::parse(bench.out);
  for (const char* backend : {"vulkan", "cpu"}) {
    if (report.at(backend).is_object()) {  // a machine without Vulkan says why
      EXPECT_TRUE(report.at(backend).contains("unavailable")) << backend;
      continue;
    }
    ASSERT_EQ(report.at(backend).size(), 2u) << backend;
    EXPECT_EQ(report.at(backend)[1].at("particles"), 80);
    for (const auto& run : report.at(backend)) {
      EXPECT_EQ(run.at("frames"), 3);
      for (const char* stage : {"hull", "search", "blob_em", "propagate", "evaluate", "estimate", "resample"})
        EXPECT_TRUE(run.at("stages").contains(stage)) << backend << " " << stage;
      EXPECT_GT(run.at("fps").get<double>(), 0);
      // Vulkan: at least the hull, blob EM and particle KL submissions on an ordinary frame, each
      // with at least one dispatch; the CPU reference touches no device.
      const auto& work = run.at("device_work_per_frame");
      const double submits = work.at("submits_median"), dispatches = work.at("dispatches_median");
      // Device time comes from the passes' timestamps, per pipeline stage; none on the CPU.
      const auto& device = run.at("device_stages");
      if (std::string(backend) == "vulkan") {
        EXPECT_GE(submits, 3) << work;
        EXPECT_GE(dispatches, submits) << work;
        for (const char* stage : {"hull", "blob_em", "evaluate", "search"}) {
          ASSERT_TRUE(device.contains(stage)) << device;
          EXPECT_GT(device.at(stage).at("median_ms").get<double>(), 0) << stage;
        }
      } else {
        EXPECT_EQ(submits, 0) << work;
        EXPECT_EQ(dispatches, 0) << work;
        EXPECT_TRUE(device.empty()) << device;
      }
    }
  }
  EXPECT_EQ(runCli("bench track " + d + "/seq --model " + d + "/model.motion --particles 10,x").exit_code, 1);
}

// compare --seeds: every filter once per seed into its own folder, and the table's figures the
// means of those runs' own reports.
TEST_F(CliTrack, CompareWithSeveralSeedsAveragesTheRunsOfEachSeed) {
  const std::filesystem::path out = dir_ / "compare";
  const auto compared = runCli("--seed 3 compare " + (dir_ / "seq").string() + " --model " + dir_.string() + "/model.motion -o " +
                               out.string() + " --frames 0:4 --seeds 2");
  ASSERT_EQ(compared.exit_code, 0) << compared.err;
  std::ifstream file(out / "compare.json");
  const auto json = nlohmann::json::parse(file);
  for (const std::string filter : {"vlmm", "apf", "condensation"}) {
    SCOPED_TRACE(filter);
    const auto& run = json.at("runs").at(filter);
    ASSERT_EQ(run.at("seeds").size(), 2u);
    double sum = 0;
    for (int s = 0; s < 2; ++s) {
      const auto& seeded = run.at("seeds")[s];
      EXPECT_EQ(seeded.at("seed").get<int>(), 3 + s);
      std::ifstream report(out / (filter + "-seed" + std::to_string(3 + s)) / "report.json");
      ASSERT_TRUE(report) << "no report for seed " << 3 + s;
      const double own = nlohmann::json::parse(report).at("summary").at("max_joint_mm_avg").get<double>();
      EXPECT_NEAR(seeded.at("max_joint_mm_avg").get<double>(), own, 1e-3);
      sum += seeded.at("max_joint_mm_avg").get<double>();
    }
    EXPECT_NEAR(run.at("max_joint_mm_avg").get<double>(), sum / 2, 1e-9);
    EXPECT_NEAR(summaryValue(compared.out, filter), sum / 2, 0.05) << compared.out;
  }
  EXPECT_NE(compared.out.find("Means over 2 seeds"), std::string::npos) << compared.out;
  EXPECT_TRUE(std::filesystem::exists(out / "compare.png"));
  const auto bad = runCli("compare " + (dir_ / "seq").string() + " --model " + dir_.string() + "/model.motion -o " +
                          (dir_ / "bad_compare").string() + " --seeds 0");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("--seeds"), std::string::npos) << bad.err;
}

// compare --no-refine runs the filters as `track --no-refine` does (the paper's weighted-mean
// estimates), with the propagation options given: the VLMM run's joints are that track's to the
// digit, and not the refined one's nor those of the default velocity pull.
TEST_F(CliTrack, CompareWithoutRefinementRunsEachFilterAsTrackDoes) {
  const std::string d = dir_.string();
  const auto readAll = [](const std::filesystem::path& path) {
    std::ifstream in(path);
    return std::string(std::istreambuf_iterator<char>(in), {});
  };
  const std::string plain_options = " --frames 0:3 --no-refine --velocity-pull 0";
  const auto compared = runCli("compare " + d + "/seq --model " + d + "/model.motion -o " + d + "/compare_plain" + plain_options);
  ASSERT_EQ(compared.exit_code, 0) << compared.err;
  const auto plain = runCli("track " + d + "/seq --model " + d + "/model.motion -o " + d + "/track_plain" + plain_options);
  ASSERT_EQ(plain.exit_code, 0) << plain.err;
  const auto pulled = runCli("track " + d + "/seq --model " + d + "/model.motion -o " + d + "/track_pulled --frames 0:3 --no-refine");
  ASSERT_EQ(pulled.exit_code, 0) << pulled.err;
  const auto refined = runCli("track " + d + "/seq --model " + d + "/model.motion -o " + d + "/track_refined --frames 0:3");
  ASSERT_EQ(refined.exit_code, 0) << refined.err;
  const std::string joints = readAll(dir_ / "compare_plain" / "vlmm" / "joints3d.csv");
  ASSERT_FALSE(joints.empty());
  EXPECT_EQ(joints, readAll(dir_ / "track_plain" / "joints3d.csv"));
  EXPECT_NE(joints, readAll(dir_ / "track_pulled" / "joints3d.csv"));
  EXPECT_NE(joints, readAll(dir_ / "track_refined" / "joints3d.csv"));
}

TEST_F(CliTrack, BadInputsAreClearErrors) {
  const std::string d = dir_.string();
  auto bad = runCli("track " + d + "/seq --model " + d + "/nope.motion -o " + d + "/bad");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("nope.motion"), std::string::npos) << bad.err;
  bad = runCli("track " + d + "/seq --model " + d + "/model.motion -o " + d + "/bad --filter kalman");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("unknown filter 'kalman'"), std::string::npos) << bad.err;
  bad = runCli("track " + d + "/seq --model " + d + "/model.motion -o " + d + "/bad --frames 70:80");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("--frames 70:80"), std::string::npos) << bad.err;
  EXPECT_FALSE(std::filesystem::exists(dir_ / "bad" / "track.jsonl"));
  bad = runCli("track " + d + "/seq --model " + d + "/model.motion -o " + d + "/bad --velocity-pull 2");
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("--velocity-pull"), std::string::npos) << bad.err;
  EXPECT_FALSE(std::filesystem::exists(dir_ / "bad" / "track.jsonl"));
  bad = runCli("track " + d + "/seq --model " + d + "/model.motion -o " + d + "/bad --max-divergence 0");
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("--max-divergence"), std::string::npos) << bad.err;
  EXPECT_FALSE(std::filesystem::exists(dir_ / "bad" / "track.jsonl"));
}

}  // namespace
}  // namespace pirouette
