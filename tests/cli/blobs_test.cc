// The observation half of the tracker, as `pirouette blobs` runs it at the ground-truth poses of a
// rendered sequence: the appearance learned with split/merge, the observed blobs fitted where the
// true pose puts the model's, and the failure test on frames where the subject has left, the
// starts are all wrong, or nothing is wrong.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <iterator>
#include <numeric>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "body/body_model.h"
#include "core/embedded_assets.h"
#include "io/track_output.h"
#include "support/run_cli.h"
#include "vision/appearance.h"

namespace pirouette {
namespace {
namespace fs = std::filesystem;
using testing::runCli;

constexpr int kFrames = 40;
constexpr int kEventFirst = 20, kEventEnd = 25;  // the frames something goes wrong in

class CliBlobs : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("pirouette_blobs_cli_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    const std::string d = dir_.string();
    for (const std::string& step : {"choreo test -o " + d + "/test.bvh",
                                    "render --motion " + d + "/test.bvh -o " + d + "/seq --frames 0:" +
                                        std::to_string(kFrames) + " --background-frames " + std::to_string(kEventEnd - kEventFirst)}) {
      const auto result = runCli(step);
      ASSERT_EQ(result.exit_code, 0) << step << "\n" << result.err;
    }
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }

  static std::vector<nlohmann::json> frames(const fs::path& out) {
    std::vector<nlohmann::json> lines;
    std::ifstream in(out / "blobs.jsonl");
    for (std::string line; std::getline(in, line);) lines.push_back(nlohmann::json::parse(line));
    return lines;
  }

  // The share of frames in [first, end) flagged lost.
  static double lostRate(const std::vector<nlohmann::json>& lines, int first, int end) {
    int lost = 0;
    for (int f = first; f < end; ++f) lost += lines.at(f).at("lost").get<bool>();
    return double(lost) / (end - first);
  }

  // Poses written as a track (what `--poses TRACK_DIR` reads), frames [kEventFirst − 1, kEventEnd)
  // changed by `wrong`: from kEventFirst on, every start is wrong.
  template <typename Wrong>
  static fs::path wrongTrack(const std::string& name, Wrong wrong) {
    const fs::path out = dir_ / name;
    fs::create_directories(out);
    std::ofstream track(out / "track.jsonl");
    // The subject's proportions do not matter here: only the pose values are read back.
    for (auto [frame, pose] : io::readPoses(dir_ / "seq" / "groundtruth" / "poses.csv", body::BodyModel::builtin())) {
      std::vector<double> values(pose.data(), pose.data() + pose.size());
      if (frame >= kEventFirst - 1 && frame < kEventEnd) wrong(values);
      track << nlohmann::json{{"frame", frame}, {"pose", values}, {"joints", {{"pelvis", {values[0], values[1], values[2]}}}}}.dump()
            << "\n";
    }
    return out;
  }

