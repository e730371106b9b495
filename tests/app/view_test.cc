// The viewer and the exports as a user runs them (`pirouette view`, `pirouette export`, the
// poses.trc that io::TrackWriter writes), on a short rendered sequence with a track written by
// hand from its ground truth (what a perfect tracker would write): a snapshot without any
// display and one through the GLFW window under Xvfb, checked against cv::projectPoints; the TRC
// read back by an independent reader against joints3d.csv; the overlay video read back with
// cv::VideoCapture; and the bad inputs.
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "body/body_model.h"
#include "body/kinematics.h"
#include "core/error.h"
#include "core/text_lines.h"
#include "io/sequence.h"
#include "io/track_output.h"
#include "io/trc_keypoints.h"
#include "support/opencv_projection.h"
#include "support/run_cli.h"
#include "vision/appearance.h"

namespace pirouette {
namespace {
namespace fs = std::filesystem;
using testing::runCli;

constexpr int kFrames = 12;
constexpr int kShownFrame = 7;
const char* const kNoDisplay = "-u DISPLAY -u WAYLAND_DISPLAY";
const cv::Vec3b kMagenta(255, 0, 255);  // the tracked skeleton (BGR)

Eigen::Vector3d vector3(const nlohmann::json& j) { return {j.at(0).get<double>(), j.at(1).get<double>(), j.at(2).get<double>()}; }

class CliView : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = fs::temp_directory_path() / ("pirouette_view_cli_" + std::to_string(::getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    const std::string d = dir_.string();
    for (const std::string& step : {"choreo test -o " + d + "/test.bvh",
                                    "render --motion " + d + "/test.bvh -o " + d + "/seq --frames 0:" + std::to_string(kFrames) +
                                        " --background-frames 3"}) {
      const auto result = runCli(step);
      ASSERT_EQ(result.exit_code, 0) << step << "\n" << result.err;
    }
    writeTrack();
  }
  static void TearDownTestSuite() { fs::remove_all(dir_); }

  // A track of frames 1..kFrames-1 at the true poses, as `pirouette track` writes it.
  static void writeTrack() {
    body::BodyModel subject = body::BodyModel::builtin();
    const nlohmann::json meta = nlohmann::json::parse(readTextFile(dir_ / "seq" / "meta.json"));
    for (const auto& segment : meta.at("subject").at("segments"))
      subject.setSegmentGeometry(subject.findSegment(segment.at("name").get<std::string>()), vector3(segment.at("joint_offset")),
                                 vector3(segment.at("bone")));
    const io::JointTable truth = io::readJoints(dir_ / "seq" / "groundtruth" / "joints3d.csv");
    const auto poses = io::readPoses(dir_ / "seq" / "groundtruth" / "poses.csv", subject);
    io::TrackWriter writer(dir_ / "track", subject, truth.names, {"vlmm", 30.0, {}});
    const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(subject);
    for (int f = 1; f < kFrames; ++f) {
      io::TrackFrame frame;
      frame.frame = f;
      frame.pose = poses.at(f);
      for (const std::string& name : truth.names) frame.joints.push_back(truth.frames.at(f).at(name));
      frame.lost = f == 3;
      if (f % 2 == 0) frame.observed = appearance.place(body::forwardKinematics(subject, frame.pose));  // some frames carry G
      writer.write(frame);
    }
    writer.finish();
    appearance.save(dir_ / "track" / "appearance.txt", subject);
  }

  // "cam@x,y,wxh;…" of the snapshot's summary line.
  static std::map<std::string, cv::Rect> tiles(const std::string& out) {
    std::smatch match;
    std::map<std::string, cv::Rect> result;
    if (!std::regex_search(out, match, std::regex("tiles=(\\S+)"))) return result;
    const std::string list = match[1];
    const std::regex tile("([^;@]+)@(\\d+),(\\d+),(\\d+)x(\\d+)");
    for (auto it = std::sregex_iterator(list.begin(), list.end(), tile); it != std::sregex_iterator(); ++it)
      result[(*it)[1]] = cv::Rect(std::stoi((*it)[2]), std::stoi((*it)[3]), std::stoi((*it)[4]), std::stoi((*it)[5]));
    return result;
  }

  static std::vector<cv::Point3d> truthAt(int frame) {
    std::vector<cv::Point3d> points;
    const io::JointTable truth = io::readJoints(dir_ / "seq" / "groundtruth" / "joints3d.csv");
    for (const auto& [name, p] : truth.frames.at(frame)) points.emplace_back(p.x(), p.y(), p.z());
    return points;
  }

  static bool nearColour(const cv::Mat& image, cv::Point2d at, const cv::Vec3b& colour, int radius) {
    for (int dy = -radius; dy <= radius; ++dy)
      for (int dx = -radius; dx <= radius; ++dx) {
        const cv::Point p(static_cast<int>(std::lround(at.x)) + dx, static_cast<int>(std::lround(at.y)) + dy);
        if (p.x < 0 || p.y < 0 || p.x >= image.cols || p.y >= image.rows) continue;
        const cv::Vec3b v = image.at<cv::Vec3b>(p);
        if (std::abs(v[0] - colour[0]) <= 2 && std::abs(v[1] - colour[1]) <= 2 && std::abs(v[2] - colour[2]) <= 2) return true;
      }
    return false;
  }

  // The snapshot shows every camera where its summary line says, the tracked skeleton on the
  // joints' projections (cv::projectPoints), and the camera's own image away from the body.
  static void expectSkeletonOnTheJoints(const cv::Mat& snapshot, const std::string& out) {
    const io::Sequence sequence = io::Sequence::open(dir_ / "seq");
    const auto where = tiles(out);
    ASSERT_EQ(where.size(), sequence.cameras().size()) << out;
    const std::vector<cv::Point3d> joints = truthAt(kShownFrame);
    int on = 0, shown = 0;
    for (std::size_t c = 0; c < sequence.cameras().size(); ++c) {
      const vision::Camera& camera = sequence.cameras()[c];
      ASSERT_TRUE(where.count(camera.name)) << camera.name;
      const cv::Rect tile = where.at(camera.name);
      ASSERT_TRUE((tile & cv::Rect(0, 0, snapshot.cols, snapshot.rows)) == tile) << camera.name;
      const double sx = double(tile.width) / camera.width, sy = double(tile.height) / camera.height;
      cv::Rect body;
      for (const cv::Point2d& p : testing::projectWithOpenCv(camera, joints)) {
        if (p.x < 0 || p.y < 0 || p.x >= camera.width || p.y >= camera.height) continue;
        const cv::Point2d at(tile.x + p.x * sx, tile.y + p.y * sy);
        ++shown;
        on += nearColour(snapshot, at, kMagenta, 1);
        body |= cv::Rect(cv::Point(at), cv::Size(1, 1));
      }
      // Away from the body (and the camera's name), the tile is the camera's image.
      cv::Mat expected;
      cv::resize(sequence.image(static_cast<int>(c), kShownFrame), expected, tile.size(), 0, 0, cv::INTER_LINEAR);
      cv::Mat away(tile.size(), CV_8UC1, cv::Scalar(255));
      const cv::Rect grown(body.x - tile.x - 60, body.y - tile.y - 60, body.width + 120, body.height + 120);
      away(grown & cv::Rect(0, 0, tile.width, tile.height)).setTo(0);
      away(cv::Rect(0, 0, std::min(tile.width, 90), std::min(tile.height, 28))).setTo(0);
      ASSERT_GT(cv::countNonZero(away), tile.area() / 4) << camera.name;
      cv::Mat difference;
      cv::absdiff(snapshot(tile), expected, difference);
      EXPECT_LT(cv::mean(difference, away)[0] + cv::mean(difference, away)[1] + cv::mean(difference, away)[2], 3 * 4.0) << camera.name;
      // The skeleton's colour only on the skeleton: inside the joints' box (and the dots' radius).
      cv::Mat magenta, off_skeleton(tile.size(), CV_8UC1, cv::Scalar(255));
      cv::inRange(snapshot(tile), cv::Scalar(250, 0, 250), cv::Scalar(255, 5, 255), magenta);
      const cv::Rect skeleton(body.x - tile.x - 5, body.y - tile.y - 5, body.width + 10, body.height + 10);
      off_skeleton(skeleton & cv::Rect(0, 0, tile.width, tile.height)).setTo(0);
      EXPECT_EQ(cv::countNonZero(magenta & off_skeleton), 0) << camera.name << ": skeleton colour away from the skeleton";
      EXPECT_GT(cv::countNonZero(magenta), 20) << camera.name;
    }
    EXPECT_GT(shown, 40);
    EXPECT_EQ(on, shown) << "joints without the skeleton's colour at their projection";
  }

  static inline fs::path dir_;
};

TEST_F(CliView, SnapshotWithoutADisplayShowsTheSkeletonOnTheProjectedJoints) {
  const std::string d = dir_.string();
  const auto result = runCli("view " + d + "/seq " + d + "/track --snapshot " + d + "/cpu.png --frame " + std::to_string(kShownFrame) +
                                 " --size 1200x700",
                             kNoDisplay);
  ASSERT_EQ(result.exit_code, 0) << result.err;
  EXPECT_NE(result.out.find("via=cpu"), std::string::npos) << result.out;
  EXPECT_TRUE(std::regex_search(result.out, std::regex("voxels=[1-9][0-9]{2,}"))) << result.out;  // the 3-D view has the hull
  const cv::Mat snapshot = cv::imread(d + "/cpu.png");
  ASSERT_FALSE(snapshot.empty());
  EXPECT_EQ(snapshot.size(), cv::Size(1200, 700));
  expectSkeletonOnTheJoints(snapshot, result.out);
}

TEST_F(CliView, SnapshotThroughTheWindowUnderXvfbIsTheSamePicture) {
  if (std::system("command -v xvfb-run >/dev/null 2>&1") != 0) GTEST_SKIP() << "xvfb-run is not installed (Debian: xvfb, xauth)";
  const std::string d = dir_.string();
  const std::string args = "view " + d + "/seq " + d + "/track --frame " + std::to_string(kShownFrame) + " --size 1200x700 --snapshot ";
  const auto offscreen = runCli(args + d + "/offscreen.png", kNoDisplay);
  ASSERT_EQ(offscreen.exit_code, 0) << offscreen.err;
  const auto windowed = runCli(args + d + "/window.png", "xvfb-run -a -s '-screen 0 1280x1024x24'");
  ASSERT_EQ(windowed.exit_code, 0) << windowed.err;
  if (windowed.out.find("via=cpu") != std::string::npos) GTEST_SKIP() << "this pirouette was built without GLFW (libglfw3-dev)";
  EXPECT_NE(windowed.out.find("via=opengl"), std::string::npos) << windowed.out;
  const cv::Mat a = cv::imread(d + "/offscreen.png"), b = cv::imread(d + "/window.png");
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0) << "the window's pixels differ from the off-screen picture";
  expectSkeletonOnTheJoints(b, windowed.out);
}

// The interactive window opens under Xvfb and keeps running its loop until it is stopped
// (timeout's status 124); the keys and mouse were checked by hand with xdotool.
TEST_F(CliView, TheWindowOpensAndRunsUnderXvfb) {
  if (std::system("command -v xvfb-run >/dev/null 2>&1") != 0) GTEST_SKIP() << "xvfb-run is not installed (Debian: xvfb, xauth)";
  const std::string d = dir_.string();
  const auto result = runCli("view " + d + "/seq " + d + "/track --no-voxels", "xvfb-run -a -s '-screen 0 1280x1024x24' timeout 4");
  if (result.err.find("built without GLFW") != std::string::npos) GTEST_SKIP() << "this pirouette was built without GLFW (libglfw3-dev)";
  EXPECT_EQ(result.exit_code, 124) << result.err;
  EXPECT_EQ(result.err.find("pirouette:"), std::string::npos) << result.err;
}

TEST_F(CliView, WithoutATrackTheSequenceAndItsGroundTruthAreShown) {
  const std::string d = dir_.string();
  const auto result = runCli("view " + d + "/seq --snapshot " + d + "/seq.png --frame 0 --no-voxels", kNoDisplay);
  ASSERT_EQ(result.exit_code, 0) << result.err;
  const cv::Mat snapshot = cv::imread(d + "/seq.png");
  ASSERT_EQ(snapshot.size(), cv::Size(1280, 720));
  cv::Mat green, magenta;
  cv::inRange(snapshot, cv::Scalar(0, 250, 0), cv::Scalar(5, 255, 5), green);
  cv::inRange(snapshot, cv::Scalar(250, 0, 250), cv::Scalar(255, 5, 255), magenta);
  EXPECT_GT(cv::countNonZero(green), 100);  // the ground-truth skeleton
  EXPECT_EQ(cv::countNonZero(magenta), 0);  // and no track
}

// poses.trc (written by the track writer) and `pirouette export --trc` read back with the
// independent TRC reader of the Pose2Sim tests, in the world frame, against joints3d.csv.
TEST_F(CliView, TrcReadsBackToJoints3dCsv) {
  const std::string d = dir_.string();
  const auto exported = runCli("export " + d + "/track --trc " + d + "/exported.trc");
  ASSERT_EQ(exported.exit_code, 0) << exported.err;
  EXPECT_NE(exported.out.find("frames=11 markers=19 fps=30"), std::string::npos) << exported.out;
  const io::JointTable joints = io::readJoints(dir_ / "track" / "joints3d.csv");
  ASSERT_EQ(joints.frames.size(), static_cast<std::size_t>(kFrames - 1));
  for (const fs::path& trc : {dir_ / "track" / "poses.trc", dir_ / "exported.trc"}) {
    for (const auto& [frame, points] : joints.frames) {
      const auto keypoints = testing::trcKeypoints(trc, frame + 1);  // TRC counts frames from 1
      ASSERT_EQ(keypoints.size(), points.size()) << trc << " frame " << frame;
      for (const auto& [name, p] : points) {
        ASSERT_TRUE(keypoints.count(name)) << name;
        const cv::Point3d q = keypoints.at(name);
        EXPECT_NEAR(q.x, p.x(), 5e-7) << trc << " " << name;
        EXPECT_NEAR(q.y, p.y(), 5e-7) << trc << " " << name;
        EXPECT_NEAR(q.z, p.z(), 5e-7) << trc << " " << name;
      }
    }
    // The header: rate, counts, units, and time = frame / fps.
    const std::string text = readTextFile(trc);
    EXPECT_NE(text.find("\n30\t30\t11\t19\tm\t30\t2\t11\n"), std::string::npos) << text.substr(0, 300);
    EXPECT_NE(text.find("\n2\t0.033333\t"), std::string::npos);
  }
}

// The observed blobs a frame may carry come back from track.jsonl as written (µ-level JSON
// doubles), and frames without them have none.
TEST_F(CliView, ObservedBlobsRoundTripThroughTrackJsonl) {
  const auto frames = io::readTrack(dir_ / "track" / "track.jsonl");
  ASSERT_EQ(frames.size(), static_cast<std::size_t>(kFrames - 1));
  const body::BodyModel& builtin = body::BodyModel::builtin();
  for (const io::TrackFrame& frame : frames) {
    if (frame.frame % 2 != 0) {
      EXPECT_TRUE(frame.observed.empty()) << frame.frame;
      continue;
    }
    ASSERT_EQ(frame.observed.size(), builtin.blobs().size()) << frame.frame;
    for (const ColourBlob& blob : frame.observed) {
      EXPECT_TRUE(blob.shape.mean.allFinite());
      EXPECT_LT((blob.shape.cov - blob.shape.cov.transpose()).norm(), 1e-15);
      EXPECT_GT(blob.shape.cov.determinant(), 0);
      EXPECT_GT(blob.weight, 0);
    }
    // The blobs sit on the body: each within 30 cm of some joint of the frame.
    for (const ColourBlob& blob : frame.observed) {
      double nearest = 1e9;
      for (const Eigen::Vector3d& joint : frame.joints) nearest = std::min(nearest, (blob.shape.mean - joint).norm());
      EXPECT_LT(nearest, 0.3) << frame.frame;
    }
  }
  std::ofstream bad(dir_ / "bad_blobs.jsonl");
  bad << R"({"frame": 0, "pose": [0], "joints": {"pelvis": [0, 0, 1]}, "blobs": [{"weight": 1, "mean": [0, 0], "cov": [1, 0, 0, 1, 0, 1], "colour": [0, 0, 0]}]})"
      << "\n";
  bad.close();
  try {
    io::readTrack(dir_ / "bad_blobs.jsonl");
    ADD_FAILURE() << "a blob mean of two numbers was read";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("bad_blobs.jsonl:1: 'blobs'[0] mean is not 3 numbers"), std::string::npos) << e.what();
  }
}

