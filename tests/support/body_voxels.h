#pragma once
// Voxels drawn from the generating process blob EM and the pose refiner assume: the
// appearance's blobs placed at a pose (blob j with probability π_j), plus a share of outliers
// uniform over a box around the body.
#include <cmath>
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"
#include "body/kinematics.h"
#include "core/gaussian.h"
#include "core/sampling.h"
#include "tracking/voxels.h"
#include "vision/appearance.h"

namespace pirouette::testing {

inline tracking::Voxels drawBodyVoxels(const body::BodyModel& body, const vision::AppearanceModel& appearance,
                                       const Eigen::VectorXd& pose, int count, double outlier_share, Rng& rng) {
  const std::vector<ColourBlob> blobs = appearance.place(body::forwardKinematics(body, pose));
  std::vector<double> log_weights;
  for (const ColourBlob& b : blobs) log_weights.push_back(std::log(b.weight));
  tracking::Voxels voxels;
  for (int i = 0; i < count; ++i) {
    Eigen::Vector3d x;
    if (rng.uniform() < outlier_share) {
      x = pose.head<3>() + Eigen::Vector3d(rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-0.9, 0.8));
    } else {
      x = sample(blobs[drawFromLogWeights(log_weights, rng)].shape, rng);
    }
    voxels.positions.push_back(x.cast<float>());
    voxels.colours.push_back(Eigen::Vector3f(rng.uniform(), rng.uniform(), rng.uniform()));
  }
  return voxels;
}

}  // namespace pirouette::testing
