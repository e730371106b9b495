#pragma once
// Retargeting a BVH take onto the body model: the subject's proportions from the BVH rest
// skeleton, then per frame a bounded least-squares IK fit of the model's points to the BVH
// joints (Levenberg–Marquardt, projected onto the joint bounds, warm-started from the previous
// frame so angles stay continuous: no wrapping), with the fit residual of every point.
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"
#include "body/bvh.h"
#include "body/skeleton_map.h"

namespace pirouette::body {

struct RetargetOptions {
  std::optional<double> units;   // metres per file unit; detected from the skeleton when absent
  std::optional<double> fps;     // output frame rate; the file's own when absent
  int start_frame = 0;           // first frame of the file that is used
  const SkeletonMap* map = nullptr;  // detected from the joint names when null
  std::function<void(int done, int total)> progress;
};

struct Retargeted {
  BodyModel subject;                    // the model with the subject's proportions
  std::string convention;
  double units = 1.0;                   // metres per file unit used
  double fps = 30.0;
  std::vector<ModelPoint> points{};     // the fitted points, in skeleton-map order
  std::vector<std::string> point_names{};
  std::vector<Eigen::VectorXd> poses{};  // one per output frame
  // Ground truth for scoring a tracker: the BVH joints for each point (world, m, Z up).
  std::vector<std::vector<Eigen::Vector3d>> truth{};
  std::vector<std::vector<double>> residuals{};  // per frame, per point: |model − truth| (m)
};

Retargeted retarget(const BvhMotion& motion, const BodyModel& model, const RetargetOptions& options = {});

// The subject model alone (proportions from the rest skeleton).
BodyModel subjectModel(const BvhMotion& motion, const BodyModel& model, const SkeletonMap& map, double units);

// The model's skeleton and poses as BVH: Y up, centimetres, one joint per segment with
// Zrotation Xrotation Yrotation channels (root: positions first), End Sites at leaf bones.
BvhMotion modelToBvh(const BodyModel& model, const std::vector<Eigen::VectorXd>& poses, double fps);

}  // namespace pirouette::body
