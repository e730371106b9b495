#pragma once
// The independent truth for projections: cv::projectPoints on a camera's K, R, t, distortion.
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>

#include "vision/camera.h"

namespace pirouette::testing {

inline std::vector<cv::Point2d> projectWithOpenCv(const vision::Camera& camera, const std::vector<cv::Point3d>& points) {
  cv::Mat K, R, t, rvec;
  cv::eigen2cv(camera.K, K);
  cv::eigen2cv(camera.R, R);
  cv::eigen2cv(camera.t, t);
  cv::Rodrigues(R, rvec);
  std::vector<cv::Point2d> pixels;
  cv::projectPoints(points, rvec, t, K, std::vector<double>(camera.distortion.begin(), camera.distortion.end()), pixels);
  return pixels;
}

}  // namespace pirouette::testing