  static inline fs::path dir_;
};

// Frames whose observed blobs lie, on average, within 3 cm of where the true pose puts the model's.
int framesWithin3cm(const std::vector<nlohmann::json>& lines) {
  int near = 0;
  for (const auto& line : lines) {
    double sum = 0;
    for (const auto& blob : line.at("blobs")) sum += blob.at("error_m").get<double>();
    near += sum / line.at("blobs").size() <= 0.03;
  }
  return near;
}

// "Fitted observed blob means within 3 cm of where the ground-truth pose puts the model blobs on
// ≥ 95 % of frames", read as: each frame's mean distance over its blobs. One EM iteration from
// the previous frame's true pose — the more EM iterates, the further the blobs slide along the
// hull's ghosts (measured on the test phrase's first 90 frames: 100 % of frames at 1 iteration,
// 98 % at 2, 89 % at 3, 31 % at 5; the closing note of the blobs issue).
TEST_F(CliBlobs, FitsTheBlobsWhereTheTruePosePutsTheModelsAndWritesAnOverlay) {
  const auto result = runCli("blobs " + (dir_ / "seq").string() + " -o " + (dir_ / "out").string() + " --em-iterations 1");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  EXPECT_NE(result.out.find("blobs frames=40"), std::string::npos) << result.out;
  const auto lines = frames(dir_ / "out");
  ASSERT_EQ(lines.size(), static_cast<std::size_t>(kFrames));
  const int near = framesWithin3cm(lines);
  EXPECT_GE(near, std::ceil(0.95 * kFrames)) << near << " of " << kFrames << " frames";
  EXPECT_EQ(lostRate(lines, 0, kFrames), 0.0) << "ordinary frames flagged lost";
  const cv::Mat overlay = cv::imread((dir_ / "out" / "overlay.png").string());
  EXPECT_EQ(overlay.rows, 360);
  EXPECT_EQ(overlay.cols, 4 * 270);  // four cameras, 3:4 tiles
}

// Blob EM on the summary of 2 × 2 × 2 voxel blocks (tracking/voxel_summary.h) in every frame's
// fit: the observed blobs against the true pose, as above. Measured here: 40 of 40 frames
// within 3 cm, the worst frame's mean 2.6 cm.
TEST_F(CliBlobs, FitsOnTheVoxelSummaryStayNearTheTruePose) {
  const auto result = runCli("blobs " + (dir_ / "seq").string() + " -o " + (dir_ / "summary").string() + " --em-iterations 1 --em-block 2");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  const auto lines = frames(dir_ / "summary");
  ASSERT_EQ(lines.size(), static_cast<std::size_t>(kFrames));
  const int near = framesWithin3cm(lines);
  EXPECT_GE(near, std::ceil(0.95 * kFrames)) << near << " of " << kFrames << " frames";
  EXPECT_EQ(lostRate(lines, 0, kFrames), 0.0) << "ordinary frames flagged lost";
}

// --refine: articulated EM from each given pose. At the true poses, with the appearance learned
// there, the likelihood's optimum is the truth: measured, the joints move 3 mm on average (0 on
// most frames, up to 9 mm), with no offset. Given the true poses 4 cm too low, it finds the 4 cm
// (measured 37–44 mm up). Hence --refine-geometry learned: with the skeletal appearance that
// track refines with (the learned colours on the layout's geometry) the joints moved 18.3 mm.
// (With the body model's layout instead, --learn-frames 0, the joints moved 42 mm from the truth
// and the body sank 25 mm, measured with the lean free: the grey layout's bias that the tracker's
// first search inherits. The refinement now holds the lean with the layout, pose_refiner.h.)
TEST_F(CliBlobs, RefiningTheGivenPosesFindsWhereTheLikelihoodPutsThem) {
  const fs::path out = dir_ / "refine";
  auto result = runCli("blobs " + (dir_ / "seq").string() + " -o " + out.string() + " --frames 0:10 --refine --refine-geometry learned");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  const std::string key = "refine_joint_shift_mm_avg=";
  const std::size_t at = result.out.find(key);
  ASSERT_NE(at, std::string::npos) << result.out;
  EXPECT_LT(std::stod(result.out.substr(at + key.size())), 10.0) << result.out;
  const auto lines = frames(out);
  ASSERT_EQ(lines.size(), 10u);
  for (const auto& line : lines) {
    const auto& refine = line.at("refine");
    EXPECT_EQ(refine.at("joints_m").size(), body::BodyModel::builtin().segments().size());
    for (const double axis : refine.at("offset_m")) EXPECT_LT(std::abs(axis), 0.01) << line.at("frame");
  }
  const fs::path low = wrongTrack("low_track", [](std::vector<double>& pose) { pose[2] -= 0.04; });
  const fs::path low_out = dir_ / "refine_low";
  result = runCli("blobs " + (dir_ / "seq").string() + " -o " + low_out.string() + " --frames " + std::to_string(kEventFirst) + ":" +
                  std::to_string(kEventEnd) + " --poses " + low.string() + " --appearance " + (out / "appearance.txt").string() + " --refine");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  for (const auto& line : frames(low_out)) {
    const auto& refine = line.at("refine");
    EXPECT_NEAR(refine.at("offset_m")[2].get<double>(), 0.04, 0.012) << line.at("frame");
    EXPECT_GT(refine.at("score_refined").get<double>(), refine.at("score_given").get<double>()) << line.at("frame");
    // The truth 4 cm above: the refinement climbed toward it, and it still scores above the given pose.
    EXPECT_GT(refine.at("score_truth").get<double>(), refine.at("score_given").get<double>()) << line.at("frame");
  }
}

// Four cameras carve ghosts: volume every camera sees through the body but the body does not fill.
// With --ghost-sigma the refinement takes the voxels its pose's own hull would have but its blobs
// do not hold as such ghosts, and at the true poses it moves the joints less (on the studio's test
// phrase, frames 0–9: 17.5 mm without, 8.7 with 1.75). The silhouettes' term is off here, as it
// was when the rule was measured (with it, 14.8 and 11.9 mm).
TEST_F(CliBlobs, TheGhostsOfThePosesOwnHullKeepTheRefinementNearerTheTruth) {
  const auto shift = [&](const std::string& ghost_sigma) {
    const fs::path out = dir_ / ("ghosts_" + ghost_sigma);
    const auto result = runCli("blobs " + (dir_ / "seq").string() + " -o " + out.string() + " --frames 0:10 --refine --silhouette-weight 0 --ghost-sigma " + ghost_sigma);
    EXPECT_EQ(result.exit_code, 0) << result.err;
    const std::string key = "refine_joint_shift_mm_avg=";
    const std::size_t at = result.out.find(key);
    EXPECT_NE(at, std::string::npos) << result.out;
    return at == std::string::npos ? NAN : std::stod(result.out.substr(at + key.size()));
  };
  const double plain = shift("0"), with_ghosts = shift("1.75");
  EXPECT_LT(with_ghosts, 0.7 * plain) << "without ghosts " << plain << " mm, with " << with_ghosts;
}

// Limbs the voxels alone do not bring back: the poses given with the left arm lowered 0.6 rad
// and the right forearm bent 1 rad more. Refined from them, the pose comes nearer the truth with
// the silhouettes' term (the rays through the arms' true place that no blob meets score and
// pull) than on the voxels alone (both without the hull's ghosts, ghost_sigma 0, as measured).
// Here (frames 20–24) the worst point is 249 mm off before, 91 after on the voxels alone, 69 with
// the silhouettes (pull 1). On `make demo`'s test phrase, frames 20–39:
// 249 → 103 and 71 (the mean 28.7 → 27.3 and 21.3 mm); the arm alone lowered or raised, or the
// forearm alone bent, 96–104 against 69–73.
TEST_F(CliBlobs, TheSilhouettesBringBackWhatTheVoxelsDoNot) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const int elevate = body.poseIndex("l_upper_arm.elevate"), flex = body.poseIndex("r_forearm.flex");
  const fs::path wrong = wrongTrack("arm_track", [&](std::vector<double>& pose) { pose[elevate] -= 0.6, pose[flex] += 1.0; });
  const fs::path learned = dir_ / "silhouettes_appearance";
  const auto learning = runCli("blobs " + (dir_ / "seq").string() + " -o " + learned.string() + " --frames 0:8");
  ASSERT_EQ(learning.exit_code, 0) << learning.err;
  // The worst point's error, mm, averaged over the frames: given, then refined.
  const auto worst = [&](const std::string& weight, const std::string& ghost_sigma = "0") {
    const fs::path out = dir_ / ("silhouettes_" + weight + "_ghosts_" + ghost_sigma);
    const auto result = runCli("blobs " + (dir_ / "seq").string() + " -o " + out.string() + " --frames " + std::to_string(kEventFirst) +
                               ":" + std::to_string(kEventEnd) + " --poses " + wrong.string() + " --appearance " +
                               (learned / "appearance.txt").string() + " --refine --silhouette-weight " + weight + " --ghost-sigma " + ghost_sigma);
    EXPECT_EQ(result.exit_code, 0) << result.err;
    const std::string key = "refine_truth_max_mm=";
    const std::size_t at = result.out.find(key);
    EXPECT_NE(at, std::string::npos) << result.out;
    if (at == std::string::npos) return std::pair<double, double>(NAN, NAN);
    return std::pair<double, double>(std::stod(result.out.substr(at + key.size())), std::stod(result.out.substr(result.out.find("->", at) + 2)));
  };
  const auto [given, voxels_alone] = worst("0");
  const auto [given_again, with_silhouettes] = worst("2");
  EXPECT_GT(given, 200.0);
  EXPECT_EQ(given, given_again);
  EXPECT_LT(with_silhouettes, 0.85 * voxels_alone) << "given " << given << " mm, voxels alone " << voxels_alone;
  // With the hull's ghosts as well (ghost_sigma's default, 1.25) the limbs come back too: here
  // 77.9 mm (75.6 with ghosts on the voxels alone: on these frames the ghosts alone do as well).
  const auto [given_once_more, with_ghosts] = worst("2", "1.25");
  EXPECT_LT(with_ghosts, 0.4 * given_once_more) << "with the silhouettes alone " << with_silhouettes << " mm";
}

