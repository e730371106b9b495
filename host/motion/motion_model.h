#pragma once
// The behaviour model of paper §3: Gaussian clusters of the feature space (x, ẋ) learned with
// Figueiredo–Jain, and a VLMM over the cluster labels, in one versioned text file.
//
// Repeated labels: a take stays in one cluster for many frames. The VLMM is learned on the
// label sequence with runs collapsed (so its memory of N symbols spans N cluster changes, not
// N frames), and each cluster keeps its own probability of staying one more frame (the ML
// geometric duration). Per frame: P(stay) = stay_k; P(k' ≠ k) = (1 − stay_k)·γ(q,k')/(1 − γ(q,k)).
#include <filesystem>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"
#include "motion/mixture.h"
#include "motion/vlmm.h"

namespace pirouette::motion {

struct Cluster {
  double weight = 0.0;
  double stay = 0.0;         // probability of staying one more frame
  Eigen::VectorXd mean;      // in the full feature space
  Eigen::MatrixXd cov;
  Eigen::MatrixXd sqrt_cov;  // √Σ = V√D Vᵀ (paper eq. 3)
};

struct MotionModel {
  std::vector<std::string> dof_names;  // the x half of the feature vector; ẋ follows in the same order
  std::vector<Cluster> clusters;
  Vlmm vlmm;
  Vlmm markov;  // first-order chain on the same labels: the baseline for held-out log-loss
  double vlmm_backoff = 0.0, markov_backoff = 0.0;  // the β each was learned with (provenance)
  std::vector<std::pair<std::string, std::string>> provenance;

  int dimension() const { return 2 * static_cast<int>(dof_names.size()); }
  // The cluster of highest posterior for each feature row.
  std::vector<int> labels(const Eigen::MatrixXd& features) const;
  // Average −log₂ P per frame of a take's labels under the VLMM (or the Markov baseline).
  double logLoss(const std::vector<int>& labels, bool use_markov = false) const;
  // Total −log₂ P of the take's cluster changes alone (the part where the two automata differ;
  // the stays cost the same under both), and how many changes there are.
  std::pair<double, int> changeBits(const std::vector<int>& labels, bool use_markov = false) const;
};

enum class CovarianceChoice { kFull, kDiagonal, kPca };

struct LearnOptions {
  int max_clusters = 64;
  // Figueiredo–Jain stops counting clusters down this many counts past the best (MixtureOptions::patience; 0: down to 1).
  int patience = 10;
  CovarianceChoice covariance = CovarianceChoice::kPca;
  int pca_dims = 12;  // kPca: full covariance in this many principal components + isotropic rest
  VlmmOptions vlmm;
  // The back-off β of the VLMM and of the Markov baseline, each chosen separately by
  // cross-validation over the takes (per-change log-loss of held-out folds) from these values;
  // empty: vlmm.backoff for both. A fixed β favours one memory length: long contexts are seen
  // rarely and need more shrinkage than first-order ones (β = 8 hid the VLMM's gain on CMU).
  std::vector<double> backoff_grid = {2, 4, 8, 16, 32, 64};
  std::uint64_t seed = 1;
  std::function<void(int clusters, double message_length)> progress;
};

// `takes`: one feature matrix per take (rows = frames, features.h).
MotionModel learnMotionModel(const body::BodyModel& body, const std::vector<Eigen::MatrixXd>& takes,
                             const LearnOptions& options);

void saveMotionModel(const MotionModel& model, const std::filesystem::path& path);
// Throws Error "path:line: what is wrong" on malformed files.
MotionModel loadMotionModel(const std::filesystem::path& path);
MotionModel parseMotionModel(std::string_view text, const std::string& source_name);

// A label sequence with consecutive repeats removed.
std::vector<int> collapseRuns(const std::vector<int>& labels);

// −log₂ of a run-collapsed sequence's changes, each given the automaton's state and that it is a
// change: Σ_t −log₂ γ(q, c_t)/(1 − γ(q, c_{t−1})), over t ≥ 1.
double changeBits(const Vlmm& automaton, const std::vector<int>& collapsed);

}  // namespace pirouette::motion
