// Sequence input: folders written by `pirouette render` read back as written (also with their
// frames re-encoded as videos, or rewritten in the PARSEC and Pose2Sim layouts), the real PARSEC
// and Pose2Sim recordings checked against the facts of their READMEs through cv::projectPoints,
// every bad input a clear Error, and the calibration parsers fuzzed.
#include "io/sequence.h"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <unistd.h>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "core/error.h"
#include "core/text_lines.h"
#include "io/render_sequence.h"
#include "io/rig.h"
#include "support/error_of.h"
#include "support/mutate.h"
#include "support/opencv_projection.h"
#include "support/shared_data.h"
#include "support/test_seed.h"
#include "io/trc_keypoints.h"

namespace pirouette::io {
namespace {

namespace fs = std::filesystem;

constexpr int kWidth = 96, kHeight = 72, kCameras = 2, kFrames = 3, kBackgroundFrames = 3;
constexpr double kFps = 25.0;  // not kDefaultSequenceFps, so reading it back means something

// The message of the Error `action` throws ("" when it throws none).
using testing::errorOf;

#define EXPECT_ERROR_WITH(action, text)                                                     \
  do {                                                                                      \
    const std::string message = errorOf([&] { action; });                                   \
    EXPECT_NE(message.find(text), std::string::npos) << "message: '" << message << "'";     \
    EXPECT_EQ(message.find('\n'), std::string::npos) << "not one line: " << message;        \
  } while (0)

void expectSameCamera(const vision::Camera& actual, const vision::Camera& expected, double tolerance) {
  EXPECT_LT((actual.K - expected.K).cwiseAbs().maxCoeff(), tolerance) << actual.name;
  EXPECT_LT((actual.R - expected.R).cwiseAbs().maxCoeff(), tolerance) << actual.name;
  EXPECT_LT((actual.t - expected.t).cwiseAbs().maxCoeff(), tolerance) << actual.name;
  for (int i = 0; i < 5; ++i) EXPECT_NEAR(actual.distortion[i], expected.distortion[i], tolerance) << actual.name << " dist " << i;
}

void writeText(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << text;
}

// A Bouguet .cal as the PARSEC files are: 25 numbers, one per line, CRLF, translation in mm.
std::string bouguetText(const vision::Camera& camera) {
  cv::Mat R, rvec;
  cv::eigen2cv(camera.R, R);
  cv::Rodrigues(R, rvec);
  std::vector<double> values{camera.K(0, 0), camera.K(1, 1), camera.K(0, 2), camera.K(1, 2), camera.K(0, 1) / camera.K(0, 0)};
  values.insert(values.end(), camera.distortion.begin(), camera.distortion.end());
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) values.push_back(camera.R(r, c));
  for (int i = 0; i < 3; ++i) values.push_back(1000.0 * camera.t[i]);
  for (int i = 0; i < 3; ++i) values.push_back(rvec.at<double>(i));
  std::string text;
  for (double value : values) text += cv::format("%.12f\r\n", value);
  return text;
}

// Pose2Sim's calibration TOML, one table per camera under the given names, in that order.
std::string pose2SimText(const std::vector<vision::Camera>& cameras, const std::vector<std::string>& names) {
  std::string text;
  for (std::size_t c = 0; c < cameras.size(); ++c) {
    const vision::Camera& camera = cameras[c];
    cv::Mat R, rvec;
    cv::eigen2cv(camera.R, R);
    cv::Rodrigues(R, rvec);
    const auto& K = camera.K;
    const auto& d = camera.distortion;
    text += cv::format("[%s]\nname = \"%s\"\nsize = [ %d.0, %d.0]\n", names[c].c_str(), names[c].c_str(), camera.width, camera.height);
    text += cv::format("matrix = [ [ %.17g, 0.0, %.17g], [ 0.0, %.17g, %.17g], [ 0.0, 0.0, 1.0]]\n", K(0, 0), K(0, 2), K(1, 1), K(1, 2));
    text += cv::format("distortions = [ %.17g, %.17g, %.17g, %.17g]\n", d[0], d[1], d[2], d[3]);
    text += cv::format("rotation = [ %.17g, %.17g, %.17g]\n", rvec.at<double>(0), rvec.at<double>(1), rvec.at<double>(2));
    text += cv::format("translation = [ %.17g, %.17g, %.17g]\nfisheye = false\n\n", camera.t[0], camera.t[1], camera.t[2]);
  }
  return text + "[metadata]\nadjusted = false\nerror = 0.0\n";
}

void writeVideo(const fs::path& path, const std::vector<cv::Mat>& frames, int fourcc, double fps) {
  fs::create_directories(path.parent_path());
  cv::VideoWriter writer(path.string(), cv::CAP_FFMPEG, fourcc, fps, frames.front().size());
  ASSERT_TRUE(writer.isOpened()) << path;
  for (const cv::Mat& frame : frames) writer.write(frame);
}

cv::Mat binary(const cv::Mat& grey) {
  cv::Mat result;
  cv::compare(grey, 0, result, cv::CMP_NE);
  return result;
}

double maxDifference(const cv::Mat& a, const cv::Mat& b) { return cv::norm(a, b, cv::NORM_INF); }

// --- sequences written by `pirouette render` -------------------------------------------------

class SequenceFolder : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() / ("pirouette_sequence_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_);
  }
  void TearDown() override { fs::remove_all(root_); }

