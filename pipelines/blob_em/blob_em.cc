#include "pipelines/blob_em/blob_em.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include <fmt/format.h>

#include "core/error.h"
#include "pipelines/blob_em/blob_em_cpu.h"
#include "pipelines/blob_em/blob_em_vulkan.h"

namespace pirouette::blob_em {
namespace {

// What run() refuses: beyond this the command buffer grows without bound for no benefit.
constexpr uint32_t kMaxIterations = 1000;
// How far a hypothesis's float-packed weights may sum from 1 − π₀.
constexpr double kWeightSumTolerance = 1e-4;

vec4 vec4Of(const Eigen::Vector3d& v, double w) {
  return {static_cast<float>(v.x()), static_cast<float>(v.y()), static_cast<float>(v.z()), static_cast<float>(w)};
}
vec4 diagonalOf(const Eigen::Matrix3d& m, double w) { return vec4Of(m.diagonal(), w); }
vec4 upperOf(const Eigen::Matrix3d& m) { return vec4Of(Eigen::Vector3d(m(0, 1), m(0, 2), m(1, 2)), 0.0); }
vec4 lowerOf(const Eigen::Matrix3d& m, double w) { return vec4Of(Eigen::Vector3d(m(1, 0), m(2, 0), m(2, 1)), w); }
vec4 rowOf(const Eigen::Matrix3d& m, int row) { return vec4Of(m.row(row).transpose(), 0.0); }

Eigen::Vector3d vector3Of(const vec4& v) { return {v.x, v.y, v.z}; }
Eigen::Matrix3d symmetricOf(const vec4& d, const vec4& u) {
  Eigen::Matrix3d m;
  m << d.x, u.x, u.y, u.x, d.y, u.z, u.y, u.z, d.z;
  return m;
}

void checkSpd(const Eigen::Matrix3d& cov, const char* what) {
  if (!isSymmetricPositiveDefinite(cov)) throw Error(fmt::format("blob_em: the blob's {} covariance is not SPD", what));
}

void checkOptions(const FitOptions& o) {
  if (o.iterations > kMaxIterations) throw Error(fmt::format("blob_em: {} iterations (at most {})", o.iterations, kMaxIterations));
  if (!(o.outlier_weight >= 0.0 && o.outlier_weight < 1.0)) throw Error("blob_em: the outlier weight must be in [0, 1)");
  if (!std::isfinite(o.outlier_log_density)) throw Error("blob_em: the outlier log-density must be finite");
  if (!(o.voxel_size > 0.0 && std::isfinite(o.voxel_size))) throw Error("blob_em: the voxel size must be > 0");
  if (!(o.colour_floor > 0.0 && std::isfinite(o.colour_floor))) throw Error("blob_em: the colour floor must be > 0");
  if (!(o.min_count > 0.0 && std::isfinite(o.min_count))) throw Error("blob_em: min_count must be > 0");
}

// A blob's parameters drawn around a body: see fillSyntheticProblem.
ColourBlob randomBodyBlob(Rng& rng) {
  ColourBlob blob;
  blob.shape.mean = {rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.0, 1.8)};
  blob.shape.cov = randomCovariance(rng, 0.02, 0.12);
  blob.colour_mean = {rng.uniform(0.15, 0.85), rng.uniform(0.15, 0.85), rng.uniform(0.15, 0.85)};
  blob.colour_cov = randomCovariance(rng, 0.02, 0.06);
  blob.weight = rng.uniform(0.5, 1.5);
  return blob;
}

std::size_t drawComponent(const std::vector<ColourBlob>& mixture, Rng& rng) {
  double u = rng.uniform();
  for (std::size_t j = 0; j + 1 < mixture.size(); ++j) {
    if ((u -= mixture[j].weight) < 0) return j;
  }
  return mixture.size() - 1;
}

}  // namespace

EmVoxel packVoxel(const Eigen::Vector3d& position, const Eigen::Vector3d& colour, double weight) {
  return {vec4Of(position, weight), vec4Of(colour, 0.0)};
}

