#pragma once
// The blob_em pass (paper §5.3): EM fitting of a mixture of colour blobs to coloured voxels,
// from H initial hypotheses in one batch, keeping every fit and the index of the best one.
//
// The model, per voxel (x position, c colour): p(x, c) = Σ_j π_j N(x; μ_j, Σ_j) N(c; ν_j, Λ_j)
// + π₀ u, blobs j = 1..B with space and colour independent inside a blob, plus a fixed outlier
// component for the visual hull's ghost voxels (weight π₀ and density u given; π₀ = 0 turns
// it off). The blob weights of a hypothesis sum to 1 − π₀.
//
// One iteration: the E-step's responsibilities r_ij (log-sum-exp, so 6-D densities never
// underflow), then per blob N_j = Σ_i r_ij, weighted means and covariances plus floors —
// Σ_j += (s²/12)·I, the spread of a voxel of side s over its own cube, and Λ_j += σ_c²·I — and
// π_j ∝ N_j. A blob with N_j < min_count keeps its previous parameters, weight included; the
// weights of the others share what is left of 1 − π₀ in proportion to N_j, so the mixture stays
// normalised. The last M-step also measures Σ_XC, the spatial–colour cross-covariance of each
// blob's voxels (the appearance model's split criterion, paper §5.1). After the last iteration
// one more E-step scores the returned blobs: L = Σ_i w_i ln p(x_i, c_i). Blob j of a fit is blob j of
// its hypothesis (the fixed correspondences of eq. 6).
//
// A voxel may stand for several (a summary of a finer hull, tracking/voxel_summary.h): its weight
// w_i multiplies its responsibilities in every sum and its ln p in L, so a voxel of weight k fits
// exactly as k copies of it would. N is then Σ_i w_i.
//
// Two implementations behind one interface: BlobFitterCpu (the reference, double) and
// BlobFitterVulkan (shaders/blob_em_*.comp, one command buffer per fit). Inputs are written in
// place into the pass's own buffers (persistently mapped on Vulkan); only resize() allocates.
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/colour_blob.h"
#include "core/random.h"
#include "core/timer.h"
#include "gpu/backend.h"
#include "pipelines/blob_em/blob_em_layout.h"

namespace pirouette::blob_em {

struct FitOptions {
  uint32_t iterations = 5;
  double outlier_weight = 0.0;       // π₀ in [0, 1); 0: no outlier component
  double outlier_log_density = 0.0;  // ln u, u per m³ per unit of RGB volume
  double voxel_size = 0.02;          // s (m): Σ_j gets (s²/12)·I
  double colour_floor = 0.02;        // σ_c: Λ_j gets σ_c²·I
  double min_count = 3.0;            // blobs with fewer voxels (Σ r) keep their parameters
  // Fits only the first this many of the hypotheses the pass was sized for (0: all of them), so
  // one hypothesis can go on from where a run of all of them left it (continueFrom) without
  // resizing. The initial blobs of the hypotheses left out are undefined after such a run (the
  // Vulkan pass stores the fitted blobs over them).
  uint32_t hypotheses = 0;
};

struct HypothesisFit {
  std::vector<ColourBlob> blobs;  // count = N_j of the last M-step
  double log_likelihood = 0.0;    // L of the returned blobs
  double log_likelihood_per_voxel = 0.0;  // L / N, N = Σ w_i (0 without voxels)
};

struct BlobFitResult {
  std::vector<HypothesisFit> hypotheses;
  uint32_t best = 0;  // the largest L; ties go to the lowest index
};

EmVoxel packVoxel(const Eigen::Vector3d& position, const Eigen::Vector3d& colour, double weight = 1.0);
// Whitens both covariances in double; throws Error for a weight that is not > 0 or a
// covariance that is not SPD.
EmBlob packBlob(const ColourBlob& blob);
ColourBlob unpackBlob(const EmBlob& packed);

class BlobFitter {
 public:
  virtual ~BlobFitter() = default;