  // A short take walking about the origin, rendered by kCameras cameras of paper4 (which has
  // lens distortion, so the distortion read back is not all zeros).
  static Performance performance() {
    const body::BodyModel& model = body::BodyModel::builtin();
    Performance result{model, {}, kFps, "test"};
    for (int f = 0; f < kFrames; ++f) {
      Eigen::VectorXd pose = model.restPose();
      pose.head<3>() = Eigen::Vector3d(0.3 * f, 0.1 * f, 0.98);
      pose[3] = 0.4 * f;
      result.poses.push_back(pose);
    }
    return result;
  }

  fs::path render(const std::string& name = "seq") {
    RenderOptions options;
    options.cameras = kCameras;
    options.width = kWidth;
    options.height = kHeight;
    options.background_frames = kBackgroundFrames;
    options.studio.noise_sigma = 0.0f;  // smooth images keep the video codecs' error small
    renderSequence(performance(), options, root_ / name);
    return root_ / name;
  }

  // The cameras the renderer used, worked out as it does (not read from its files).
  static std::vector<vision::Camera> renderedCameras() {
    Rig rig = Rig::load("paper4");
    rig.width = kWidth;
    rig.height = kHeight;
    const Performance take = performance();
    return fitRig(rig, captureVolume(take.subject, take.poses), kCameras);
  }

  static cv::Mat readImage(const fs::path& seq, const std::string& kind, const std::string& camera, int index) {
    const int flags = kind == "groundtruth/masks" ? cv::IMREAD_GRAYSCALE : cv::IMREAD_COLOR;
    return cv::imread((seq / kind / camera / cv::format("%06d.png", index)).string(), flags);
  }

  fs::path root_;
};

TEST_F(SequenceFolder, RenderedSequenceReadsBackAsWritten) {
  const fs::path seq = render();
  const Sequence sequence = Sequence::open(seq);
  EXPECT_EQ(sequence.layout(), "easymocap");
  const auto expected = renderedCameras();
  ASSERT_EQ(sequence.cameras().size(), expected.size());
  for (std::size_t c = 0; c < expected.size(); ++c) {
    EXPECT_EQ(sequence.cameras()[c].name, expected[c].name);
    EXPECT_EQ(sequence.cameras()[c].width, kWidth);
    EXPECT_EQ(sequence.cameras()[c].height, kHeight);
    expectSameCamera(sequence.cameras()[c], expected[c], 1e-9);
  }
  EXPECT_NE(expected[0].distortion[0], 0.0);
  EXPECT_EQ(sequence.frameCount(), kFrames);
  EXPECT_EQ(sequence.fps(), kFps);
  const Performance take = performance();
  const CaptureVolume volume = captureVolume(take.subject, take.poses);
  ASSERT_TRUE(sequence.captureVolume());
  EXPECT_LT((sequence.captureVolume()->min - volume.min).norm(), 1e-12);
  EXPECT_LT((sequence.captureVolume()->max - volume.max).norm(), 1e-12);
  ASSERT_TRUE(sequence.hasMasks());
  ASSERT_EQ(sequence.backgroundFrameCount(), kBackgroundFrames);
  for (int c = 0; c < kCameras; ++c) {
    const std::string& name = expected[c].name;
    for (int f = 0; f < kFrames; ++f) {
      const cv::Mat image = sequence.image(c, f), mask = sequence.mask(c, f);
      ASSERT_EQ(image.type(), CV_8UC3);
      EXPECT_EQ(maxDifference(image, readImage(seq, "images", name, f)), 0.0) << name << " frame " << f;
      ASSERT_EQ(mask.type(), CV_8UC1);
      EXPECT_EQ(maxDifference(mask, binary(readImage(seq, "groundtruth/masks", name, f))), 0.0);
      // Not empty, so the comparison above means something (furniture may hide most of the subject).
      EXPECT_GT(cv::countNonZero(mask), 0) << "the subject is in view";
    }
    for (int b = 0; b < kBackgroundFrames; ++b)
      EXPECT_EQ(maxDifference(sequence.background(c, b), readImage(seq, "background", name, b)), 0.0);
  }
  EXPECT_ERROR_WITH(sequence.image(0, kFrames), "frame 3 asked for, the sequence has 3");
  EXPECT_ERROR_WITH(sequence.image(kCameras, 0), "camera 2 asked for");
}

struct VideoCodec {
  const char* extension;
  int fourcc;
  double mean_error;  // grey levels, mean over pixels and channels (measured: 3.1 to 4.6)
};

void PrintTo(const VideoCodec& codec, std::ostream* out) { *out << codec.extension; }