// The studio's shirt has short sleeves: each upper arm is blue at the shoulder, skin at the
// elbow, and must end with two blobs in those colours; the plain segments keep their layout's.
TEST_F(CliBlobs, TheSleeveSplitsAndPlainSegmentsDoNot) {
  const fs::path out = dir_ / "split";
  const auto result = runCli("blobs " + (dir_ / "seq").string() + " -o " + out.string() + " --frames 0:8");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  const body::BodyModel& body = body::BodyModel::builtin();  // same segments as the subject's
  std::map<std::string, std::vector<std::vector<double>>> blobs;  // segment → (offset, r, g, b)
  // Held in a variable: a range-for over load(…).blobs() would walk a destroyed temporary's blobs.
  const vision::AppearanceModel learned = vision::AppearanceModel::load(out / "appearance.txt", body);
  for (const vision::AppearanceBlob& b : learned.blobs())
    blobs[body.segments()[b.segment].name].push_back({b.offset, b.colour_mean.x(), b.colour_mean.y(), b.colour_mean.z()});
  for (const char* arm : {"l_upper_arm", "r_upper_arm"}) {
    ASSERT_EQ(blobs[arm].size(), 2u) << arm;
    auto parts = blobs[arm];
    std::sort(parts.begin(), parts.end());
    EXPECT_GT(parts[0][3], parts[0][1] + 0.2) << arm << ": the shoulder half is the sleeve's blue";
    EXPECT_GT(parts[1][1], parts[1][3]) << arm << ": the elbow half is skin (its hull colours blend a little of the sleeve)";
  }
  // One blob each in the body file's layout (forearms: two), and so after learning.
  for (const char* plain : {"l_thigh", "r_thigh", "l_shin", "r_shin", "l_foot", "r_foot"}) EXPECT_EQ(blobs[plain].size(), 1u) << plain;
  for (const char* plain : {"l_forearm", "r_forearm"}) EXPECT_EQ(blobs[plain].size(), 2u) << plain;
  EXPECT_FALSE(fs::exists(out / "layout.txt")) << "only --layout writes one";
}

