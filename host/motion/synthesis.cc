#include "motion/synthesis.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Cholesky>

#include "body/kinematics.h"
#include "core/error.h"
#include "core/sampling.h"
#include "core/random.h"

namespace pirouette::motion {
Synthesized synthesize(const MotionModel& model, const body::BodyModel& body, const SynthesisOptions& options) {
  const int joints = static_cast<int>(body.dofs().size());
  if (model.dimension() != 2 * joints) throw Error("synthesize: the motion model does not fit the body model");
  if (options.frames < 1) throw Error("synthesize: need at least one frame");
  Rng rng(options.seed);
  const Eigen::VectorXd lower = body.lowerBounds().tail(joints), upper = body.upperBounds().tail(joints);
  const int k_count = static_cast<int>(model.clusters.size());
  std::vector<Eigen::LLT<Eigen::MatrixXd>> factors;
  std::vector<double> log_norm;
  for (const Cluster& c : model.clusters) {
    factors.emplace_back(c.cov);
    const Eigen::MatrixXd l = factors.back().matrixL();
    log_norm.push_back(-l.diagonal().array().log().sum() - 0.5 * c.mean.size() * std::log(2 * M_PI));
  }
  auto logDensity = [&](int k, const Eigen::VectorXd& x) {
    const Eigen::VectorXd z = factors[k].matrixL().solve(x - model.clusters[k].mean);
    return log_norm[k] - 0.5 * z.squaredNorm();
  };
  auto sampleFrom = [&](int k) {
    Eigen::VectorXd x = model.clusters[k].mean + model.clusters[k].sqrt_cov * standardNormal(model.dimension(), rng);
    x.head(joints) = x.head(joints).cwiseMax(lower).cwiseMin(upper);
    return x;
  };

  Synthesized out;
  int state = model.vlmm.startState();
  std::vector<double> first(k_count);
  for (int k = 0; k < k_count; ++k) first[k] = std::log(model.vlmm.probability(state, k));
  int cluster = drawFromLogWeights(first, rng);
  state = model.vlmm.next(state, cluster);
  Eigen::VectorXd x = sampleFrom(cluster);
  for (int t = 0; t < options.frames; ++t) {
    out.features.push_back(x);
    out.clusters.push_back(cluster);
    // Whether to leave: the cluster's stay probability alone. Eq. 2's density term would decide
    // it too, but in 38 dimensions the current cluster's density at x dwarfs every other's, so
    // the walk would almost never leave (measured: far longer runs than the takes have). The
    // density only chooses among the clusters the automaton leads to.
    const double stay = model.clusters[cluster].stay;
    int next = cluster;
    if (k_count > 1 && rng.uniform() >= stay) {
      std::vector<double> log_weights(k_count, -INFINITY);
      for (int k = 0; k < k_count; ++k)
        if (k != cluster) log_weights[k] = logDensity(k, x) + std::log(std::max(model.vlmm.probability(state, k), 1e-300));
      next = drawFromLogWeights(log_weights, rng);
    }
    if (next == cluster) {
      // Eq. 3: local dynamics with noise from the cluster's own covariance.
      const Eigen::VectorXd noise = model.clusters[cluster].sqrt_cov * standardNormal(model.dimension(), rng);
      x.tail(joints) += options.attenuation * noise.tail(joints);
      x.head(joints) += x.tail(joints) + options.attenuation * noise.head(joints);
      x.head(joints) = x.head(joints).cwiseMax(lower).cwiseMin(upper);
    } else {
      cluster = next;
      state = model.vlmm.next(state, cluster);
      x = sampleFrom(cluster);
    }
  }
  return out;
}

std::vector<Eigen::VectorXd> posesFromFeatures(const body::BodyModel& body, const std::vector<Eigen::VectorXd>& features) {
  const int joints = static_cast<int>(body.dofs().size());
  // Stand the rest pose on the floor: the root height that puts the lowest point at z = 0.
  const auto rest = body::forwardKinematics(body, Eigen::VectorXd::Zero(body.poseSize()));
  double lowest = 0.0;
  for (const auto& frame : rest) lowest = std::min({lowest, frame.joint.z(), frame.end.z()});
  std::vector<Eigen::VectorXd> poses;
  for (const Eigen::VectorXd& x : features) {
    Eigen::VectorXd pose = Eigen::VectorXd::Zero(body.poseSize());
    pose[2] = -lowest;
    pose.tail(joints) = x.head(joints);
    poses.push_back(pose);
  }
  return poses;
}

}  // namespace pirouette::motion