class SequenceVideo : public SequenceFolder, public ::testing::WithParamInterface<VideoCodec> {};

TEST_P(SequenceVideo, VideoFramesMatchTheImagesWithinCodecError) {
  const VideoCodec codec = GetParam();
  const fs::path seq = render();
  const auto cameras = renderedCameras();
  std::vector<std::vector<cv::Mat>> written(kCameras);
  for (int c = 0; c < kCameras; ++c) {
    for (int f = 0; f < kFrames; ++f) written[c].push_back(readImage(seq, "images", cameras[c].name, f));
    writeVideo(seq / "videos" / (cameras[c].name + codec.extension), written[c], codec.fourcc, 20.0);
  }
  fs::remove_all(seq / "images");
  {
    const Sequence sequence = Sequence::open(seq);
    EXPECT_EQ(sequence.layout(), "easymocap");
    EXPECT_EQ(sequence.frameCount(), kFrames);
    EXPECT_EQ(sequence.fps(), kFps) << "meta.json's frame rate comes before the videos'";
    EXPECT_TRUE(sequence.hasMasks());
    for (int c = 0; c < kCameras; ++c) {
      std::vector<cv::Mat> in_order;
      for (int f = 0; f < kFrames; ++f) {
        in_order.push_back(sequence.image(c, f));
        ASSERT_EQ(in_order.back().type(), CV_8UC3);
        // Frame f is the written frame it is nearest to, and near it.
        std::vector<double> mean_errors;
        for (const cv::Mat& image : written[c]) {
          cv::Mat difference;
          cv::absdiff(in_order.back(), image, difference);
          mean_errors.push_back(cv::mean(difference.reshape(1))[0]);
        }
        EXPECT_EQ(std::min_element(mean_errors.begin(), mean_errors.end()) - mean_errors.begin(), f) << cameras[c].name;
        EXPECT_LT(mean_errors[f], codec.mean_error) << cameras[c].name << " frame " << f;
      }
      // Going back and reading a frame twice give what decoding in order gave.
      for (int f : {2, 0, 0, 1}) EXPECT_EQ(maxDifference(sequence.image(c, f), in_order[f]), 0.0) << "frame " << f;
    }
  }
  fs::remove(seq / "meta.json");
  const Sequence without_meta = Sequence::open(seq);
  EXPECT_NEAR(without_meta.fps(), 20.0, 1e-6);
  EXPECT_FALSE(without_meta.captureVolume());
}

INSTANTIATE_TEST_SUITE_P(SequenceCodecs, SequenceVideo,
                         ::testing::Values(VideoCodec{".avi", cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 6.0},
                                           VideoCodec{".mp4", cv::VideoWriter::fourcc('m', 'p', '4', 'v'), 6.0}),
                         [](const auto& info) { return std::string(info.param.extension + 1); });

TEST_F(SequenceFolder, ParsecLayoutReadsBackTheCamerasInMetres) {
  const fs::path seq = render(), parsec = root_ / "parsec";
  const auto cameras = renderedCameras();
  for (int c = 0; c < kCameras; ++c) {
    const int n = c + 1;  // PARSEC counts cameras from 1
    writeText(parsec / "CALIB" / cv::format("Camera%d.cal", n), bouguetText(cameras[c]));
    fs::create_directories(parsec / cv::format("CAM%d", n));
    fs::create_directories(parsec / cv::format("FG%d", n));
    for (int f = 0; f < kFrames; ++f) {
      cv::Mat grey;
      cv::cvtColor(readImage(seq, "images", cameras[c].name, f), grey, cv::COLOR_BGR2GRAY);
      ASSERT_TRUE(cv::imwrite((parsec / cv::format("CAM%d/image%04d.bmp", n, f)).string(), grey));
      const cv::Mat mask = readImage(seq, "groundtruth/masks", cameras[c].name, f);
      ASSERT_TRUE(cv::imwrite((parsec / cv::format("FG%d/image%04d.bmp", n, f)).string(), mask));
    }
  }
  const Sequence sequence = Sequence::open(parsec);
  EXPECT_EQ(sequence.layout(), "parsec");
  ASSERT_EQ(sequence.cameras().size(), 2u);
  for (int c = 0; c < kCameras; ++c) {
    EXPECT_EQ(sequence.cameras()[c].name, cv::format("CAM%d", c + 1));
    EXPECT_EQ(sequence.cameras()[c].width, kWidth) << "the image size comes from the frames";
    EXPECT_EQ(sequence.cameras()[c].height, kHeight);
    expectSameCamera(sequence.cameras()[c], cameras[c], 1e-9);
    const cv::Mat image = sequence.image(c, 1);
    ASSERT_EQ(image.type(), CV_8UC3);
    std::vector<cv::Mat> channels;
    cv::split(image, channels);
    const cv::Mat grey = cv::imread((parsec / cv::format("CAM%d/image0001.bmp", c + 1)).string(), cv::IMREAD_GRAYSCALE);
    for (const cv::Mat& channel : channels) EXPECT_EQ(maxDifference(channel, grey), 0.0);
    EXPECT_EQ(maxDifference(sequence.mask(c, 1), binary(readImage(seq, "groundtruth/masks", cameras[c].name, 1))), 0.0);
  }
  EXPECT_EQ(sequence.frameCount(), kFrames);
  EXPECT_TRUE(sequence.hasMasks());
  EXPECT_EQ(sequence.backgroundFrameCount(), 0);
  EXPECT_EQ(sequence.fps(), kDefaultSequenceFps);
}

