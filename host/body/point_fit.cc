#include "body/point_fit.h"

#include <algorithm>

#include <Eigen/Cholesky>

#include "body/kinematics.h"
#include "core/error.h"

namespace pirouette::body {

PoseBounds boundsHolding(const BodyModel& model, const Eigen::VectorXd& q, std::span<const int> held) {
  PoseBounds bounds{model.lowerBounds(), model.upperBounds()};
  for (const int index : held) {
    if (index < 0 || index >= q.size() || index >= bounds.lower.size()) throw Error("point fit: a held pose entry out of range");
    bounds.lower[index] = bounds.upper[index] = q[index];
  }
  return bounds;
}

PointFitter::PointFitter(const BodyModel& model, std::vector<ModelPoint> points) : model_(model), points_(std::move(points)) {}

Eigen::VectorXd PointFitter::residual(const Eigen::VectorXd& q, const std::vector<Eigen::Vector3d>& targets,
                                      std::span<const Eigen::Matrix3d> weights) const {
  if (targets.size() != points_.size() || (!weights.empty() && weights.size() != points_.size()))
    throw Error("point fit: one target (and weight) per point");
  const auto frames = forwardKinematics(model_, q);
  Eigen::VectorXd r(3 * points_.size());
  for (std::size_t i = 0; i < points_.size(); ++i) {
    const Eigen::Vector3d d = pointPosition(frames, points_[i]) - targets[i];
    r.segment<3>(3 * i) = weights.empty() ? d : Eigen::Vector3d(weights[i] * d);
  }
  return r;
}

Eigen::VectorXd PointFitter::solve(Eigen::VectorXd q, const std::vector<Eigen::Vector3d>& targets, int max_iterations,
                                   std::span<const Eigen::Matrix3d> weights, std::span<const int> held) const {
  const PoseBounds bounds = boundsHolding(model_, q, held);
  q = bounds.clamp(q);
  Eigen::VectorXd r = residual(q, targets, weights);
  double cost = r.squaredNorm();
  double lambda = 1e-3;
  for (int it = 0; it < max_iterations; ++it) {
    Eigen::MatrixXd j = pointJacobian(model_, q, points_);
    if (!weights.empty()) {
      for (std::size_t i = 0; i < points_.size(); ++i) {
        auto rows = j.middleRows<3>(3 * static_cast<Eigen::Index>(i));
        rows = weights[i] * rows;
      }
    }
    for (const int index : held) j.col(index).setZero();  // no gradient: the step leaves it
    const Eigen::MatrixXd h = j.transpose() * j;
    const Eigen::VectorXd g = j.transpose() * r;
    bool improved = false;
    for (int attempt = 0; attempt < 12 && !improved; ++attempt) {
      Eigen::MatrixXd a = h;
      a.diagonal() += lambda * (h.diagonal().array() + 1e-6).matrix();
      const Eigen::VectorXd step = -a.ldlt().solve(g);
      const Eigen::VectorXd candidate = bounds.clamp(q + step);
      const Eigen::VectorXd r_new = residual(candidate, targets, weights);
      const double cost_new = r_new.squaredNorm();
      if (cost_new < cost) {
        const double gain = cost - cost_new;
        q = candidate;
        r = r_new;
        cost = cost_new;
        lambda = std::max(lambda / 3.0, 1e-9);
        improved = true;
        if (gain < 1e-12 + 1e-9 * cost) return q;  // converged
      } else {
        lambda *= 4.0;
      }
    }
    if (!improved) break;
  }
  return q;
}

}  // namespace pirouette::body
