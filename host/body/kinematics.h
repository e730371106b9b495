#pragma once
// Forward kinematics of the body model (CPU, Eigen): pose → segment frames → model points,
// and the analytic Jacobian of points with respect to the pose (every DOF is a rotation about
// an axis through its joint, so ∂p/∂θ = ω × (p − joint); the root position enters as I).
#include <span>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

#include "body/body_model.h"

namespace pirouette::body {

struct SegmentFrame {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();  // segment frame → world
  Eigen::Vector3d joint = Eigen::Vector3d::Zero();          // the joint (segment origin), world
  Eigen::Vector3d end = Eigen::Vector3d::Zero();            // the bone's end, world
};

Eigen::Matrix3d rootRotation(double yaw, double pitch, double roll);

std::vector<SegmentFrame> forwardKinematics(const BodyModel& model, const Eigen::VectorXd& pose);

Eigen::Vector3d pointPosition(const std::vector<SegmentFrame>& frames, const ModelPoint& point);

// Rows 3i..3i+2 hold ∂points[i]/∂pose (3·points.size() × poseSize()).
Eigen::MatrixXd pointJacobian(const BodyModel& model, const Eigen::VectorXd& pose, std::span<const ModelPoint> points);

}  // namespace pirouette::body