TEST_F(SequenceFolder, Pose2SimLayoutPairsCamerasWithVideosInTheFilesOrder) {
  const fs::path seq = render(), pose2sim = root_ / "pose2sim";
  const auto cameras = renderedCameras();
  // Tables named so that sorting them by name would swap the cameras.
  writeText(pose2sim / "calibration" / "Calib_test.toml", pose2SimText(cameras, {"zeta", "alpha"}));
  for (int c = 0; c < kCameras; ++c) {
    std::vector<cv::Mat> frames;
    for (int f = 0; f < kFrames; ++f) frames.push_back(readImage(seq, "images", cameras[c].name, f));
    writeVideo(pose2sim / "videos" / cv::format("cam%02d.avi", c + 1), frames, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 50.0);
  }
  const Sequence sequence = Sequence::open(pose2sim);
  EXPECT_EQ(sequence.layout(), "pose2sim");
  ASSERT_EQ(sequence.cameras().size(), 2u);
  for (int c = 0; c < kCameras; ++c) {
    EXPECT_EQ(sequence.cameras()[c].name, cv::format("cam%02d", c + 1));
    expectSameCamera(sequence.cameras()[c], cameras[c], 1e-9);
    EXPECT_EQ(sequence.cameras()[c].width, kWidth);
  }
  EXPECT_EQ(sequence.frameCount(), kFrames);
  EXPECT_NEAR(sequence.fps(), 50.0, 1e-6);
  EXPECT_FALSE(sequence.hasMasks());
  EXPECT_EQ(sequence.backgroundFrameCount(), 0);
}

// --- bad inputs ------------------------------------------------------------------------------

TEST_F(SequenceFolder, FoldersOfNoLayoutSayWhatWasLookedFor) {
  EXPECT_ERROR_WITH(Sequence::open(root_ / "absent"), "absent: no such folder");
  fs::create_directories(root_ / "empty");
  const std::string message = errorOf([&] { Sequence::open(root_ / "empty"); });
  for (const char* looked_for : {"not a sequence folder", "intri.yml", "CALIB/CameraN.cal", "calibration/*.toml"})
    EXPECT_NE(message.find(looked_for), std::string::npos) << message;
}

TEST_F(SequenceFolder, MissingAndUncalibratedCamerasAreErrors) {
  const fs::path seq = render();
  fs::rename(seq / "images" / "c1", root_ / "c1_elsewhere");
  EXPECT_ERROR_WITH(Sequence::open(seq), "camera 'c1' of the calibration has no images/c1/ and no videos/c1.mp4");
  fs::rename(root_ / "c1_elsewhere", seq / "images" / "c1");
  fs::copy(seq / "images" / "c0", seq / "images" / "c7");
  EXPECT_ERROR_WITH(Sequence::open(seq), "images/c7 not in the calibration (intri.yml names c0, c1)");
  fs::remove_all(seq / "images" / "c7");
  writeText(seq / "videos" / "c9.mp4", "");
  EXPECT_ERROR_WITH(Sequence::open(seq), "videos/c9.mp4 not in the calibration");
  fs::remove_all(seq / "videos");
  fs::remove_all(seq / "images" / "c0");
  fs::create_directories(seq / "images" / "c0");
  EXPECT_ERROR_WITH(Sequence::open(seq), "c0: no numbered images");
}

TEST_F(SequenceFolder, FramesOfTheWrongSizeOrUnreadableAreErrors) {
  const fs::path seq = render();
  const fs::path frame1 = seq / "images" / "c0" / "000001.png";
  ASSERT_TRUE(cv::imwrite(frame1.string(), cv::Mat(kHeight, kWidth + 4, CV_8UC3, cv::Scalar::all(90))));
  {
    const Sequence sequence = Sequence::open(seq);  // only the first frame is looked at on opening
    EXPECT_ERROR_WITH(sequence.image(0, 1), "000001.png: the image is 100x72 but camera 'c0' is 96x72");
  }
  ASSERT_TRUE(cv::imwrite((seq / "images" / "c0" / "000000.png").string(), cv::Mat(kHeight + 1, kWidth, CV_8UC3, cv::Scalar::all(90))));
  EXPECT_ERROR_WITH(Sequence::open(seq), "000000.png: the frame is 96x73 but camera 'c0' is calibrated for 96x72");
  const std::string png = readTextFile(seq / "images" / "c1" / "000002.png");
  fs::remove_all(seq);
  render();
  writeText(seq / "images" / "c1" / "000002.png", png.substr(0, png.size() / 2));  // truncated
  writeText(seq / "background" / "c0" / "000001.png", "not an image at all");
  const Sequence sequence = Sequence::open(seq);
  EXPECT_ERROR_WITH(sequence.image(1, 2), "c1/000002.png: cannot read the image (missing, corrupt or not an image)");
  EXPECT_ERROR_WITH(sequence.background(0, 1), "c0/000001.png: cannot read the image");
  EXPECT_EQ(sequence.image(1, 1).cols, kWidth) << "the other frames still read";
}

