#pragma once
// A blob with colour (paper §5.1): a spatial Gaussian, a colour Gaussian and their
// cross-covariance Σ_XC, as blob EM fits it to coloured voxels and the appearance model learns
// from it. Spatial and colour are independent inside a blob for the fit (block-diagonal 6-D);
// Σ_XC is measured on the data afterwards, for the split criterion of §5.1.
#include <Eigen/Core>

#include "core/gaussian.h"

namespace pirouette {

struct ColourBlob {
  double weight = 0.0;
  Gaussian3 shape;  // metres
  Eigen::Vector3d colour_mean = Eigen::Vector3d::Constant(0.5);  // RGB in [0, 1]
  Eigen::Matrix3d colour_cov = Eigen::Matrix3d::Identity();
  Eigen::Matrix3d cross_cov = Eigen::Matrix3d::Zero();  // Σ_XC: rows space, columns colour
  double count = 0.0;  // effective number of voxels behind the fit (Σ responsibilities)
};

}  // namespace pirouette
