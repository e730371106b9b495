#pragma once
// Unsupervised learning of a Gaussian mixture: Figueiredo & Jain, "Unsupervised learning of
// finite mixture models", PAMI 2002 — component-wise EM with the minimum-message-length
// criterion: a component whose effective sample count falls below N/2 (N = its parameter
// count) is annihilated; from k_max down to k_min the weakest survivor is removed after each
// convergence, and the mixture of least message length is kept.
#include <cstdint>
#include <functional>
#include <vector>

#include <Eigen/Core>

namespace pirouette::motion {

enum class CovarianceModel { kFull, kDiagonal };

struct MixtureOptions {
  int max_components = 64;
  int min_components = 1;
  CovarianceModel covariance = CovarianceModel::kFull;
  // Relative change of the message length per sweep that ends EM at one k. 1e-5 stopped while a
  // spurious small component was still dying (~0.2 nats a sweep on 3200 samples) and kept it.
  double tolerance = 1e-6;
  int max_sweeps = 500;      // per number of components
  // 0: count down to min_components, as Figueiredo & Jain do. P > 0: stop counting down once P
  // component counts in a row have had a longer message than the best so far. On motion
  // capture the length rises at every step below its minimum, and the counts below it were
  // 93% of the learning time (CMU train/: best at 45 of 45 components, 2665 sweeps in all).
  int patience = 0;
  // Added to every covariance diagonal, as a fraction of the data's mean variance: keeps
  // components on near-degenerate data (duplicates, a constant dimension) invertible.
  double regularization = 1e-3;
  std::uint64_t seed = 1;
  std::function<void(int components, double message_length)> progress;
};

struct MixtureComponent {
  double weight = 0.0;
  Eigen::VectorXd mean;
  Eigen::MatrixXd cov;
};

struct Mixture {
  std::vector<MixtureComponent> components;
  double log_likelihood = 0.0;  // of the training data
  double message_length = 0.0;
  int parameters_per_component = 0;

  // log N(x; μ_m, Σ_m) for every component (n × k), rows = samples.
  Eigen::MatrixXd componentLogDensities(const Eigen::MatrixXd& data) const;
  // The component of highest posterior for each row of data.
  std::vector<int> labels(const Eigen::MatrixXd& data) const;
};

// `data`: one sample per row. Deterministic for a given seed; throws Error for empty data.
Mixture fitFigueiredoJain(const Eigen::MatrixXd& data, const MixtureOptions& options = {});

// log N(x; μ, Σ) for every row of `data`, Σ factorised once.
Eigen::VectorXd gaussianLogDensity(const Eigen::MatrixXd& data, const Eigen::VectorXd& mean, const Eigen::MatrixXd& cov);

}  // namespace pirouette::motion