EmBlob packBlob(const ColourBlob& blob) {
  if (!(blob.weight > 0.0 && std::isfinite(blob.weight))) throw Error("blob_em: a blob's weight must be > 0");
  checkSpd(blob.shape.cov, "spatial");
  checkSpd(blob.colour_cov, "colour");
  const WhitenedGaussian3 shape = whiten(blob.shape);
  const WhitenedGaussian3 colour = whiten({blob.colour_mean, blob.colour_cov});
  const double log_coef = std::log(blob.weight) - 0.5 * (shape.log_det_cov + colour.log_det_cov) - 3.0 * std::log(2.0 * std::numbers::pi);
  EmBlob packed;
  packed.mean_log_coef = vec4Of(blob.shape.mean, log_coef);
  packed.shape_whiten_diag = diagonalOf(shape.whitening, blob.weight);
  packed.shape_whiten_off = lowerOf(shape.whitening, blob.count);
  packed.colour_mean = vec4Of(blob.colour_mean, 0.0);
  packed.colour_whiten_diag = diagonalOf(colour.whitening, 0.0);
  packed.colour_whiten_off = lowerOf(colour.whitening, 0.0);
  packed.shape_cov_diag = diagonalOf(blob.shape.cov, 0.0);
  packed.shape_cov_off = upperOf(blob.shape.cov);
  packed.colour_cov_diag = diagonalOf(blob.colour_cov, 0.0);
  packed.colour_cov_off = upperOf(blob.colour_cov);
  packed.cross_x = rowOf(blob.cross_cov, 0);
  packed.cross_y = rowOf(blob.cross_cov, 1);
  packed.cross_z = rowOf(blob.cross_cov, 2);
  return packed;
}

ColourBlob unpackBlob(const EmBlob& packed) {
  ColourBlob blob;
  blob.weight = packed.shape_whiten_diag.w;
  blob.count = packed.shape_whiten_off.w;
  blob.shape.mean = vector3Of(packed.mean_log_coef);
  blob.shape.cov = symmetricOf(packed.shape_cov_diag, packed.shape_cov_off);
  blob.colour_mean = vector3Of(packed.colour_mean);
  blob.colour_cov = symmetricOf(packed.colour_cov_diag, packed.colour_cov_off);
  blob.cross_cov.row(0) = vector3Of(packed.cross_x).transpose();
  blob.cross_cov.row(1) = vector3Of(packed.cross_y).transpose();
  blob.cross_cov.row(2) = vector3Of(packed.cross_z).transpose();
  return blob;
}

void BlobFitter::resize(uint32_t max_voxels, uint32_t hypotheses, uint32_t blobs) {
  if (hypotheses == 0) throw Error("blob_em: at least one hypothesis");
  if (blobs == 0 || blobs > BLOB_EM_MAX_BLOBS) {
    throw Error(fmt::format("blob_em: {} blobs per hypothesis (1 to {})", blobs, BLOB_EM_MAX_BLOBS));
  }
  max_voxels_ = max_voxels;
  hypotheses_ = hypotheses;
  blobs_ = blobs;
  voxel_count_ = 0;
  result_.hypotheses.assign(hypotheses, HypothesisFit{std::vector<ColourBlob>(blobs), 0.0, 0.0});
  allocate();
}

void BlobFitter::setVoxelCount(uint32_t count) {
  if (count > max_voxels_) {
    throw Error(fmt::format("blob_em: {} voxels, but the pass was sized for {} (resize it)", count, max_voxels_));
  }
  voxel_count_ = count;
}

const BlobFitResult& BlobFitter::run(const FitOptions& options) {
  checkOptions(options);
  if (options.hypotheses > hypotheses_)
    throw Error(fmt::format("blob_em: fitting {} hypotheses, but the pass was sized for {}", options.hypotheses, hypotheses_));
  fitted_hypotheses_ = options.hypotheses > 0 ? options.hypotheses : hypotheses_;
  result_.hypotheses.resize(fitted_hypotheses_, HypothesisFit{std::vector<ColourBlob>(blobs_), 0.0, 0.0});
  checkInitialWeights(options);
  const double total_weight = totalVoxelWeight();
  fit(options);
  for (HypothesisFit& fit : result_.hypotheses) {
    fit.log_likelihood_per_voxel = voxel_count_ > 0 ? fit.log_likelihood / total_weight : 0.0;
  }
  pickBest();
  return result_;
}