TEST_F(SequenceFolder, NonFiniteCalibrationsAreErrors) {
  const fs::path seq = render();
  auto cameras = vision::readCalibration(seq);
  cameras[1].distortion[0] = std::numeric_limits<double>::quiet_NaN();
  vision::writeCalibration(seq, cameras);
  EXPECT_ERROR_WITH(Sequence::open(seq), "intri.yml: K_c1 or dist_c1 has a NaN or infinite value");
  cameras[1].distortion[0] = 0.0;
  cameras[0].t.y() = std::numeric_limits<double>::infinity();
  vision::writeCalibration(seq, cameras);
  EXPECT_ERROR_WITH(Sequence::open(seq), "extri.yml: R_c0 or T_c0 has a NaN or infinite value");
}

TEST_F(SequenceFolder, MalformedMetaIsAnErrorAndMissingMasksOrBackgroundsAreNot) {
  const fs::path seq = render();
  const std::string meta = readTextFile(seq / "meta.json");
  writeText(seq / "meta.json", "{\n  \"fps\": 25,\n  oops\n}\n");
  EXPECT_ERROR_WITH(Sequence::open(seq), "meta.json:3: not valid JSON");
  writeText(seq / "meta.json", "{\"fps\": -1}");
  EXPECT_ERROR_WITH(Sequence::open(seq), "meta.json: 'fps' must be a positive number");
  writeText(seq / "meta.json", "{\"capture_volume\": [0, 0, 0, 1, 1]}");
  EXPECT_ERROR_WITH(Sequence::open(seq), "meta.json: 'capture_volume' must be [xmin, ymin, zmin, xmax, ymax, zmax]");
  writeText(seq / "meta.json", meta);
  fs::remove_all(seq / "groundtruth" / "masks" / "c1");
  fs::remove(seq / "background" / "c0" / "000000.png");  // the plates every camera has: 1 and 2
  const Sequence sequence = Sequence::open(seq);
  EXPECT_FALSE(sequence.hasMasks());
  EXPECT_ERROR_WITH(sequence.mask(0, 0), "the sequence has no masks");
  EXPECT_EQ(sequence.backgroundFrameCount(), 2);
  EXPECT_EQ(maxDifference(sequence.background(1, 0), readImage(seq, "background", "c1", 1)), 0.0);
}

TEST_F(SequenceFolder, ParsecAndPose2SimCameraCountsMustMatchTheirFrames) {
  const auto cameras = renderedCameras();
  const fs::path parsec = root_ / "parsec";
  for (int n : {1, 2, 3}) fs::create_directories(parsec / cv::format("CAM%d", n));
  for (int n : {1, 2, 4}) writeText(parsec / "CALIB" / cv::format("Camera%d.cal", n), bouguetText(cameras[0]));
  EXPECT_ERROR_WITH(Sequence::open(parsec), "CAM3/ has no CALIB/Camera3.cal, CALIB/Camera4.cal has no folder CAM4/");

  const fs::path pose2sim = root_ / "pose2sim";
  writeText(pose2sim / "calibration" / "Calib.toml", pose2SimText(cameras, {"cam_01", "cam_02"}));
  writeVideo(pose2sim / "videos" / "cam01.avi", {cv::Mat(kHeight, kWidth, CV_8UC3, cv::Scalar::all(128))},
             cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 30.0);
  EXPECT_ERROR_WITH(Sequence::open(pose2sim), "Calib.toml: calibrates 2 cameras but videos/ has 1 videos");
  writeText(pose2sim / "calibration" / "Calib2.toml", "");
  EXPECT_ERROR_WITH(Sequence::open(pose2sim), "expected one Pose2Sim calibration (*.toml), found 2");
}

// --- the calibration parsers -----------------------------------------------------------------

vision::Camera parserCamera() {
  vision::Camera camera = vision::lookAtCamera("cam", {3.0, -2.0, 2.5}, {0.0, 0.0, 1.0}, 640, 480, 1.1);
  camera.distortion = {-0.3, 0.14, 0.001, -0.002, 0.0};  // Pose2Sim's files carry no k3
  return camera;
}

// `text` with its 1-based line `number` (lines end in CRLF or LF) replaced.
std::string withLine(const std::string& text, int number, const std::string& replacement) {
  std::istringstream in(text);
  std::string line, result;
  for (int n = 1; std::getline(in, line); ++n) result += (n == number ? replacement : line) + "\n";
  return result;
}

