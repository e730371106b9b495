#include "motion/mixture.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <numeric>
#include <random>

#include <Eigen/Cholesky>
#include <fmt/format.h>

#include "core/error.h"
#include "core/parallel.h"

namespace pirouette::motion {
namespace {

constexpr double kNegInf = -std::numeric_limits<double>::infinity();

int parameterCount(int d, CovarianceModel model) {
  return model == CovarianceModel::kFull ? d + d * (d + 1) / 2 : 2 * d;
}

class FigueiredoJain {
 public:
  FigueiredoJain(const Eigen::MatrixXd& data, const MixtureOptions& options)
      : data_(data), options_(options), n_(data.rows()), d_(data.cols()),
        params_(parameterCount(static_cast<int>(d_), options.covariance)) {
    const Eigen::RowVectorXd mean = data_.colwise().mean();
    const double mean_variance = (data_.rowwise() - mean).array().square().sum() / (n_ * d_);
    floor_ = options_.regularization * std::max(mean_variance, 1e-300);
    initialise(mean_variance);
  }

  Mixture run() {
    Mixture best;
    best.message_length = std::numeric_limits<double>::infinity();
    while (alive() >= options_.min_components) {
      double previous = std::numeric_limits<double>::infinity();
      for (int sweep = 0; sweep < options_.max_sweeps; ++sweep) {
        sweepComponents();
        const double length = messageLength();
        const bool converged = std::abs(previous - length) < options_.tolerance * std::abs(previous);
        previous = length;
        if (converged) break;
      }
      if (alive() == 0) break;
      const double length = messageLength();
      if (options_.progress) options_.progress(alive(), length);
      if (length < best.message_length) best = snapshot(length);
      if (alive() <= options_.min_components) break;
      annihilate(weakest());
    }
    // Too few samples for even one component's N/2 (e.g. fewer samples than dimensions with
    // full covariances): the answer is the single Gaussian of the data.
    if (best.components.empty()) best = singleGaussian();
    return best;
  }

 private:
  void initialise(double mean_variance) {
    const int k = static_cast<int>(std::min<Eigen::Index>(options_.max_components, n_));
    std::vector<Eigen::Index> order(n_);
    std::iota(order.begin(), order.end(), 0);
    std::mt19937_64 rng(options_.seed);
    std::shuffle(order.begin(), order.end(), rng);
    // Figueiredo & Jain start every component at a random sample with a tenth of the data's
    // mean variance, isotropic.
    const Eigen::MatrixXd cov = Eigen::MatrixXd::Identity(d_, d_) * (mean_variance / 10.0 + floor_);
    for (int m = 0; m < k; ++m) components_.push_back({1.0 / k, data_.row(order[m]).transpose(), cov});
    log_u_.resize(n_, k);
    counts_.assign(k, static_cast<double>(n_) / k);
    for (int m = 0; m < k; ++m) log_u_.col(m) = gaussianLogDensity(data_, components_[m].mean, components_[m].cov);
    updateMixtureDensity();
  }

  Mixture singleGaussian() {
    components_.assign(1, {1.0, Eigen::VectorXd(), Eigen::MatrixXd()});
    log_u_.resize(n_, 1);
    maximise(0, Eigen::ArrayXd::Ones(n_));
    updateMixtureDensity();
    return snapshot(messageLength());
  }

  int alive() const {
    return static_cast<int>(std::count_if(components_.begin(), components_.end(), [](const auto& c) { return c.weight > 0; }));
  }

  // log Σ_m α_m u_m(y_i) for every sample.
  void updateMixtureDensity() {
    log_s_.resize(n_);
    parallelFor(n_, [&](std::size_t begin, std::size_t end) {
      for (std::size_t i = begin; i < end; ++i) {
        double top = kNegInf;
        for (std::size_t m = 0; m < components_.size(); ++m) {
          if (components_[m].weight > 0) top = std::max(top, std::log(components_[m].weight) + log_u_(i, m));
        }
        double sum = 0.0;
        for (std::size_t m = 0; m < components_.size(); ++m) {
          if (components_[m].weight > 0) sum += std::exp(std::log(components_[m].weight) + log_u_(i, m) - top);
        }
        log_s_[i] = top + std::log(sum);
      }
    });
  }