  // (Re)allocates for up to `max_voxels` voxels and `hypotheses` × `blobs` blobs (1 ≤ blobs ≤
  // BLOB_EM_MAX_BLOBS). The only place the pass allocates device memory (a run() of more
  // hypotheses than the run before it re-creates the host result's entries); the voxel count
  // becomes 0.
  void resize(uint32_t max_voxels, uint32_t hypotheses, uint32_t blobs);
  uint32_t maxVoxels() const { return max_voxels_; }
  uint32_t hypothesisCount() const { return hypotheses_; }
  uint32_t blobCount() const { return blobs_; }

  // maxVoxels() slots; the first voxelCount() are fitted. Throws Error beyond the capacity.
  virtual std::span<EmVoxel> voxels() = 0;
  void setVoxelCount(uint32_t count);
  uint32_t voxelCount() const { return voxel_count_; }

  // hypothesisCount() × blobCount() initial blobs, hypothesis-major; write them through
  // initialBlob() (packBlob) before run().
  virtual std::span<EmBlob> initialBlobs() = 0;
  EmBlob& initialBlob(uint32_t hypothesis, uint32_t blob) {
    return initialBlobs()[BLOB_EM_BLOB_INDEX(std::size_t{hypothesis}, blob, blobs_)];
  }

  // Fits every hypothesis (or the first options.hypotheses): the result has one entry per
  // hypothesis fitted. Throws Error for options out of range, a voxel weight that is not a
  // finite number > 0, or a hypothesis whose weights do not sum to 1 − π₀. The result stays
  // valid until the next resize() or run().
  const BlobFitResult& run(const FitOptions& options);
  // Makes the blobs the last run() fitted for hypotheses[i] the initial blobs of hypothesis i,
  // so that a run with options.hypotheses = hypotheses.size() goes on with their EM (k
  // iterations, then this and m more, fit as k + m iterations would, up to rounding the blobs
  // to float once more). Throws Error for a hypothesis the last run did not fit, or fitted
  // blobs that cannot start EM (a starved blob's singular covariance).
  void continueFrom(std::span<const uint32_t> hypotheses);
  void continueFrom(uint32_t hypothesis) { continueFrom(std::span<const uint32_t>(&hypothesis, 1)); }

  virtual std::string name() const = 0;
  // Per-stage times of the last run(): device timestamps on Vulkan, wall clock on the CPU.
  virtual std::vector<StageTiming> timings() const = 0;

 protected:
  virtual void allocate() = 0;  // for max_voxels_, hypotheses_, blobs_
  virtual void fit(const FitOptions& options) = 0;  // fills result_

  uint32_t max_voxels_ = 0;
  uint32_t hypotheses_ = 0;
  uint32_t blobs_ = 0;
  uint32_t voxel_count_ = 0;
  uint32_t fitted_hypotheses_ = 0;  // of this run(): the first this many are fitted
  BlobFitResult result_;

 private:
  void checkInitialWeights(const FitOptions& options);
  double totalVoxelWeight();  // N = Σ w_i; throws Error for a weight that is not finite and > 0
  void pickBest();
};

std::unique_ptr<BlobFitter> createBlobFitter(const gpu::Backend& backend);

// Resizes `to` like `from` and copies its voxels and initial blobs, so two backends fit alike.
void copyInputs(BlobFitter& from, BlobFitter& to);

// A synthetic frame with a known answer: a body-sized mixture of `blobs` colour blobs (means in
// a 0.6 × 0.4 × 1.8 m box, σ 2–12 cm, colours 0.15–0.85 with σ 0.02–0.06, weights summing to
// 1), `voxels` voxels drawn from it (colours clamped to [0, 1]), and as initial hypotheses the
// truth with its means moved by Gaussian noise of σ = spread·h/(H − 1) (hypothesis 0 starts at
// the truth). Fills the fitter as sized by resize() and returns the generating mixture.
std::vector<ColourBlob> fillSyntheticProblem(BlobFitter& fitter, Rng& rng, uint32_t voxels, double spread = 0.05);

}  // namespace pirouette::blob_em
