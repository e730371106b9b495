#pragma once
// The box of world space a sequence is captured in (m, Z up): where the studio fits its rig,
// where the visual hull carves.
#include <Eigen/Core>

namespace pirouette::vision {

struct CaptureVolume {
  Eigen::Vector3d min = Eigen::Vector3d::Zero(), max = Eigen::Vector3d::Zero();

  Eigen::Vector3d size() const { return max - min; }
  bool contains(const Eigen::Vector3d& p) const {
    return (p.array() >= min.array()).all() && (p.array() <= max.array()).all();
  }
};

}  // namespace pirouette::vision
