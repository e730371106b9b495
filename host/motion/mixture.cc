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
// Above this share of the mixture density one component's removal is not done incrementally
// (1 − share then loses at most ~2 of the 16 digits).
constexpr double kMaxIncrementalShare = 0.99;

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
    int worse_in_a_row = 0;
    while (alive() >= options_.min_components) {
      double previous = std::numeric_limits<double>::infinity();
      for (int sweep = 0; sweep < options_.max_sweeps; ++sweep) {
        const int before = alive();
        sweepComponents();
        const double length = messageLength();
        // A sweep that annihilated a component has not converged, however little the length
        // moved: a dying component's weight can be left tiny but positive, and its term
        // N/2·log(nα/12) → −∞ then pays for many such zombies (it once chose 11 of 6).
        // Relative to max(|L|, n) because the length can pass through zero.
        const bool converged = alive() == before &&
                               std::abs(previous - length) < options_.tolerance * std::max(std::abs(previous), double(n_));
        previous = length;
        if (converged || alive() == 0) break;
      }
      if (alive() == 0) break;
      const double length = messageLength();
      if (options_.progress) options_.progress(alive(), length);
      if (length < best.message_length) {
        best = snapshot(length);
        worse_in_a_row = 0;
      } else if (options_.patience > 0 && ++worse_in_a_row >= options_.patience) {
        break;
      }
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
    const int k = initialComponents();
    // Figueiredo & Jain start every component at a sample with a tenth of the data's mean
    // variance, isotropic. The samples are drawn k-means++ style rather than uniformly:
    // CEM² only ever removes components, so a true component that gets no start of its own
    // (probability (1 − 1/K)^k_max, 2.6 % for 6 of 20) ends merged into a neighbour.
    const std::vector<Eigen::Index> seeds = spreadSamples(k);
    const Eigen::MatrixXd cov = Eigen::MatrixXd::Identity(d_, d_) * (mean_variance / 10.0 + floor_);
    for (int m = 0; m < k; ++m) components_.push_back({1.0 / k, data_.row(seeds[m]).transpose(), cov});
    log_u_.resize(n_, k);
    counts_.assign(k, static_cast<double>(n_) / k);
    for (int m = 0; m < k; ++m) log_u_.col(m) = gaussianLogDensity(data_, components_[m].mean, components_[m].cov);
    updateMixtureDensity();
  }

  // k_max, but no more components than give each ~N samples (twice the N/2 it needs to live):
  // more would only starve one another in the first sweep, where the first ones updated die
  // (in the order of the k-means++ draw, i.e. the most spread-out starts first).
  int initialComponents() const {
    const Eigen::Index affordable = std::max<Eigen::Index>(n_ / std::max(params_, 1), options_.min_components);
    return static_cast<int>(std::min<Eigen::Index>({options_.max_components, n_, affordable}));
  }

  // k rows, the first uniform, each next with probability ∝ its squared distance to
  // the nearest row already drawn (Arthur & Vassilvitskii 2007); deterministic for the seed.
  std::vector<Eigen::Index> spreadSamples(int k) const {
    std::mt19937_64 rng(options_.seed);
    std::vector<Eigen::Index> seeds = {std::uniform_int_distribution<Eigen::Index>(0, n_ - 1)(rng)};
    Eigen::VectorXd nearest = (data_.rowwise() - data_.row(seeds[0])).rowwise().squaredNorm();
    while (static_cast<int>(seeds.size()) < k) {
      Eigen::Index next;
      if (nearest.sum() > 0) {
        std::discrete_distribution<Eigen::Index> draw(nearest.data(), nearest.data() + n_);
        next = draw(rng);
      } else {  // every row duplicates a drawn one: any row not drawn yet
        next = static_cast<Eigen::Index>(seeds.size());
      }
      seeds.push_back(next);
      nearest = nearest.cwiseMin((data_.rowwise() - data_.row(next)).rowwise().squaredNorm());
    }
    return seeds;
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

  // log Σ_m α_m u_m(y_i) for every sample, as whole-array operations: Eigen's vectorised exp
  // and log made this, the hot loop of learning, 4× faster than a scalar loop per sample.
  void updateMixtureDensity() {
    std::vector<Eigen::Index> live;
    for (std::size_t m = 0; m < components_.size(); ++m) {
      if (components_[m].weight > 0) live.push_back(static_cast<Eigen::Index>(m));
    }
    Eigen::ArrayXd log_weight(static_cast<Eigen::Index>(live.size()));
    for (std::size_t j = 0; j < live.size(); ++j) log_weight[static_cast<Eigen::Index>(j)] = std::log(components_[live[j]].weight);
    log_s_.resize(n_);
    parallelFor(n_, [&](std::size_t begin, std::size_t end) {
      const auto rows = Eigen::seqN(static_cast<Eigen::Index>(begin), static_cast<Eigen::Index>(end - begin));
      const Eigen::ArrayXXd terms = log_u_(rows, live).array().rowwise() + log_weight.transpose();
      const Eigen::ArrayXd top = terms.rowwise().maxCoeff();
      log_s_(rows) = top + (terms.colwise() - top).exp().rowwise().sum().log();
    }, 512);
  }

  double logMixtureDensity(Eigen::Index i) const {
    double top = kNegInf;
    for (std::size_t m = 0; m < components_.size(); ++m) {
      if (components_[m].weight > 0) top = std::max(top, std::log(components_[m].weight) + log_u_(i, m));
    }
    double sum = 0.0;
    for (std::size_t m = 0; m < components_.size(); ++m) {
      if (components_[m].weight > 0) sum += std::exp(std::log(components_[m].weight) + log_u_(i, m) - top);
    }
    return top + std::log(sum);
  }

  // One pass of component-wise EM (CEM²): each component in turn gets its E-step, its weight
  // from the MML update max(0, n_m − N/2) / Σ_j max(0, n_j − N/2), and its M-step.
  void sweepComponents() {
    updateMixtureDensity();  // exact once per sweep; incremental in between
    for (std::size_t m = 0; m < components_.size(); ++m) {
      if (components_[m].weight <= 0) continue;
      const Eigen::ArrayXd w = (std::log(components_[m].weight) + log_u_.col(m).array() - log_s_.array()).exp();
      counts_[m] = w.sum();
      if (counts_[m] - params_ / 2.0 <= 0.0) {
        annihilate(static_cast<int>(m));
        continue;
      }
      // As in Figueiredo & Jain's own code: α_m ← (n_m − N/2)/n, then all weights renormalised.
      // Only m's count is fresh here; recomputing every α_j from the others' counts of their
      // last update (all n/k at the start) made one survivor zero every component with
      // n/k < N/2 — the one-cluster collapse on short takes.
      const double old_weight = components_[m].weight;
      const Eigen::VectorXd old_log_u = log_u_.col(m);
      double others_old = 0.0;  // Σ_{j≠m} α_j before the update
      for (std::size_t j = 0; j < components_.size(); ++j) {
        if (j != m) others_old += components_[j].weight;
      }
      const double raw = (counts_[m] - params_ / 2.0) / static_cast<double>(n_);
      for (auto& c : components_) c.weight /= raw + others_old;
      components_[m].weight = raw / (raw + others_old);
      maximise(static_cast<int>(m), w);
      replaceInMixtureDensity(static_cast<int>(m), old_weight, old_log_u, others_old);
    }
  }

  // Only component m and the common scale of the others changed: S' = (S − α_m u_m)·s + α'_m u'_m,
  // with s = (1 − α'_m)/(Σ_{j≠m} α_j) — O(n) instead of O(n·k). Where m held nearly all of S,
  // S − α_m u_m cancels catastrophically (the rest it leaves can be wrong by orders of
  // magnitude, and then another component's posterior exceeds 1 and EM diverges to NaN): those
  // samples are summed afresh.
  void replaceInMixtureDensity(int m, double old_weight, const Eigen::VectorXd& old_log_u, double others_old) {
    const double new_weight = components_[m].weight;
    const double log_scale = others_old > 0 ? std::log((1.0 - new_weight) / others_old) : kNegInf;
    const double log_old = std::log(old_weight), log_new = std::log(new_weight);
    parallelFor(n_, [&](std::size_t begin, std::size_t end) {
      const auto rows = Eigen::seqN(static_cast<Eigen::Index>(begin), static_cast<Eigen::Index>(end - begin));
      const Eigen::ArrayXd log_s = log_s_(rows).array();
      // The log of m's old share of S (≤ 0), and log(S − α_m u_m) = log S + log(1 − share).
      const Eigen::ArrayXd share = (log_old + old_log_u(rows).array() - log_s).min(0.0).exp();
      const Eigen::ArrayXd rest = log_s + (-share).log1p() + log_scale;
      const Eigen::ArrayXd added = log_new + log_u_.col(m)(rows).array();
      const Eigen::ArrayXd top = rest.max(added);
      log_s_(rows) = top + ((rest - top).exp() + (added - top).exp()).log();
      for (std::size_t i = begin; i < end; ++i) {
        if (share[static_cast<Eigen::Index>(i - begin)] > kMaxIncrementalShare) {
          log_s_[static_cast<Eigen::Index>(i)] = logMixtureDensity(static_cast<Eigen::Index>(i));
        }
      }
    }, 512);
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