TEST(SequenceCalibration, BouguetFilesReadBackAndNameTheLineOfWhatIsWrong) {
  const vision::Camera camera = parserCamera();
  const std::string good = bouguetText(camera);
  const vision::Camera parsed = parseBouguetCalibration(good, "x.cal", "CAM1");
  EXPECT_EQ(parsed.name, "CAM1");
  EXPECT_EQ(parsed.width, 0) << "a .cal file has no image size";
  expectSameCamera(parsed, camera, 1e-9);
  // Blank lines and LF line ends are fine.
  expectSameCamera(parseBouguetCalibration(std::string("\n") + withLine(good, 5, "0\n"), "x.cal", "c"), camera, 1e-9);
  EXPECT_ERROR_WITH(parseBouguetCalibration(withLine(good, 7, "nan"), "x.cal", "c"), "x.cal:7: expected one finite number, found 'nan'");
  EXPECT_ERROR_WITH(parseBouguetCalibration(withLine(good, 3, "332.1 228.6"), "x.cal", "c"), "x.cal:3: expected one finite number");
  EXPECT_ERROR_WITH(parseBouguetCalibration(withLine(good, 25, ""), "x.cal", "c"), "x.cal:25: 24 numbers, a Bouguet .cal file has 25");
  EXPECT_ERROR_WITH(parseBouguetCalibration(good + "1\r\n", "x.cal", "c"), "x.cal:26: more than 25 numbers");
  EXPECT_ERROR_WITH(parseBouguetCalibration(withLine(good, 2, "-584"), "x.cal", "c"), "x.cal:2: the focal length fy must be positive");
  EXPECT_ERROR_WITH(parseBouguetCalibration(withLine(good, 11, "5"), "x.cal", "c"),
                    "x.cal:11: Rc_ext (numbers 11 to 19) is not a rotation");
  EXPECT_ERROR_WITH(parseBouguetCalibration("", "x.cal", "c"), "x.cal:1: 0 numbers");
}

TEST(SequenceCalibration, Pose2SimFilesReadBackAndNameTheLineOfWhatIsWrong) {
  const vision::Camera camera = parserCamera();
  const std::string good = pose2SimText({camera, camera}, {"cam_01", "cam_02"});
  const auto parsed = parsePose2SimCalibration(good, "c.toml");
  ASSERT_EQ(parsed.size(), 2u);
  EXPECT_EQ(parsed[1].name, "cam_02");
  EXPECT_EQ(parsed[1].width, 640);
  EXPECT_EQ(parsed[1].height, 480);
  expectSameCamera(parsed[1], camera, 1e-9);
  // Lines of the first table: 1 [cam_01], 3 size, 4 matrix, 5 distortions, 6 rotation,
  // 7 translation, 8 fisheye.
  EXPECT_ERROR_WITH(parsePose2SimCalibration(withLine(good, 8, "fisheye = true"), "c.toml"),
                    "c.toml:8: camera 'cam_01': fisheye cameras are not supported");
  EXPECT_ERROR_WITH(parsePose2SimCalibration(withLine(good, 7, ""), "c.toml"), "c.toml:1: camera 'cam_01': no 'translation'");
  EXPECT_ERROR_WITH(parsePose2SimCalibration(withLine(good, 3, "size = [640.5, 480]"), "c.toml"),
                    "c.toml:3: camera 'cam_01': 'size' must be [width, height] in whole pixels");
  EXPECT_ERROR_WITH(parsePose2SimCalibration(withLine(good, 6, "rotation = [1, 2]"), "c.toml"),
                    "c.toml:6: camera 'cam_01': 'rotation' must be 3 numbers");
  EXPECT_ERROR_WITH(parsePose2SimCalibration(withLine(good, 5, "distortions = [0, nan, 0, 0]"), "c.toml"),
                    "c.toml:5: camera 'cam_01': 'distortions' must be 4 or 5 finite numbers");
  EXPECT_ERROR_WITH(parsePose2SimCalibration(withLine(good, 4, "matrix = [[1, 0, 2], [0, 1, 2], [0, 1, 1]]"), "c.toml"),
                    "c.toml:4: camera 'cam_01': 'matrix' must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]");
  EXPECT_ERROR_WITH(parsePose2SimCalibration(withLine(good, 4, "matrix = = 1"), "c.toml"), "c.toml:4: ");
  EXPECT_ERROR_WITH(parsePose2SimCalibration("[metadata]\nadjusted = false\n", "c.toml"), "c.toml: no camera tables");
}

