#pragma once
// The feature space of paper §2.2: per frame X_t = (x_t, ẋ_t), the joint angles (no global
// position or orientation) and their change per tracking frame, ẋ_t = x_t − x_{t−1}. Angles
// arrive unwrapped (retargeting warm-starts every frame), so the difference needs no wrapping.
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"

namespace pirouette::motion {

// Dimension of X for a model: twice its joint DOFs (38 for the default model).
int featureDimension(const body::BodyModel& model);

// One row per frame from the second on: [x_t, x_t − x_{t−1}]. `poses` are full pose vectors
// (root first, body_model.h); fewer than two poses give no rows.
Eigen::MatrixXd featuresFromPoses(const body::BodyModel& model, const std::vector<Eigen::VectorXd>& poses);

// The joint angles x and velocities ẋ of a feature row.
Eigen::VectorXd anglesOf(const Eigen::VectorXd& feature);
Eigen::VectorXd velocitiesOf(const Eigen::VectorXd& feature);

}  // namespace pirouette::motion