  // One pass of component-wise EM (CEM²): each component in turn gets its E-step, its weight
  // from the MML update max(0, n_m − N/2) / Σ_j max(0, n_j − N/2), and its M-step.
  void sweepComponents() {
    updateMixtureDensity();  // exact once per sweep; incremental in between
    for (std::size_t m = 0; m < components_.size(); ++m) {
      if (components_[m].weight <= 0) continue;
      const Eigen::ArrayXd w = (std::log(components_[m].weight) + log_u_.col(m).array() - log_s_.array()).exp();
      counts_[m] = w.sum();
      double total = 0.0;
      for (std::size_t j = 0; j < components_.size(); ++j) {
        if (components_[j].weight > 0) total += std::max(0.0, counts_[j] - params_ / 2.0);
      }
      if (counts_[m] - params_ / 2.0 <= 0.0 || total <= 0.0) {
        annihilate(static_cast<int>(m));
        continue;
      }
      const double old_weight = components_[m].weight;
      const Eigen::VectorXd old_log_u = log_u_.col(m);
      double others_old = 0.0;  // Σ_{j≠m} α_j before the update
      for (std::size_t j = 0; j < components_.size(); ++j) {
        if (j != m && components_[j].weight > 0) others_old += components_[j].weight;
        if (components_[j].weight > 0) components_[j].weight = std::max(0.0, counts_[j] - params_ / 2.0) / total;
      }
      maximise(static_cast<int>(m), w);
      replaceInMixtureDensity(static_cast<int>(m), old_weight, old_log_u, others_old);
    }
  }

  // Only component m and the common scale of the others changed: S' = (S − α_m u_m)·s + α'_m u'_m,
  // with s = (1 − α'_m)/(Σ_{j≠m} α_j) — O(n) instead of O(n·k).
  void replaceInMixtureDensity(int m, double old_weight, const Eigen::VectorXd& old_log_u, double others_old) {
    const double new_weight = components_[m].weight;
    const double log_scale = others_old > 0 ? std::log((1.0 - new_weight) / others_old) : kNegInf;
    const double log_old = std::log(old_weight), log_new = std::log(new_weight);
    parallelFor(n_, [&](std::size_t begin, std::size_t end) {
      for (std::size_t i = begin; i < end; ++i) {
        const double removed = log_old + old_log_u[i] - log_s_[i];  // log of m's old share, ≤ 0
        const double share = std::exp(std::min(removed, 0.0));
        // log(S − α_m u_m) = log S + log(1 − share); when m held (nearly) all of S the rest is ~0.
        const double rest = share < 1.0 ? log_s_[i] + std::log1p(-share) + log_scale : kNegInf;
        const double added = log_new + log_u_(i, m);
        const double top = std::max(rest, added);
        log_s_[i] = top + std::log(std::exp(rest - top) + std::exp(added - top));
      }
    });
  }

  void maximise(int m, const Eigen::ArrayXd& w) {
    MixtureComponent& c = components_[m];
    const double sum = w.sum();
    c.mean = (data_.transpose() * w.matrix()) / sum;
    const Eigen::MatrixXd centred = data_.rowwise() - c.mean.transpose();
    if (options_.covariance == CovarianceModel::kFull) {
      c.cov = (centred.transpose() * (centred.array().colwise() * w).matrix()) / sum;
    } else {
      c.cov = ((centred.array().square().colwise() * w).colwise().sum() / sum).matrix().asDiagonal();
    }
    c.cov.diagonal().array() += floor_;
    log_u_.col(m) = gaussianLogDensity(data_, c.mean, c.cov);
  }

  void annihilate(int m) {
    components_[m].weight = 0.0;
    double total = 0.0;
    for (const auto& c : components_) total += c.weight;
    if (total > 0) {
      for (auto& c : components_) c.weight /= total;
      updateMixtureDensity();
    }
  }

  int weakest() const {
    int weakest = -1;
    for (std::size_t m = 0; m < components_.size(); ++m) {
      if (components_[m].weight > 0 && (weakest < 0 || components_[m].weight < components_[weakest].weight)) {
        weakest = static_cast<int>(m);
      }
    }
    return weakest;
  }

  double logLikelihood() const { return log_s_.sum(); }

