#pragma once
// Drawing the model over camera images (OpenCV), shared by `pirouette blobs` (overlay.png) and
// the viewer: the 2σ ellipse of a 3-D Gaussian as a camera sees it, blobs as translucent
// ellipses in their own colours, and a skeleton of named model points.
#include <optional>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "body/body_model.h"
#include "core/colour_blob.h"
#include "core/gaussian.h"
#include "vision/camera.h"

namespace pirouette::vision {

// The 2σ ellipse of a 3-D Gaussian seen by a camera: the projection linearised at the mean;
// nullopt when the mean (or a step around it) is behind the camera. `scale` maps the camera's
// pixels to the image drawn on (a resized tile).
std::optional<cv::RotatedRect> projectedEllipse(const Camera& camera, const Gaussian3& shape, double scale = 1.0);

// Each blob a filled ellipse in its colour, blended `opacity` over `image`, with a thin white
// outline. Returns the bounding box of the ellipses drawn (empty when none).
cv::Rect drawBlobs(cv::Mat& image, const Camera& camera, std::span<const ColourBlob> blobs, double scale = 1.0,
                   double opacity = 0.6);

// The bones between named points of a body model ("pelvis", "l_forearm.end", as
// io::groundTruthPoints names them), as index pairs into `names`: every segment's joint to its
// parent's joint, and a leaf segment's joint to its bone's end. Names that are not the model's
// are left out (they get a dot, no bone).
std::vector<std::pair<int, int>> skeletonBones(const body::BodyModel& model, const std::vector<std::string>& names);

// The bones as lines and every point as a dot of `colour` (no antialiasing: the colour is
// exact on the lines, which the tests rely on).
void drawSkeleton(cv::Mat& image, const Camera& camera, std::span<const Eigen::Vector3d> points,
                  std::span<const std::pair<int, int>> bones, const cv::Scalar& colour, double scale = 1.0, int thickness = 2);

}  // namespace pirouette::vision
