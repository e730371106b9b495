#include "body/kinematics.h"

#include "core/error.h"

namespace pirouette::body {
namespace {

Eigen::Matrix3d axisRotation(const Eigen::Vector3d& axis, double angle) {
  return Eigen::AngleAxisd(angle, axis).toRotationMatrix();
}

void checkPose(const BodyModel& model, const Eigen::VectorXd& pose) {
  if (pose.size() != model.poseSize()) {
    throw Error(fmt::format("pose has {} entries, the model takes {}", pose.size(), model.poseSize()));
  }
}

// True when `segment` is `ancestor` or lies below it.
bool inSubtree(const BodyModel& model, int segment, int ancestor) {
  for (int s = segment; s >= 0; s = model.segments()[s].parent) {
    if (s == ancestor) return true;
  }
  return false;
}

}  // namespace

Eigen::Matrix3d rootRotation(double yaw, double pitch, double roll) {
  return axisRotation(Eigen::Vector3d::UnitZ(), yaw) * axisRotation(Eigen::Vector3d::UnitX(), pitch) *
         axisRotation(Eigen::Vector3d::UnitY(), roll);
}

std::vector<SegmentFrame> forwardKinematics(const BodyModel& model, const Eigen::VectorXd& pose) {
  checkPose(model, pose);
  const auto& segments = model.segments();
  std::vector<SegmentFrame> frames(segments.size());
  for (std::size_t s = 0; s < segments.size(); ++s) {
    const Segment& segment = segments[s];
    SegmentFrame& frame = frames[s];
    if (segment.parent < 0) {
      frame.rotation = rootRotation(pose[3], pose[4], pose[5]);
      frame.joint = pose.head<3>() + segment.joint_offset;
    } else {
      const SegmentFrame& parent = frames[segment.parent];
      frame.rotation = parent.rotation;
      frame.joint = parent.joint + parent.rotation * segment.joint_offset;
    }
    for (const int d : segment.dofs) {
      frame.rotation = frame.rotation * axisRotation(model.dofs()[d].axis, pose[kRootDofs + d]);
    }
    frame.end = frame.joint + frame.rotation * segment.bone;
  }
  return frames;
}

Eigen::Vector3d pointPosition(const std::vector<SegmentFrame>& frames, const ModelPoint& point) {
  const SegmentFrame& frame = frames.at(point.segment);
  return (point.at_end ? frame.end : frame.joint) + frame.rotation * point.offset;
}

Eigen::MatrixXd pointJacobian(const BodyModel& model, const Eigen::VectorXd& pose, std::span<const ModelPoint> points) {
  const auto frames = forwardKinematics(model, pose);
  Eigen::MatrixXd jacobian = Eigen::MatrixXd::Zero(3 * static_cast<Eigen::Index>(points.size()), model.poseSize());
  // Root rotation axes in the world: yaw about Z, then pitch about the yawed X, then roll
  // about the yawed-and-pitched Y.
  const Eigen::Matrix3d yawed = axisRotation(Eigen::Vector3d::UnitZ(), pose[3]);
  const Eigen::Matrix3d pitched = yawed * axisRotation(Eigen::Vector3d::UnitX(), pose[4]);
  const Eigen::Vector3d root_axes[3] = {Eigen::Vector3d::UnitZ(), yawed * Eigen::Vector3d::UnitX(),
                                        pitched * Eigen::Vector3d::UnitY()};
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d p = pointPosition(frames, points[i]);
    auto rows = jacobian.middleRows<3>(3 * static_cast<Eigen::Index>(i));
    rows.leftCols<3>() = Eigen::Matrix3d::Identity();
    for (int k = 0; k < 3; ++k) rows.col(3 + k) = root_axes[k].cross(p - frames[0].joint);
    for (std::size_t s = 1; s < model.segments().size(); ++s) {
      if (!inSubtree(model, points[i].segment, static_cast<int>(s))) continue;
      const Segment& segment = model.segments()[s];
      // The DOFs of segment s act one after another on the parent's frame.
      Eigen::Matrix3d rotation = frames[segment.parent].rotation;
      for (const int d : segment.dofs) {
        const Eigen::Vector3d axis = rotation * model.dofs()[d].axis;
        rows.col(kRootDofs + d) = axis.cross(p - frames[s].joint);
        rotation = rotation * axisRotation(model.dofs()[d].axis, pose[kRootDofs + d]);
      }
    }
  }
  return jacobian;
}

}  // namespace pirouette::body
