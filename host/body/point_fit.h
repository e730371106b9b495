#pragma once
// Fitting a pose to target positions of model points (inverse kinematics): bounded
// Levenberg–Marquardt on Σ_i |W_i (p_i(q) − t_i)|², each step projected onto the joint bounds,
// with the analytic Jacobian of kinematics.h. W_i is a 3×3 weight per point (identity when none
// are given): the retargeting fits joints to mocap markers with W = I, the tracker's articulated
// EM fits its blob centres to their voxels' means with W = √N_j·Σ_j^(−½) (tracking/pose_refiner.h).
#include <span>
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"

namespace pirouette::body {

// The model's pose bounds with every `held` entry pinned at q's value, so that clamping into them
// leaves the held entries as q has them (even outside their bounds). Throws Error for an index
// outside the pose.
struct PoseBounds {
  Eigen::VectorXd lower, upper;
  Eigen::VectorXd clamp(const Eigen::VectorXd& q) const { return q.cwiseMax(lower).cwiseMin(upper); }
};
PoseBounds boundsHolding(const BodyModel& model, const Eigen::VectorXd& q, std::span<const int> held);

class PointFitter {
 public:
  PointFitter(const BodyModel& model, std::vector<ModelPoint> points);

  // From q, at most `max_iterations` accepted or rejected LM steps; stops when a step gains
  // less than a billionth of the cost. `weights`: empty, or one per point. The pose entries
  // listed in `held` stay as q has them (even outside their bounds); throws Error for an index
  // outside the pose.
  Eigen::VectorXd solve(Eigen::VectorXd q, const std::vector<Eigen::Vector3d>& targets, int max_iterations,
                        std::span<const Eigen::Matrix3d> weights = {}, std::span<const int> held = {}) const;
  Eigen::VectorXd residual(const Eigen::VectorXd& q, const std::vector<Eigen::Vector3d>& targets,
                           std::span<const Eigen::Matrix3d> weights = {}) const;

 private:
  const BodyModel& model_;
  std::vector<ModelPoint> points_;
};

}  // namespace pirouette::body