TEST_F(CliView, OverlayVideosHaveEveryTrackedFrame) {
  const std::string d = dir_.string();
  for (const std::string name : {"overlay.avi", "overlay.mp4"}) {
    const auto result = runCli("view " + d + "/seq " + d + "/track --overlay " + d + "/" + name);
    ASSERT_EQ(result.exit_code, 0) << name << "\n" << result.err;
    EXPECT_NE(result.out.find("frames=11 size=640x480"), std::string::npos) << result.out;
    cv::VideoCapture video(d + "/" + name);
    ASSERT_TRUE(video.isOpened()) << name;
    int frames = 0;
    cv::Mat image, first;
    while (video.read(image)) {
      EXPECT_EQ(image.size(), cv::Size(640, 480)) << name;
      if (frames++ == 0) first = image.clone();
    }
    EXPECT_EQ(frames, kFrames - 1) << name;
    // The first frame (frame 1): the skeleton, magenta-ish after compression, on the joints.
    ASSERT_FALSE(first.empty());
    const io::Sequence sequence = io::Sequence::open(dir_ / "seq");
    const std::vector<cv::Point3d> joints = [&] {
      std::vector<cv::Point3d> points;
      for (const auto& [joint, p] : io::readJoints(dir_ / "seq" / "groundtruth" / "joints3d.csv").frames.at(1))
        points.emplace_back(p.x(), p.y(), p.z());
      return points;
    }();
    int on = 0, shown = 0;
    const vision::Camera& camera = sequence.cameras()[0];  // the top-left tile, at its own size
    for (const cv::Point2d& p : testing::projectWithOpenCv(camera, joints)) {
      if (p.x < 2 || p.y < 2 || p.x >= camera.width - 2 || p.y >= camera.height - 2) continue;
      ++shown;
      const cv::Vec3b v = first.at<cv::Vec3b>(cv::Point(p));
      on += v[0] > 150 && v[2] > 150 && v[1] < 110;
    }
    EXPECT_GT(shown, 10);
    EXPECT_GE(on, shown * 8 / 10) << name;
  }
}

