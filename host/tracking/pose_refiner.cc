#include "tracking/pose_refiner.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include "body/kinematics.h"
#include "body/point_fit.h"
#include "core/error.h"
#include "core/gaussian.h"

namespace pirouette::tracking {

struct PoseRefiner::Placed {
  std::vector<ColourBlob> blobs;
  std::vector<WhitenedGaussian3> space, colour;
  std::vector<double> log_weight;  // ln π_j − ½ ln|2πΣ_j| − ½ ln|2πΛ_j|
};

PoseRefiner::PoseRefiner(const body::BodyModel& subject, const vision::AppearanceModel& appearance, const Voxels& voxels,
                         RefineOptions options)
    : subject_(subject), appearance_(appearance), options_(options) {
  if (voxels.size() == 0) throw Error("pose refinement needs voxels");
  const std::size_t stride = std::max<std::size_t>(1, voxels.size() / std::max(options_.max_voxels, 1));
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(INFINITY), hi = -lo;
  for (std::size_t i = 0; i < voxels.size(); i += stride) {
    positions_.push_back(voxels.positions[i].cast<double>());
    colours_.push_back(voxels.colours[i].cast<double>());
    lo = lo.cwiseMin(positions_.back()), hi = hi.cwiseMax(positions_.back());
  }
  // As blob EM's: uniform over the hull's box grown by 10 cm, times the unit colour cube.
  log_outlier_ = std::log(options_.outlier_weight) - std::log(((hi - lo).array() + 0.2).prod());
}

PoseRefiner::Placed PoseRefiner::place(const Eigen::VectorXd& pose) const {
  Placed placed;
  placed.blobs = appearance_.place(body::forwardKinematics(subject_, pose));
  double total = 0;
  for (const ColourBlob& b : placed.blobs) total += b.weight;
  for (const ColourBlob& b : placed.blobs) {
    placed.space.push_back(whiten(b.shape));
    placed.colour.push_back(whiten({b.colour_mean, b.colour_cov}));
    placed.log_weight.push_back(std::log((1 - options_.outlier_weight) * b.weight / total) -
                                0.5 * (placed.space.back().log_det_cov + placed.colour.back().log_det_cov) -
                                3 * std::log(2 * M_PI));
  }
  return placed;
}

double PoseRefiner::expect(const Placed& placed, std::vector<Eigen::Vector3d>* means, std::vector<double>* counts) const {
  const std::size_t blobs = placed.blobs.size();
  if (means) means->assign(blobs, Eigen::Vector3d::Zero()), counts->assign(blobs, 0.0);
  std::vector<double> log_p(blobs);
  double total = 0;
  for (std::size_t i = 0; i < positions_.size(); ++i) {
    double top = log_outlier_;
    for (std::size_t j = 0; j < blobs; ++j) {
      const double dx = (placed.space[j].whitening * (positions_[i] - placed.space[j].mean)).squaredNorm();
      const double dc = (placed.colour[j].whitening * (colours_[i] - placed.colour[j].mean)).squaredNorm();
      log_p[j] = placed.log_weight[j] - 0.5 * (dx + dc);
      top = std::max(top, log_p[j]);
    }
    double sum = std::exp(log_outlier_ - top);
    for (std::size_t j = 0; j < blobs; ++j) sum += std::exp(log_p[j] - top);
    total += top + std::log(sum);
    if (!means) continue;
    for (std::size_t j = 0; j < blobs; ++j) {
      const double r = std::exp(log_p[j] - top) / sum;
      (*means)[j] += r * positions_[i];
      (*counts)[j] += r;
    }
  }
  if (means) {
    for (std::size_t j = 0; j < blobs; ++j)
      if ((*counts)[j] > 0) (*means)[j] /= (*counts)[j];
  }
  return total / static_cast<double>(positions_.size());
}

double PoseRefiner::logLikelihood(const Eigen::VectorXd& pose) const { return expect(place(pose), nullptr, nullptr); }

Eigen::VectorXd PoseRefiner::refine(Eigen::VectorXd pose) const {
  const body::PointFitter fitter(subject_, appearance_.centres());
  std::vector<Eigen::Vector3d> means;
  std::vector<double> counts;
  Placed placed = place(pose);
  double score = expect(placed, &means, &counts);
  for (int round = 0; round < options_.rounds; ++round) {
    std::vector<Eigen::Vector3d> targets;
    std::vector<Eigen::Matrix3d> weights;
    for (std::size_t j = 0; j < means.size(); ++j) {
      // A blob with no voxels has no say (its target would be where it already is).
      targets.push_back(counts[j] > 0 ? means[j] : placed.blobs[j].shape.mean);
      weights.push_back(std::sqrt(counts[j]) * placed.space[j].whitening);
    }
    const Eigen::VectorXd step = fitter.solve(pose, targets, options_.steps, weights) - pose;
    Eigen::VectorXd best = pose;
    double best_score = score;
    for (double stretch = 1; stretch <= 4; stretch *= 2) {
      const Eigen::VectorXd candidate =
          (pose + stretch * step).cwiseMax(subject_.lowerBounds()).cwiseMin(subject_.upperBounds());
      const double candidate_score = logLikelihood(candidate);
      if (candidate_score <= best_score) break;
      best = candidate, best_score = candidate_score;
    }
    if (best_score <= score + 1e-6) break;  // converged: no step gains
    pose = best;
    placed = place(pose);
    score = expect(placed, &means, &counts);
  }
  return pose;
}

}  // namespace pirouette::tracking