// --layout measures the layout's geometry: no split, so the sleeves keep one blob each, and
// OUT/layout.txt holds the learned blobs as a body file's blob lines, which give back the same
// appearance geometry when they replace the built-in layout.
TEST_F(CliBlobs, LayoutWritesTheLearnedGeometryAsBodyFileBlobLines) {
  const fs::path out = dir_ / "layout";
  const auto result = runCli("blobs " + (dir_ / "seq").string() + " -o " + out.string() + " --frames 0:8 --layout");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  const body::BodyModel& builtin = body::BodyModel::builtin();
  const vision::AppearanceModel learned = vision::AppearanceModel::load(out / "appearance.txt", builtin);
  ASSERT_EQ(learned.size(), builtin.blobs().size());  // nothing split

  std::string text;  // the built-in body file with the measured blob lines instead of its own
  std::istringstream body_file{std::string(embeddedAsset("body/default.body"))};
  for (std::string line; std::getline(body_file, line);)
    if (line.rfind("blob ", 0) != 0) text += line + "\n";
  std::ifstream layout_file(out / "layout.txt");
  ASSERT_TRUE(layout_file) << "no layout.txt";
  text += std::string(std::istreambuf_iterator<char>(layout_file), {});
  const body::BodyModel measured = body::BodyModel::parse(text, "measured.body");
  const vision::AppearanceModel layout = vision::AppearanceModel::fromLayout(measured);
  ASSERT_EQ(layout.size(), learned.size());
  double moved = 0;  // how far learning moved the blobs from the built-in layout
  for (std::size_t i = 0; i < layout.size(); ++i) {
    const vision::AppearanceBlob &a = layout.blobs()[i], &b = learned.blobs()[i];
    EXPECT_EQ(a.segment, b.segment) << i;
    EXPECT_NEAR(a.offset, b.offset, 1e-4) << i;  // the lines' precision
    EXPECT_LT((a.across - b.across).cwiseAbs().maxCoeff(), 1e-4) << i;
    EXPECT_LT((a.sigma - b.sigma).cwiseAbs().maxCoeff(), 1e-4) << i;
    EXPECT_NEAR(a.weight, b.weight, 1e-3) << i;
    moved = std::max(moved, std::abs(a.offset - builtin.blobs()[i].offset));
  }
  EXPECT_GT(moved, 1e-3);

  for (const std::string& args : {std::string(" --learn-frames 0"), " --appearance " + (out / "appearance.txt").string()}) {
    const auto bad = runCli("blobs " + (dir_ / "seq").string() + " -o " + (dir_ / "bad_layout").string() + " --layout" + args);
    EXPECT_EQ(bad.exit_code, 1) << args;
    EXPECT_NE(bad.err.find("--layout learns the layout"), std::string::npos) << bad.err;
    EXPECT_FALSE(fs::exists(dir_ / "bad_layout")) << "refused before writing anything";
  }
}