TEST_F(CliView, BadInputsAreClearErrors) {
  const std::string d = dir_.string();
  auto bad = runCli("view " + d + "/nope --snapshot " + d + "/x.png", kNoDisplay);
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("pirouette: " + d + "/nope: no such sequence folder"), std::string::npos) << bad.err;
  fs::create_directories(dir_ / "empty_track");
  bad = runCli("view " + d + "/seq " + d + "/empty_track --snapshot " + d + "/x.png", kNoDisplay);
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("empty_track: no track.jsonl"), std::string::npos) << bad.err;
  bad = runCli("view " + d + "/seq " + d + "/track --snapshot " + d + "/x.png --frame 99", kNoDisplay);
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("--frame 99: the sequence has 12 frames"), std::string::npos) << bad.err;
  bad = runCli("view " + d + "/seq " + d + "/track --snapshot " + d + "/no/such/folder/x.png", kNoDisplay);
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("cannot write"), std::string::npos) << bad.err;
  bad = runCli("view " + d + "/seq " + d + "/track --overlay " + d + "/x.gif", kNoDisplay);
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("expected a .mp4"), std::string::npos) << bad.err;
  bad = runCli("view " + d + "/seq " + d + "/track --snapshot " + d + "/x.png --size 100x50", kNoDisplay);
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("too small"), std::string::npos) << bad.err;
  bad = runCli("view " + d + "/seq " + d + "/track", kNoDisplay);  // the window, without a display
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("--snapshot"), std::string::npos) << bad.err;
  bad = runCli("export " + d + "/empty_track --trc " + d + "/x.trc");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("no joints3d.csv"), std::string::npos) << bad.err;
  bad = runCli("export " + d + "/track --trc " + d + "/no/such/x.trc");
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find("cannot write"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(dir_ / "x.png"));
}

}  // namespace
}  // namespace pirouette