double BlobFitter::totalVoxelWeight() {
  double total = 0.0;
  const std::span<const EmVoxel> voxels = this->voxels().first(voxel_count_);
  for (std::size_t i = 0; i < voxels.size(); ++i) {
    const float weight = voxels[i].position.w;
    if (!(weight > 0.0f && std::isfinite(weight))) throw Error(fmt::format("blob_em: voxel {} has weight {} (must be > 0)", i, weight));
    total += weight;
  }
  return total;
}

void BlobFitter::checkInitialWeights(const FitOptions& options) {
  const std::span<EmBlob> initial = initialBlobs();
  for (uint32_t h = 0; h < fitted_hypotheses_; ++h) {
    double sum = 0.0;
    for (uint32_t j = 0; j < blobs_; ++j) sum += initial[BLOB_EM_BLOB_INDEX(std::size_t{h}, j, blobs_)].shape_whiten_diag.w;
    if (!(std::abs(sum - (1.0 - options.outlier_weight)) <= kWeightSumTolerance)) {
      throw Error(fmt::format("blob_em: the blob weights of hypothesis {} sum to {:.6g}, not 1 − π₀ = {:.6g}", h, sum,
                              1.0 - options.outlier_weight));
    }
  }
}

void BlobFitter::pickBest() {
  result_.best = 0;
  for (uint32_t h = 1; h < fitted_hypotheses_; ++h) {
    if (result_.hypotheses[h].log_likelihood > result_.hypotheses[result_.best].log_likelihood) result_.best = h;
  }
}

void BlobFitter::continueFrom(std::span<const uint32_t> hypotheses) {
  if (hypotheses.size() > hypotheses_) throw Error(fmt::format("blob_em: {} hypotheses to continue, sized for {}", hypotheses.size(), hypotheses_));
  // Packed first (from the host's copy of the results), stored after: a blob that cannot be
  // packed leaves the initial blobs as they were.
  std::vector<EmBlob> packed;
  for (const uint32_t h : hypotheses) {
    if (h >= result_.hypotheses.size()) throw Error(fmt::format("blob_em: hypothesis {} was not fitted by the last run", h));
    for (const ColourBlob& blob : result_.hypotheses[h].blobs) packed.push_back(packBlob(blob));
  }
  std::copy(packed.begin(), packed.end(), initialBlobs().begin());
}

std::unique_ptr<BlobFitter> createBlobFitter(const gpu::Backend& backend) {
  if (backend.isVulkan()) return std::make_unique<BlobFitterVulkan>(backend.context());
  return std::make_unique<BlobFitterCpu>();
}

void copyInputs(BlobFitter& from, BlobFitter& to) {
  to.resize(from.maxVoxels(), from.hypothesisCount(), from.blobCount());
  to.setVoxelCount(from.voxelCount());
  std::copy_n(from.voxels().begin(), from.voxelCount(), to.voxels().begin());
  std::copy(from.initialBlobs().begin(), from.initialBlobs().end(), to.initialBlobs().begin());
}

std::vector<ColourBlob> fillSyntheticProblem(BlobFitter& fitter, Rng& rng, uint32_t voxels, double spread) {
  std::vector<ColourBlob> truth(fitter.blobCount());
  double total = 0.0;
  for (ColourBlob& blob : truth) total += (blob = randomBodyBlob(rng)).weight;
  for (ColourBlob& blob : truth) blob.weight /= total;

  fitter.setVoxelCount(voxels);
  for (EmVoxel& voxel : fitter.voxels().first(voxels)) {
    const ColourBlob& blob = truth[drawComponent(truth, rng)];
    const Eigen::Vector3d colour = sample({blob.colour_mean, blob.colour_cov}, rng).cwiseMax(0.0).cwiseMin(1.0);
    voxel = packVoxel(sample(blob.shape, rng), colour);
  }
  const uint32_t hypotheses = fitter.hypothesisCount();
  for (uint32_t h = 0; h < hypotheses; ++h) {
    const double noise = hypotheses > 1 ? spread * h / (hypotheses - 1) : 0.0;
    for (uint32_t j = 0; j < truth.size(); ++j) {
      ColourBlob start = truth[j];
      start.shape.mean += Eigen::Vector3d(rng.normal(), rng.normal(), rng.normal()) * noise;
      fitter.initialBlob(h, j) = packBlob(start);
    }
  }
  return truth;
}

}  // namespace pirouette::blob_em
