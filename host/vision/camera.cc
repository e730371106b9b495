#include "vision/camera.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/eigen.hpp>

#include "core/error.h"

namespace pirouette::vision {
namespace {

// Brown–Conrady distortion of normalised coordinates (OpenCV's 5-coefficient model).
Eigen::Vector2d distort(const std::array<double, 5>& d, const Eigen::Vector2d& xy) {
  const double x = xy.x(), y = xy.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (d[0] + r2 * (d[1] + r2 * d[4]));
  return {x * radial + 2.0 * d[2] * x * y + d[3] * (r2 + 2.0 * x * x),
          y * radial + d[2] * (r2 + 2.0 * y * y) + 2.0 * d[3] * x * y};
}

}  // namespace

std::optional<Eigen::Vector2d> Camera::project(const Eigen::Vector3d& world) const {
  const Eigen::Vector3d c = toCamera(world);
  if (c.z() <= 1e-9) return std::nullopt;
  const Eigen::Vector2d xy = distort(distortion, c.head<2>() / c.z());
  return Eigen::Vector2d(K(0, 0) * xy.x() + K(0, 1) * xy.y() + K(0, 2), K(1, 1) * xy.y() + K(1, 2));
}

Eigen::Vector2d Camera::undistort(const Eigen::Vector2d& pixel) const {
  const double y = (pixel.y() - K(1, 2)) / K(1, 1);
  const Eigen::Vector2d distorted((pixel.x() - K(0, 2) - K(0, 1) * y) / K(0, 0), y);
  // Fixed-point iteration x ← (x_d − tangential(x)) / radial(x), as cv::undistortPoints does;
  // converges for the mild distortion of real lenses.
  Eigen::Vector2d xy = distorted;
  for (int iteration = 0; iteration < 20; ++iteration) {
    const Eigen::Vector2d error = distort(distortion, xy) - distorted;
    if (error.squaredNorm() < 1e-24) break;
    const double r2 = xy.squaredNorm();
    const double radial = 1.0 + r2 * (distortion[0] + r2 * (distortion[1] + r2 * distortion[4]));
    xy -= error / radial;
  }
  return xy;
}

Eigen::Vector3d Camera::pixelRay(const Eigen::Vector2d& pixel) const {
  const Eigen::Vector2d xy = undistort(pixel);
  return (R.transpose() * Eigen::Vector3d(xy.x(), xy.y(), 1.0)).normalized();
}

Camera lookAtCamera(std::string name, const Eigen::Vector3d& eye, const Eigen::Vector3d& target, int width, int height,
                    double horizontal_fov_rad) {
  const Eigen::Vector3d forward = target - eye;
  if (forward.norm() < 1e-9) throw Error(fmt::format("camera {}: eye and target coincide", name));
  const Eigen::Vector3d z = forward.normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitZ());  // image right
  if (x.norm() < 1e-6) throw Error(fmt::format("camera {}: looks straight up or down", name));
  Camera camera;
  camera.name = std::move(name);
  camera.width = width;
  camera.height = height;
  camera.R.row(0) = x.normalized();
  camera.R.row(2) = z;
  camera.R.row(1) = z.cross(camera.R.row(0).transpose());  // image down
  camera.t = -camera.R * eye;
  const double focal = 0.5 * width / std::tan(0.5 * horizontal_fov_rad);
  camera.K << focal, 0, 0.5 * width, 0, focal, 0.5 * height, 0, 0, 1;
  return camera;
}

CaptureVolume jointlySeenVolume(const std::vector<Camera>& cameras, double top) {
  if (cameras.empty()) throw Error("no cameras");
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(1e300), hi = -lo;
  for (const Camera& camera : cameras) lo = lo.cwiseMin(camera.centre().head<2>()), hi = hi.cwiseMax(camera.centre().head<2>());
  // Sample the floor between the cameras on a 5 cm grid (at most 400 × 400 points).
  const double step = std::max(0.05, (hi - lo).maxCoeff() / 400);
  CaptureVolume volume{{1e300, 1e300, -kBelowFloor}, {-1e300, -1e300, top}};
  bool any = false;
  for (double x = lo.x(); x <= hi.x(); x += step)
    for (double y = lo.y(); y <= hi.y(); y += step) {
      const bool seen = std::all_of(cameras.begin(), cameras.end(), [&](const Camera& camera) {
        // The floor and a point at hip height: cameras that look down see the top of the
        // volume only near its middle, so the top would make the common area too small.
        for (const double z : {0.0, std::min(1.0, top)}) {
          const auto pixel = camera.project({x, y, z});
          if (!pixel || pixel->x() < 0 || pixel->y() < 0 || pixel->x() > camera.width - 1 || pixel->y() > camera.height - 1)
            return false;
        }
        return true;
      });
      if (!seen) continue;
      any = true;
      volume.min.head<2>() = volume.min.head<2>().cwiseMin(Eigen::Vector2d(x, y));
      volume.max.head<2>() = volume.max.head<2>().cwiseMax(Eigen::Vector2d(x, y));
    }
  if (!any) throw Error(fmt::format("the {} cameras see no floor in common up to {} m", cameras.size(), top));
  return volume;
}