TEST(SequenceCalibrationFuzz, MutatedCalAndTomlFilesNeverCrash) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  const vision::Camera camera = parserCamera();
  const std::string cal = bouguetText(camera), toml = pose2SimText({camera}, {"cam_01"});
  const std::vector<std::string> cal_tokens{"\r\n", "\n", " ", "-", "1e309", "nan", "inf", "0", "1.5.2", std::string(1, '\0')};
  const std::vector<std::string> toml_tokens{"[", "]", "=", ",", "\"", "nan", "inf", "1e309", "[cam]", "matrix", "size",
                                             "rotation", "\n", "#", "true", "{", "}", "[[", "0.0"};
  // Whatever parses is a usable camera.
  auto expectUsable = [](const vision::Camera& parsed) {
    EXPECT_TRUE(parsed.K.allFinite() && parsed.R.allFinite() && parsed.t.allFinite());
    EXPECT_GT(parsed.K(0, 0), 0.0);
    EXPECT_NEAR(parsed.R.determinant(), 1.0, 1e-5);
  };
  int parsed_cal = 0, parsed_toml = 0;
  for (int i = 0; i < 2000; ++i) {
    try {
      expectUsable(parseBouguetCalibration(testing::mutate(cal, cal_tokens, rng), "fuzz.cal", "c"));
      ++parsed_cal;
    } catch (const Error&) {
    }
    try {
      for (const vision::Camera& parsed : parsePose2SimCalibration(testing::mutate(toml, toml_tokens, rng), "fuzz.toml")) {
        expectUsable(parsed);
        EXPECT_GT(parsed.width, 0);
      }
      ++parsed_toml;
    } catch (const Error&) {
    }
  }
  // Mutations often keep a file valid (a digit for a digit): the parsers accept some.
  EXPECT_GT(parsed_cal, 0);
  EXPECT_GT(parsed_toml, 0);
}

// --- the real recordings (../shared/data) ----------------------------------------------------

std::vector<double> numbersIn(const fs::path& path) {
  std::istringstream in(readTextFile(path));
  std::vector<double> numbers;
  for (double value; in >> value;) numbers.push_back(value);
  return numbers;
}

fs::path multiviewData(const std::string& name) { return testing::sharedDataDir() / "multiview" / name; }

TEST(SequenceData, ParsecBodytrackMatchesItsReadme) {
  const fs::path folder = multiviewData("parsec-bodytrack/sequenceB_4");
  PIROUETTE_REQUIRE_SHARED_DATA(folder);
  const Sequence sequence = Sequence::open(folder);
  EXPECT_EQ(sequence.layout(), "parsec");
  ASSERT_EQ(sequence.cameras().size(), 4u);
  EXPECT_EQ(sequence.frameCount(), 4);
  ASSERT_TRUE(sequence.hasMasks());
  EXPECT_EQ(sequence.backgroundFrameCount(), 0);
  // The README's camera centres, in mm.
  const std::array<Eigen::Vector3d, 4> centres{{{2761, 2547, 2539}, {-2121, 2446, 2578}, {-2033, -1871, 2528}, {2854, -1892, 2535}}};
  // Its check of the world frame: the initial pelvis (x, y) at the floor, its own height and
  // 1.7 m lands on the feet, the pelvis and the head of frame 0 in every view. The pelvis is
  // inside the silhouette; the floor point lies between the feet and 1.7 m about the top of
  // the head, so those two are within a few pixels of it (measured: 4 px at most).
  const std::vector<double> pose = numbersIn(folder / "InitialPose.txt");
  ASSERT_EQ(pose.size(), 31u);
  std::vector<cv::Point3d> pelvis_column;
  for (double z : {0.0, pose[5] / 1000.0, 1.7}) pelvis_column.emplace_back(pose[3] / 1000.0, pose[4] / 1000.0, z);
  const std::array<float, 3> most_pixels_off_mask{6.0f, 0.0f, 6.0f};
  for (int c = 0; c < 4; ++c) {
    const vision::Camera& camera = sequence.cameras()[c];
    EXPECT_EQ(camera.width, 640);
    EXPECT_EQ(camera.height, 480);
    EXPECT_LT((1000.0 * camera.centre() - centres[c]).norm(), 2.0) << camera.name << " centre " << camera.centre().transpose();
    // omc_ext, the last three numbers, is the rotation again as a Rodrigues vector.
    const std::vector<double> cal = numbersIn(folder / "CALIB" / cv::format("Camera%d.cal", c + 1));
    ASSERT_EQ(cal.size(), 25u);
    cv::Mat from_omc;
    cv::Rodrigues(cv::Vec3d(cal[22], cal[23], cal[24]), from_omc);
    Eigen::Matrix3d R;
    cv::cv2eigen(from_omc, R);
    EXPECT_LT((R - camera.R).cwiseAbs().maxCoeff(), 1e-8) << camera.name;

    cv::Mat outside_mask, pixels_off_mask;  // distance to the nearest silhouette pixel
    cv::bitwise_not(sequence.mask(c, 0), outside_mask);
    cv::distanceTransform(outside_mask, pixels_off_mask, cv::DIST_L2, cv::DIST_MASK_PRECISE);
    const auto pixels = testing::projectWithOpenCv(camera, pelvis_column);
    for (std::size_t i = 0; i < pixels.size(); ++i) {
      const cv::Point pixel(static_cast<int>(std::lround(pixels[i].x)), static_cast<int>(std::lround(pixels[i].y)));
      ASSERT_TRUE(cv::Rect(0, 0, 640, 480).contains(pixel)) << camera.name << " " << pixels[i];
      EXPECT_LE(pixels_off_mask.at<float>(pixel), most_pixels_off_mask[i])
          << camera.name << " z = " << pelvis_column[i].z << " at " << pixels[i];
    }
    const cv::Mat image = sequence.image(c, 0);
    ASSERT_EQ(image.type(), CV_8UC3);
    const cv::Mat grey = cv::imread((folder / cv::format("CAM%d/image0000.bmp", c + 1)).string(), cv::IMREAD_GRAYSCALE);
    std::vector<cv::Mat> channels;
    cv::split(image, channels);
    for (const cv::Mat& channel : channels) EXPECT_EQ(maxDifference(channel, grey), 0.0);
  }
}

