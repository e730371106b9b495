#pragma once
// A calibrated camera in OpenCV's model (DESIGN §3): pinhole K, distortion (k1 k2 p1 p2 k3),
// extrinsics world → camera Xc = R·Xw + t, image size. Calibrations are read and written in
// the EasyMocap layout (intri.yml + extri.yml, OpenCV FileStorage) so OpenCV reads them back
// unchanged.
#include <array>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "vision/capture_volume.h"

namespace pirouette::vision {

struct Camera {
  std::string name;
  int width = 0, height = 0;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  std::array<double, 5> distortion{};  // k1 k2 p1 p2 k3
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();

  Eigen::Vector3d centre() const { return -R.transpose() * t; }
  Eigen::Vector3d toCamera(const Eigen::Vector3d& world) const { return R * world + t; }
  // Pixel (x right, y down) of a world point, distortion applied; nullopt behind the camera.
  std::optional<Eigen::Vector2d> project(const Eigen::Vector3d& world) const;
  // The normalised image coordinates (z = 1, camera frame) whose distorted projection is the
  // pixel (iterative inversion of the distortion, as cv::undistortPoints does).
  Eigen::Vector2d undistort(const Eigen::Vector2d& pixel) const;
  // Unit direction, in world coordinates, of the ray through a pixel.
  Eigen::Vector3d pixelRay(const Eigen::Vector2d& pixel) const;
};

// A camera at `eye` looking at `target` with world Z up; focal length from the horizontal
// field of view. Throws Error for degenerate placements (eye == target, looking straight down).
Camera lookAtCamera(std::string name, const Eigen::Vector3d& eye, const Eigen::Vector3d& target, int width, int height,
                    double horizontal_fov_rad);

// Where a sequence without a stated capture volume is captured (DESIGN §4): the floor area
// every camera sees, at the floor and 1 m above it, from kBelowFloor under the floor to `top`.
// Throws Error when the cameras see no floor in common.
CaptureVolume jointlySeenVolume(const std::vector<Camera>& cameras, double top = 2.5);

// How far below z = 0 such a volume starts: a calibration's floor is only roughly z = 0
// (PARSEC's feet reach 6 cm below it, and a volume from the floor up cut them off).
constexpr double kBelowFloor = 0.1;

// EasyMocap calibration: dir/intri.yml (names, K_<cam>, dist_<cam>, W_<cam>, H_<cam>) and
// dir/extri.yml (names, R_<cam> Rodrigues, Rot_<cam>, T_<cam>).
void writeCalibration(const std::filesystem::path& dir, const std::vector<Camera>& cameras);
// Throws Error "path: what is wrong" for missing files or entries. A camera without W_/H_
// (calibrations from other tools) gets width = height = 0: the caller takes the image's size.
std::vector<Camera> readCalibration(const std::filesystem::path& dir);

}  // namespace pirouette::vision
