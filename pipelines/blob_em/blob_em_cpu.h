#pragma once
#include <vector>

#include "pipelines/blob_em/blob_em.h"

namespace pirouette::blob_em {

// The reference: the packed inputs widened to double, every responsibility kept (no cut-off),
// the algorithm of blob_em.h as written; hypotheses are spread over the CPU threads.
class BlobFitterCpu final : public BlobFitter {
 public:
  std::span<EmVoxel> voxels() override { return voxels_; }
  std::span<EmBlob> initialBlobs() override { return initial_; }
  std::string name() const override { return "cpu"; }
  std::vector<StageTiming> timings() const override { return timings_; }

  // Σ_i r_ij of one blob's statistics, centred at its previous means (d = x − μ, e = c − ν).
  struct Statistics {
    double count = 0.0;
    Eigen::Vector3d shape_sum = Eigen::Vector3d::Zero();
    Eigen::Vector3d colour_sum = Eigen::Vector3d::Zero();
    Eigen::Matrix3d shape_sq = Eigen::Matrix3d::Zero();   // Σ r d dᵀ
    Eigen::Matrix3d colour_sq = Eigen::Matrix3d::Zero();  // Σ r e eᵀ
    Eigen::Matrix3d cross = Eigen::Matrix3d::Zero();      // Σ r d eᵀ
  };
  // A blob as the E-step reads it: whitened, ln of its weight and normalisers folded in.
  struct Evaluator {
    Eigen::Vector3d shape_mean, colour_mean;
    Eigen::Matrix3d shape_whitening, colour_whitening;
    double log_coef = 0.0;
  };

 protected:
  void allocate() override;
  void fit(const FitOptions& options) override;

 private:
  struct Workspace {
    std::vector<Evaluator> evaluators;
    std::vector<Statistics> statistics;
    std::vector<double> log_terms;  // per blob, for the voxel at hand
  };

  void fitHypothesis(uint32_t hypothesis, const FitOptions& options);
  double expectation(Workspace& work, const FitOptions& options, bool accumulate) const;

  std::vector<EmVoxel> voxels_;
  std::vector<EmBlob> initial_;
  std::vector<Eigen::Vector3d> positions_, colours_;  // voxels_ widened, once per run
  std::vector<double> weights_;
  std::vector<Workspace> workspaces_;                 // one per hypothesis
  std::vector<StageTiming> timings_;
};

}  // namespace pirouette::blob_em
