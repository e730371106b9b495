// Cameras against OpenCV: projection vs cv::projectPoints, undistortion vs cv::undistortPoints,
// calibration files that OpenCV itself reads back.
#include "vision/camera.h"

#include <filesystem>
#include <fstream>
#include <random>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

#include "core/error.h"
#include "support/opencv_projection.h"
#include "support/test_seed.h"

namespace pirouette::vision {
namespace {

Camera randomCamera(std::mt19937_64& rng, const std::string& name) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const double azimuth = 3.2 * u(rng);
  const Eigen::Vector3d eye(4 * std::cos(azimuth), 4 * std::sin(azimuth), 1.5 + 0.8 * u(rng));
  Camera camera = lookAtCamera(name, eye, {0.3 * u(rng), 0.3 * u(rng), 1.0}, 640, 480, 1.0 + 0.3 * u(rng));
  camera.distortion = {0.1 * u(rng), 0.02 * u(rng), 0.002 * u(rng), 0.002 * u(rng), 0.005 * u(rng)};
  return camera;
}

std::vector<cv::Point2d> openCvProjection(const Camera& camera, const std::vector<Eigen::Vector3d>& points) {
  std::vector<cv::Point3d> object;
  for (const auto& p : points) object.emplace_back(p.x(), p.y(), p.z());
  return testing::projectWithOpenCv(camera, object);
}

TEST(Camera, ProjectionMatchesOpenCv) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 20; ++trial) {
    const Camera camera = randomCamera(rng, "c");
    std::vector<Eigen::Vector3d> points;
    for (int i = 0; i < 50; ++i) points.emplace_back(u(rng), u(rng), 1.0 + u(rng));
    const auto expected = openCvProjection(camera, points);
    for (std::size_t i = 0; i < points.size(); ++i) {
      const auto pixel = camera.project(points[i]);
      ASSERT_TRUE(pixel);
      EXPECT_NEAR(pixel->x(), expected[i].x, 1e-7);
      EXPECT_NEAR(pixel->y(), expected[i].y, 1e-7);
    }
  }
}

TEST(Camera, PixelRaysReprojectOntoTheirPixels) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> x(0, 640), y(0, 480), depth(0.5, 10);
  for (int trial = 0; trial < 10; ++trial) {
    const Camera camera = randomCamera(rng, "c");
    for (int i = 0; i < 100; ++i) {
      const Eigen::Vector2d pixel(x(rng), y(rng));
      const Eigen::Vector3d world = camera.centre() + depth(rng) * camera.pixelRay(pixel);
      const auto back = camera.project(world);
      ASSERT_TRUE(back);
      EXPECT_NEAR((*back - pixel).norm(), 0.0, 1e-6) << "pixel " << pixel.transpose();
    }
  }
}

TEST(Camera, UndistortMatchesOpenCv) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  const Camera camera = randomCamera(rng, "c");
  std::vector<cv::Point2d> pixels;
  for (int i = 0; i < 100; ++i) pixels.emplace_back(6.4 * i, 4.8 * ((i * 37) % 100));
  cv::Mat K;
  cv::eigen2cv(camera.K, K);
  std::vector<cv::Point2d> normalised;
  cv::undistortPoints(pixels, normalised, K, std::vector<double>(camera.distortion.begin(), camera.distortion.end()));
  for (std::size_t i = 0; i < pixels.size(); ++i) {
    const Eigen::Vector2d ours = camera.undistort({pixels[i].x, pixels[i].y});
    // OpenCV iterates a fixed 5 times; ours to convergence, so agree to OpenCV's accuracy.
    EXPECT_NEAR(ours.x(), normalised[i].x, 1e-4);
    EXPECT_NEAR(ours.y(), normalised[i].y, 1e-4);
  }
}

TEST(Camera, LookAtPutsTheTargetInTheCentreWithZUp) {
  const Camera camera = lookAtCamera("c", {5, 1, 2}, {0, 0, 1}, 320, 240, 1.0);
  const auto centre = camera.project({0, 0, 1});
  ASSERT_TRUE(centre);
  EXPECT_NEAR(centre->x(), 160, 1e-9);
  EXPECT_NEAR(centre->y(), 120, 1e-9);
  EXPECT_LT(camera.project({0, 0, 1.5})->y(), 120);  // up in the world is up in the image
  EXPECT_TRUE((camera.R * camera.R.transpose()).isIdentity(1e-12));
  EXPECT_NEAR(camera.R.determinant(), 1.0, 1e-12);
  EXPECT_THROW(lookAtCamera("c", {0, 0, 5}, {0, 0, 1}, 320, 240, 1.0), Error);
}

class CalibrationFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() / ("pirouette_calib_" + std::to_string(::getpid()));
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_);
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  std::filesystem::path dir_;
};

TEST_F(CalibrationFiles, RoundTripAndOpenCvReadsThemUnchanged) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  std::vector<Camera> cameras{randomCamera(rng, "c0"), randomCamera(rng, "c1"), randomCamera(rng, "side_2")};
  cameras[1].width = 320;
  cameras[1].height = 200;
  writeCalibration(dir_, cameras);
  const std::vector<Camera> back = readCalibration(dir_);
  ASSERT_EQ(back.size(), cameras.size());
  for (std::size_t i = 0; i < cameras.size(); ++i) {
    EXPECT_EQ(back[i].name, cameras[i].name);
    EXPECT_EQ(back[i].width, cameras[i].width);
    EXPECT_EQ(back[i].height, cameras[i].height);
    EXPECT_TRUE(back[i].K.isApprox(cameras[i].K, 1e-12));
    EXPECT_TRUE(back[i].R.isApprox(cameras[i].R, 1e-9));
    EXPECT_TRUE(back[i].t.isApprox(cameras[i].t, 1e-12));
    for (int d = 0; d < 5; ++d) EXPECT_DOUBLE_EQ(back[i].distortion[d], cameras[i].distortion[d]);
  }
  // Plain OpenCV, EasyMocap style: Rot_ is the Rodrigues R_ as a matrix.
  cv::FileStorage extri((dir_ / "extri.yml").string(), cv::FileStorage::READ);
  cv::Mat rvec, rot, from_rvec;
  extri["R_c1"] >> rvec;
  extri["Rot_c1"] >> rot;
  cv::Rodrigues(rvec, from_rvec);
  EXPECT_LT(cv::norm(from_rvec, rot, cv::NORM_INF), 1e-12);
}

TEST_F(CalibrationFiles, MissingOrMalformedFilesAreClearErrors) {
  EXPECT_THROW(
      {
        try {
          readCalibration(dir_);
        } catch (const Error& e) {
          EXPECT_NE(std::string(e.what()).find("intri.yml: no such file"), std::string::npos) << e.what();
          throw;
        }
      },
      Error);
  writeCalibration(dir_, {lookAtCamera("a", {3, 0, 1}, {0, 0, 1}, 64, 48, 1.0)});
  std::ofstream(dir_ / "extri.yml") << "%YAML:1.0\n---\nnames: [ a ]\n";
  EXPECT_THROW(readCalibration(dir_), Error);
  std::ofstream(dir_ / "extri.yml") << "\x01\x02 not yaml {{{";
  EXPECT_THROW(readCalibration(dir_), Error);
}

}  // namespace
}  // namespace pirouette::vision