void writeCalibration(const std::filesystem::path& dir, const std::vector<Camera>& cameras) {
  std::vector<std::string> names;
  for (const Camera& camera : cameras) names.push_back(camera.name);
  cv::FileStorage intri((dir / "intri.yml").string(), cv::FileStorage::WRITE);
  cv::FileStorage extri((dir / "extri.yml").string(), cv::FileStorage::WRITE);
  if (!intri.isOpened() || !extri.isOpened()) throw Error(fmt::format("{}: cannot write the calibration", dir.string()));
  intri << "names" << names;
  extri << "names" << names;
  for (const Camera& camera : cameras) {
    cv::Mat K, R, t, rvec;
    cv::eigen2cv(camera.K, K);
    cv::eigen2cv(camera.R, R);
    cv::eigen2cv(camera.t, t);
    cv::Rodrigues(R, rvec);
    intri << "K_" + camera.name << K;
    intri << "dist_" + camera.name << cv::Mat(1, 5, CV_64F, const_cast<double*>(camera.distortion.data())).clone();
    intri << "W_" + camera.name << camera.width << "H_" + camera.name << camera.height;
    extri << "R_" + camera.name << rvec << "Rot_" + camera.name << R << "T_" + camera.name << t;
  }
}

namespace {

cv::FileStorage openStorage(const std::filesystem::path& path) {
  if (!std::filesystem::is_regular_file(path)) throw Error(fmt::format("{}: no such file", path.string()));
  try {
    cv::FileStorage storage(path.string(), cv::FileStorage::READ);
    if (storage.isOpened()) return storage;
  } catch (const cv::Exception&) {
  }
  throw Error(fmt::format("{}: not an OpenCV FileStorage file", path.string()));
}

cv::Mat readMatrix(const cv::FileStorage& storage, const std::filesystem::path& path, const std::string& key, int rows,
                   int cols) {
  cv::Mat matrix;
  try {
    storage[key] >> matrix;
  } catch (const cv::Exception&) {
  }
  if (matrix.empty()) throw Error(fmt::format("{}: no matrix '{}'", path.string(), key));
  if (matrix.total() != static_cast<std::size_t>(rows * cols))
    throw Error(fmt::format("{}: '{}' has {} entries, expected {}", path.string(), key, matrix.total(), rows * cols));
  matrix.convertTo(matrix, CV_64F);
  return matrix.reshape(1, rows);
}

}  // namespace

std::vector<Camera> readCalibration(const std::filesystem::path& dir) {
  const std::filesystem::path intri_path = dir / "intri.yml", extri_path = dir / "extri.yml";
  cv::FileStorage intri = openStorage(intri_path), extri = openStorage(extri_path);
  std::vector<std::string> names;
  try {
    intri["names"] >> names;
  } catch (const cv::Exception&) {
  }
  if (names.empty()) throw Error(fmt::format("{}: no camera names", intri_path.string()));
  std::vector<Camera> cameras;
  for (const std::string& name : names) {
    Camera camera;
    camera.name = name;
    cv::cv2eigen(readMatrix(intri, intri_path, "K_" + name, 3, 3), camera.K);
    const cv::Mat dist = readMatrix(intri, intri_path, "dist_" + name, 1, 5);
    for (int i = 0; i < 5; ++i) camera.distortion[i] = dist.at<double>(0, i);
    if (!intri["W_" + name].empty()) camera.width = static_cast<int>(intri["W_" + name]);
    if (!intri["H_" + name].empty()) camera.height = static_cast<int>(intri["H_" + name]);
    // Rot_ is redundant with R_ (EasyMocap writes both); the Rodrigues vector is the primary.
    cv::Mat rotation;
    cv::Rodrigues(readMatrix(extri, extri_path, "R_" + name, 3, 1), rotation);
    cv::cv2eigen(rotation, camera.R);
    cv::cv2eigen(readMatrix(extri, extri_path, "T_" + name, 3, 1), camera.t);
    if (camera.K(0, 0) <= 0 || camera.K(1, 1) <= 0)
      throw Error(fmt::format("{}: K_{} has a non-positive focal length", intri_path.string(), name));
    cameras.push_back(std::move(camera));
  }
  return cameras;
}

}  // namespace pirouette::vision