TEST(SequenceData, Pose2SimDemoMatchesItsReadme) {
  const fs::path folder = multiviewData("pose2sim_demo_balancing_1person");
  PIROUETTE_REQUIRE_SHARED_DATA(folder);
  const Sequence sequence = Sequence::open(folder);
  EXPECT_EQ(sequence.layout(), "pose2sim");
  ASSERT_EQ(sequence.cameras().size(), 4u);
  EXPECT_EQ(sequence.frameCount(), 100);
  EXPECT_NEAR(sequence.fps(), 60.0, 1e-6);
  EXPECT_FALSE(sequence.hasMasks());
  EXPECT_EQ(sequence.backgroundFrameCount(), 0);
  const std::array<int, 4> widths{1080, 1080, 1088, 1088};  // cam01 and cam02 were re-encoded, 8 px narrower
  // Video frame 0 is the TRC's Frame# 1. Its keypoints were triangulated with Pose2Sim's
  // reading of the distortion (the raw Qualisys terms / 64), which is what its TOML holds and
  // what is used here.
  const auto keypoints = testing::trcKeypoints(folder / "reference_3d" / "S00_P00_T01_BalancingTrial_0-100.trc", 1);
  ASSERT_EQ(keypoints.size(), 21u);
  std::vector<cv::Point3d> points;
  for (const auto& [name, point] : keypoints) points.push_back(point);
  for (int c = 0; c < 4; ++c) {
    const vision::Camera& camera = sequence.cameras()[c];
    EXPECT_EQ(camera.name, cv::format("cam%02d", c + 1));
    EXPECT_EQ(camera.width, widths[c]);
    EXPECT_EQ(camera.height, 1920);
    EXPECT_GT(camera.centre().z(), 1.6) << camera.name << ": the README has the cameras 1.7 to 2.1 m high";
    EXPECT_LT(camera.centre().z(), 2.2) << camera.name;
    for (const auto& [name, point] : keypoints) EXPECT_GT(camera.toCamera({point.x, point.y, point.z}).z(), 1.0) << name;
    const auto pixels = testing::projectWithOpenCv(camera, points);
    for (const cv::Point2d& p : pixels)
      EXPECT_TRUE(p.x >= 0 && p.x < camera.width && p.y >= 0 && p.y < camera.height) << camera.name << " " << p;
    // Upright in every (portrait) view: the head above the ankles.
    const auto pixel_of = [&](const std::string& name) { return pixels[std::distance(keypoints.begin(), keypoints.find(name))]; };
    EXPECT_LT(pixel_of("Head").y + 400, pixel_of("RAnkle").y) << camera.name;
  }
  const cv::Mat image = sequence.image(1, 0);  // cam02, the VP9 one
  EXPECT_EQ(image.type(), CV_8UC3);
  EXPECT_EQ(image.cols, 1080);
  EXPECT_EQ(image.rows, 1920);
}

TEST(SequenceData, Pose2SimVideosSeekToTheFramesDecodedInOrder) {
  const fs::path folder = multiviewData("pose2sim_demo_balancing_1person");
  PIROUETTE_REQUIRE_SHARED_DATA(folder);
  const Sequence in_order = Sequence::open(folder), out_of_order = Sequence::open(folder);
  // Back far, ahead far, ahead a little, the same again: every way of reaching a frame.
  const std::vector<int> visits{60, 20, 45, 0, 59, 61, 61};
  for (int c : {0, 1}) {  // cam01 is H.264, cam02 VP9
    std::map<int, cv::Mat> reference;
    const auto start = std::chrono::steady_clock::now();
    for (int f = 0; f <= 61; ++f) {
      cv::Mat image = in_order.image(c, f);
      if (std::count(visits.begin(), visits.end(), f)) reference[f] = image;
    }
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count() / 62;
    std::printf("[          ] %s: %.1f ms per frame decoded in order\n", in_order.cameras()[c].name.c_str(), ms);
    RecordProperty(in_order.cameras()[c].name + "_ms_per_frame", std::to_string(ms));
    for (int f : visits)
      EXPECT_EQ(maxDifference(out_of_order.image(c, f), reference[f]), 0.0) << in_order.cameras()[c].name << " frame " << f;
  }
}

}  // namespace
}  // namespace pirouette::io