// The failure test (tracking/blob_observer.h), rates over the event frames and the others.
TEST_F(CliBlobs, FlagsFramesWithoutTheSubjectADarkCameraOrOnlyWrongStartsAndNoOthers) {
  // The subject leaves: the cameras see the empty room (the sequence's own background frames).
  const fs::path empty = dir_ / "empty";
  fs::copy(dir_ / "seq", empty, fs::copy_options::recursive);
  for (const auto& camera : fs::directory_iterator(empty / "images")) {
    for (int f = kEventFirst; f < kEventEnd; ++f) {
      const fs::path background = empty / "background" / camera.path().filename() / cv::format("%06d.png", f - kEventFirst);
      fs::copy_file(background, camera.path() / cv::format("%06d.png", f), fs::copy_options::overwrite_existing);
    }
  }
  auto result = runCli("blobs " + empty.string() + " -o " + (dir_ / "empty_out").string());
  ASSERT_EQ(result.exit_code, 0) << result.err;
  auto lines = frames(dir_ / "empty_out");
  EXPECT_EQ(lostRate(lines, kEventFirst, kEventEnd), 1.0);
  EXPECT_EQ(lostRate(lines, 0, kEventFirst), 0.0);
  EXPECT_EQ(lostRate(lines, kEventEnd, kFrames), 0.0);

  // One camera goes black: it would carve nothing, and the hull is not the body's.
  const fs::path black = dir_ / "black";
  fs::copy(dir_ / "seq", black, fs::copy_options::recursive);
  const fs::path camera = *fs::directory_iterator(black / "images");
  for (int f = kEventFirst; f < kEventEnd; ++f) {
    const fs::path path = camera / cv::format("%06d.png", f);
    cv::Mat image = cv::imread(path.string());
    image.setTo(cv::Scalar::all(0));
    ASSERT_TRUE(cv::imwrite(path.string(), image));
  }
  result = runCli("blobs " + black.string() + " -o " + (dir_ / "black_out").string());
  ASSERT_EQ(result.exit_code, 0) << result.err;
  lines = frames(dir_ / "black_out");
  EXPECT_EQ(lostRate(lines, kEventFirst, kEventEnd), 1.0);
  EXPECT_EQ(lostRate(lines, 0, kEventFirst), 0.0);
  EXPECT_EQ(lostRate(lines, kEventEnd, kFrames), 0.0);
  EXPECT_EQ(lines.at(kEventFirst).at("dark_cameras").at(0).get<std::string>(), camera.filename().string());

  // Every start 1 m away (the blobs find no voxels) or turned around in place (they find the
  // body, but EM has to pull them far).
  const fs::path moved = wrongTrack("moved", [](std::vector<double>& pose) { pose[0] += 1.0; });
  const fs::path turned = wrongTrack("turned", [](std::vector<double>& pose) { pose[3] += M_PI; });
  for (const fs::path& poses : {moved, turned}) {
    const fs::path out = poses.string() + "_out";
    result = runCli("blobs " + (dir_ / "seq").string() + " -o " + out.string() + " --poses " + poses.string());
    ASSERT_EQ(result.exit_code, 0) << result.err;
    lines = frames(out);
    EXPECT_EQ(lostRate(lines, kEventFirst, kEventEnd), 1.0) << poses;
    EXPECT_EQ(lostRate(lines, 0, kEventFirst), 0.0) << poses;
    EXPECT_EQ(lostRate(lines, kEventEnd + 1, kFrames), 0.0) << poses;  // kEventEnd starts from a wrong pose
  }
}

TEST_F(CliBlobs, BadInputsAreClearErrors) {
  const std::string d = dir_.string();
  auto bad = runCli("blobs " + d + "/seq -o " + d + "/bad --poses " + d + "/nowhere");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("nowhere"), std::string::npos) << bad.err;
  bad = runCli("blobs " + d + "/seq -o " + d + "/bad --em-block 0");
  EXPECT_NE(bad.exit_code, 0);
  EXPECT_NE(bad.err.find("--em-block"), std::string::npos) << bad.err;
  bad = runCli("blobs " + d + "/seq -o " + d + "/bad --frames 50:60");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("--frames 50:60"), std::string::npos) << bad.err;
  // A sequence without ground truth needs its poses from a track.
  const fs::path bare = dir_ / "bare";
  fs::copy(dir_ / "seq", bare, fs::copy_options::recursive);
  fs::remove_all(bare / "groundtruth");
  bad = runCli("blobs " + bare.string() + " -o " + d + "/bad");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("--poses TRACK_DIR"), std::string::npos) << bad.err;
}

}  // namespace
}  // namespace pirouette
