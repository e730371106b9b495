#include "vision/draw.h"

#include <cmath>

#include <Eigen/Eigenvalues>
#include <opencv2/imgproc.hpp>

namespace pirouette::vision {
namespace {

std::optional<cv::Point> pixelOf(const Camera& camera, const Eigen::Vector3d& world, double scale) {
  const auto p = camera.project(world);
  if (!p || !p->allFinite() || p->cwiseAbs().maxCoeff() > 1e6) return std::nullopt;
  return cv::Point(static_cast<int>(std::lround(p->x() * scale)), static_cast<int>(std::lround(p->y() * scale)));
}

}  // namespace

std::optional<cv::RotatedRect> projectedEllipse(const Camera& camera, const Gaussian3& shape, double scale) {
  const auto centre = camera.project(shape.mean);
  if (!centre) return std::nullopt;
  constexpr double kStep = 1e-3;  // m: central differences of the projection
  Eigen::Matrix<double, 2, 3> jacobian;
  for (int axis = 0; axis < 3; ++axis) {
    const Eigen::Vector3d step = Eigen::Vector3d::Unit(axis) * kStep;
    const auto plus = camera.project(shape.mean + step), minus = camera.project(shape.mean - step);
    if (!plus || !minus) return std::nullopt;
    jacobian.col(axis) = (*plus - *minus) / (2 * kStep);
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> solver(jacobian * shape.cov * jacobian.transpose());
  const Eigen::Vector2d axes = 2 * 2 * solver.eigenvalues().cwiseMax(0).cwiseSqrt() * scale;  // full lengths of 2σ
  const Eigen::Vector2d major = solver.eigenvectors().col(1);
  return cv::RotatedRect(cv::Point2f(static_cast<float>(centre->x() * scale), static_cast<float>(centre->y() * scale)),
                         cv::Size2f(static_cast<float>(axes[1]), static_cast<float>(axes[0])),
                         static_cast<float>(std::atan2(major.y(), major.x()) * 180 / M_PI));
}

cv::Rect drawBlobs(cv::Mat& image, const Camera& camera, std::span<const ColourBlob> blobs, double scale, double opacity) {
  cv::Mat painted = image.clone();
  cv::Rect bounds;
  for (const ColourBlob& blob : blobs) {
    const auto ellipse = projectedEllipse(camera, blob.shape, scale);
    if (!ellipse || ellipse->size.width > 1e5 || ellipse->size.height > 1e5) continue;
    const Eigen::Vector3d rgb = blob.colour_mean.cwiseMax(0).cwiseMin(1) * 255;
    cv::ellipse(painted, *ellipse, cv::Scalar(rgb.z(), rgb.y(), rgb.x()), cv::FILLED, cv::LINE_AA);
    cv::ellipse(image, *ellipse, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    bounds |= ellipse->boundingRect();
  }
  cv::addWeighted(image, 1.0 - opacity, painted, opacity, 0.0, image);
  return bounds;
}

std::vector<std::pair<int, int>> skeletonBones(const body::BodyModel& model, const std::vector<std::string>& names) {
  const auto index = [&](const std::string& name) {
    for (std::size_t i = 0; i < names.size(); ++i)
      if (names[i] == name) return static_cast<int>(i);
    return -1;
  };
  std::vector<std::pair<int, int>> bones;
  const auto& segments = model.segments();
  for (std::size_t s = 0; s < segments.size(); ++s) {
    const int joint = index(segments[s].name);
    if (joint < 0) continue;
    if (segments[s].parent >= 0)
      if (const int parent = index(segments[segments[s].parent].name); parent >= 0) bones.emplace_back(parent, joint);
    if (const int end = index(segments[s].name + ".end"); end >= 0) bones.emplace_back(joint, end);
  }
  return bones;
}

void drawSkeleton(cv::Mat& image, const Camera& camera, std::span<const Eigen::Vector3d> points,
                  std::span<const std::pair<int, int>> bones, const cv::Scalar& colour, double scale, int thickness) {
  std::vector<std::optional<cv::Point>> pixels;
  for (const Eigen::Vector3d& p : points) pixels.push_back(pixelOf(camera, p, scale));
  for (const auto& [a, b] : bones) {
    if (a < 0 || b < 0 || a >= int(pixels.size()) || b >= int(pixels.size()) || !pixels[a] || !pixels[b]) continue;
    cv::line(image, *pixels[a], *pixels[b], colour, thickness, cv::LINE_8);
  }
  for (const auto& pixel : pixels)
    if (pixel) cv::circle(image, *pixel, thickness + 1, colour, cv::FILLED, cv::LINE_8);
}

}  // namespace pirouette::vision
