#include "motion/features.h"

#include "core/error.h"

namespace pirouette::motion {

int featureDimension(const body::BodyModel& model) { return 2 * static_cast<int>(model.dofs().size()); }

Eigen::MatrixXd featuresFromPoses(const body::BodyModel& model, const std::vector<Eigen::VectorXd>& poses) {
  const int joints = static_cast<int>(model.dofs().size());
  if (poses.size() < 2) return Eigen::MatrixXd(0, 2 * joints);
  Eigen::MatrixXd features(static_cast<Eigen::Index>(poses.size()) - 1, 2 * joints);
  for (std::size_t t = 1; t < poses.size(); ++t) {
    if (poses[t].size() != model.poseSize()) throw Error("pose of the wrong size for the model");
    const Eigen::VectorXd x = poses[t].tail(joints);
    const Eigen::VectorXd previous = poses[t - 1].tail(joints);
    features.row(static_cast<Eigen::Index>(t) - 1) << x.transpose(), (x - previous).transpose();
  }
  return features;
}

Eigen::VectorXd anglesOf(const Eigen::VectorXd& feature) { return feature.head(feature.size() / 2); }
Eigen::VectorXd velocitiesOf(const Eigen::VectorXd& feature) { return feature.tail(feature.size() / 2); }

}  // namespace pirouette::motion