  // Figueiredo & Jain eq. 15: N/2 Σ log(n α_m / 12) + k/2 log(n/12) + k(N+1)/2 − log L.
  double messageLength() const {
    const double k = alive();
    double sum = 0.0;
    for (const auto& c : components_) {
      if (c.weight > 0) sum += std::log(n_ * c.weight / 12.0);
    }
    return params_ / 2.0 * sum + k / 2.0 * std::log(n_ / 12.0) + k * (params_ + 1) / 2.0 - logLikelihood();
  }

  Mixture snapshot(double length) const {
    Mixture mixture;
    for (const auto& c : components_) {
      if (c.weight > 0) mixture.components.push_back(c);
    }
    mixture.log_likelihood = logLikelihood();
    mixture.message_length = length;
    mixture.parameters_per_component = params_;
    return mixture;
  }

  const Eigen::MatrixXd& data_;
  const MixtureOptions& options_;
  const Eigen::Index n_, d_;
  const int params_;
  double floor_ = 0.0;
  std::vector<MixtureComponent> components_;
  std::vector<double> counts_;
  Eigen::MatrixXd log_u_;  // n × k: log u_m(y_i)
  Eigen::VectorXd log_s_;  // n: log Σ α_m u_m(y_i)
};

}  // namespace

Eigen::VectorXd gaussianLogDensity(const Eigen::MatrixXd& data, const Eigen::VectorXd& mean, const Eigen::MatrixXd& cov) {
  Eigen::LLT<Eigen::MatrixXd> llt(cov);
  if (llt.info() != Eigen::Success) throw Error("mixture: a covariance is not positive definite");
  const Eigen::MatrixXd l = llt.matrixL();
  const double log_det = 2.0 * l.diagonal().array().log().sum();
  const double constant = -0.5 * (static_cast<double>(mean.size()) * std::log(2.0 * std::numbers::pi) + log_det);
  Eigen::VectorXd out(data.rows());
  parallelFor(data.rows(), [&](std::size_t begin, std::size_t end) {
    const auto rows = static_cast<Eigen::Index>(end - begin);
    const Eigen::MatrixXd centred =
        (data.middleRows(static_cast<Eigen::Index>(begin), rows).rowwise() - mean.transpose()).transpose();
    const Eigen::MatrixXd z = l.triangularView<Eigen::Lower>().solve(centred);
    out.segment(static_cast<Eigen::Index>(begin), rows) = constant - 0.5 * z.colwise().squaredNorm().transpose().array();
  }, 256);
  return out;
}

Eigen::MatrixXd Mixture::componentLogDensities(const Eigen::MatrixXd& data) const {
  Eigen::MatrixXd out(data.rows(), static_cast<Eigen::Index>(components.size()));
  for (std::size_t m = 0; m < components.size(); ++m) {
    out.col(static_cast<Eigen::Index>(m)) = gaussianLogDensity(data, components[m].mean, components[m].cov);
  }
  return out;
}

std::vector<int> Mixture::labels(const Eigen::MatrixXd& data) const {
  const Eigen::MatrixXd log_u = componentLogDensities(data);
  std::vector<int> labels(data.rows());
  for (Eigen::Index i = 0; i < data.rows(); ++i) {
    Eigen::Index best = 0;
    double best_value = kNegInf;
    for (std::size_t m = 0; m < components.size(); ++m) {
      const double v = std::log(components[m].weight) + log_u(i, static_cast<Eigen::Index>(m));
      if (v > best_value) {
        best_value = v;
        best = static_cast<Eigen::Index>(m);
      }
    }
    labels[i] = static_cast<int>(best);
  }
  return labels;
}

Mixture fitFigueiredoJain(const Eigen::MatrixXd& data, const MixtureOptions& options) {
  if (data.rows() == 0 || data.cols() == 0) throw Error("mixture learning: no data");
  if (!data.allFinite()) throw Error("mixture learning: the data has NaN or infinite values");
  if (options.min_components < 1 || options.max_components < options.min_components) {
    throw Error(fmt::format("mixture learning: need 1 ≤ k_min ≤ k_max (got {} and {})", options.min_components,
                            options.max_components));
  }
  return FigueiredoJain(data, options).run();
}

}  // namespace pirouette::motion
