#include "core/gaussian.h"

#include <algorithm>
#include <cmath>
#include <vector>
#include <numbers>

#include <Eigen/Cholesky>
#include <Eigen/Geometry>

#include "core/error.h"

namespace pirouette {
namespace {

constexpr int kDim = 3;

Eigen::LLT<Eigen::Matrix3d> choleskyOrThrow(const Eigen::Matrix3d& cov) {
  if (!isSymmetricPositiveDefinite(cov)) throw Error("covariance is not symmetric positive definite");
  return Eigen::LLT<Eigen::Matrix3d>(cov);
}

}  // namespace

bool isSymmetricPositiveDefinite(const Eigen::Matrix3d& cov) {
  if (!cov.allFinite()) return false;
  if (!cov.isApprox(cov.transpose(), 1e-9)) return false;
  Eigen::LLT<Eigen::Matrix3d> llt(cov);
  return llt.info() == Eigen::Success && (llt.matrixL().toDenseMatrix().diagonal().array() > 0).all();
}

double logDeterminant(const Eigen::Matrix3d& spd) {
  const auto llt = choleskyOrThrow(spd);
  return 2.0 * llt.matrixLLT().diagonal().array().log().sum();
}

WhitenedGaussian3 whiten(const Gaussian3& g) {
  const auto llt = choleskyOrThrow(g.cov);
  const Eigen::Matrix3d l = llt.matrixL();
  return {g.mean, l.triangularView<Eigen::Lower>().solve(Eigen::Matrix3d::Identity()),
          2.0 * l.diagonal().array().log().sum()};
}

double klDivergence(const Gaussian3& f, const WhitenedGaussian3& g) {
  const Eigen::Matrix3d l_f = choleskyOrThrow(f.cov).matrixL();
  const double log_det_f = 2.0 * l_f.diagonal().array().log().sum();
  const double trace = (g.whitening * l_f).squaredNorm();
  const double mahalanobis = (g.whitening * (g.mean - f.mean)).squaredNorm();
  return 0.5 * (g.log_det_cov - log_det_f - kDim + trace + mahalanobis);
}

double klDivergence(const Gaussian3& f, const Gaussian3& g) { return klDivergence(f, whiten(g)); }

double matchedMixtureKl(std::span<const Blob> model, std::span<const Blob> observed) {
  if (model.size() != observed.size()) throw Error("matched mixtures must have as many blobs");
  double total = 0.0;
  for (std::size_t i = 0; i < model.size(); ++i) {
    const double alpha = model[i].weight;
    if (alpha == 0.0) continue;
    total += alpha * (klDivergence(model[i].shape, observed[i].shape) +
                      std::log(alpha / observed[i].weight));
  }
  return total;
}

double logDensity(const Gaussian3& g, const Eigen::Vector3d& x) {
  const WhitenedGaussian3 w = whiten(g);
  const double mahalanobis = (w.whitening * (x - g.mean)).squaredNorm();
  return -0.5 * (kDim * std::log(2.0 * std::numbers::pi) + w.log_det_cov + mahalanobis);
}

double logDensity(std::span<const Blob> mixture, const Eigen::Vector3d& x) {
  // log Σ w_i N_i(x), by log-sum-exp.
  double max_term = -INFINITY;
  std::vector<double> terms;
  terms.reserve(mixture.size());
  for (const Blob& b : mixture) {
    terms.push_back(std::log(b.weight) + logDensity(b.shape, x));
    max_term = std::max(max_term, terms.back());
  }
  double sum = 0.0;
  for (double t : terms) sum += std::exp(t - max_term);
  return max_term + std::log(sum);
}

Eigen::Vector3d sample(const Gaussian3& g, Rng& rng) {
  const Eigen::Matrix3d l = choleskyOrThrow(g.cov).matrixL();
  const Eigen::Vector3d z(rng.normal(), rng.normal(), rng.normal());
  return g.mean + l * z;
}

Eigen::Matrix3d randomCovariance(Rng& rng, double min_sd, double max_sd) {
  // A normalised 4-D Gaussian vector is a uniformly random unit quaternion.
  Eigen::Quaterniond q(rng.normal(), rng.normal(), rng.normal(), rng.normal());
  q.normalize();
  const Eigen::Matrix3d r = q.toRotationMatrix();
  Eigen::Vector3d variances;
  for (int i = 0; i < kDim; ++i) variances[i] = std::pow(rng.uniform(min_sd, max_sd), 2);
  Eigen::Matrix3d cov = r * variances.asDiagonal() * r.transpose();
  return 0.5 * (cov + cov.transpose());
}

}  // namespace pirouette
