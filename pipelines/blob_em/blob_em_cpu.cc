#include "pipelines/blob_em/blob_em_cpu.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include "core/parallel.h"

namespace pirouette::blob_em {
namespace {

using Statistics = BlobFitterCpu::Statistics;
using Evaluator = BlobFitterCpu::Evaluator;

Evaluator evaluatorOf(const ColourBlob& blob) {
  const WhitenedGaussian3 shape = whiten(blob.shape);
  const WhitenedGaussian3 colour = whiten({blob.colour_mean, blob.colour_cov});
  return {blob.shape.mean, blob.colour_mean, shape.whitening, colour.whitening,
          std::log(blob.weight) - 0.5 * (shape.log_det_cov + colour.log_det_cov) - 3.0 * std::log(2.0 * std::numbers::pi)};
}

// ln π_j N(x; μ, Σ) N(c; ν, Λ).
double logTerm(const Evaluator& blob, const Eigen::Vector3d& x, const Eigen::Vector3d& c) {
  return blob.log_coef - 0.5 * ((blob.shape_whitening * (x - blob.shape_mean)).squaredNorm() +
                                (blob.colour_whitening * (c - blob.colour_mean)).squaredNorm());
}

void addVoxel(Statistics& s, double r, const Eigen::Vector3d& d, const Eigen::Vector3d& e) {
  s.count += r;
  s.shape_sum += r * d;
  s.colour_sum += r * e;
  s.shape_sq += (r * d) * d.transpose();
  s.colour_sq += (r * e) * e.transpose();
  s.cross += (r * d) * e.transpose();
}

// The M-step of one blob with enough voxels.
void update(ColourBlob& blob, const Statistics& s, double weight, const FitOptions& options) {
  const Eigen::Vector3d dx = s.shape_sum / s.count;
  const Eigen::Vector3d dc = s.colour_sum / s.count;
  blob.shape.mean += dx;
  blob.colour_mean += dc;
  const double shape_floor = options.voxel_size * options.voxel_size / 12.0;
  const double colour_floor = options.colour_floor * options.colour_floor;
  blob.shape.cov = s.shape_sq / s.count - dx * dx.transpose() + shape_floor * Eigen::Matrix3d::Identity();
  blob.colour_cov = s.colour_sq / s.count - dc * dc.transpose() + colour_floor * Eigen::Matrix3d::Identity();
  blob.cross_cov = s.cross / s.count - dx * dc.transpose();
  blob.weight = weight;
}

// Blobs below min_count keep everything but their count; the others share what the kept ones
// leave of 1 − π₀ in proportion to their counts.
void maximise(std::span<ColourBlob> blobs, std::span<const Statistics> statistics, const FitOptions& options) {
  double active = 0.0, kept_weight = 0.0;
  for (std::size_t j = 0; j < blobs.size(); ++j) {
    if (statistics[j].count >= options.min_count)
      active += statistics[j].count;
    else
      kept_weight += blobs[j].weight;
  }
  const double share = (1.0 - options.outlier_weight - kept_weight) / active;
  for (std::size_t j = 0; j < blobs.size(); ++j) {
    blobs[j].count = statistics[j].count;
    if (statistics[j].count >= options.min_count) update(blobs[j], statistics[j], share * statistics[j].count, options);
  }
}

}  // namespace

void BlobFitterCpu::allocate() {
  voxels_.resize(max_voxels_);
  initial_.resize(std::size_t{hypotheses_} * blobs_);
  positions_.resize(max_voxels_);
  colours_.resize(max_voxels_);
  weights_.resize(max_voxels_);
  workspaces_.assign(hypotheses_, Workspace{std::vector<Evaluator>(blobs_), std::vector<Statistics>(blobs_),
                                            std::vector<double>(blobs_)});
}

void BlobFitterCpu::fit(const FitOptions& options) {
  const Stopwatch watch;
  for (uint32_t i = 0; i < voxel_count_; ++i) {
    positions_[i] = {voxels_[i].position.x, voxels_[i].position.y, voxels_[i].position.z};
    colours_[i] = {voxels_[i].colour.x, voxels_[i].colour.y, voxels_[i].colour.z};
    weights_[i] = voxels_[i].position.w;
  }
  parallelFor(fitted_hypotheses_, [&](std::size_t begin, std::size_t end) {
    for (std::size_t h = begin; h < end; ++h) fitHypothesis(static_cast<uint32_t>(h), options);
  }, 1);
  timings_ = {{"blob_em", watch.seconds() * 1e3}};
}

void BlobFitterCpu::fitHypothesis(uint32_t hypothesis, const FitOptions& options) {
  std::vector<ColourBlob>& blobs = result_.hypotheses[hypothesis].blobs;
  for (uint32_t j = 0; j < blobs_; ++j) blobs[j] = unpackBlob(initial_[BLOB_EM_BLOB_INDEX(std::size_t{hypothesis}, j, blobs_)]);
  Workspace& work = workspaces_[hypothesis];
  for (uint32_t iteration = 0; iteration <= options.iterations; ++iteration) {
    std::transform(blobs.begin(), blobs.end(), work.evaluators.begin(), evaluatorOf);
    if (iteration == options.iterations) break;
    std::fill(work.statistics.begin(), work.statistics.end(), Statistics{});
    expectation(work, options, true);
    maximise(blobs, work.statistics, options);
  }
  result_.hypotheses[hypothesis].log_likelihood = expectation(work, options, false);
}

// The E-step over all voxels (log-sum-exp per voxel); with `accumulate`, adds every nonzero
// responsibility, times the voxel's weight, to the statistics. Returns L = Σ_i w_i ln p(x_i, c_i).
double BlobFitterCpu::expectation(Workspace& work, const FitOptions& options, bool accumulate) const {
  const bool outlier = options.outlier_weight > 0.0;
  const double outlier_term = outlier ? std::log(options.outlier_weight) + options.outlier_log_density
                                      : -std::numeric_limits<double>::infinity();
  double log_likelihood = 0.0;
  for (uint32_t i = 0; i < voxel_count_; ++i) {
    double top = outlier_term;
    for (uint32_t j = 0; j < blobs_; ++j) {
      work.log_terms[j] = logTerm(work.evaluators[j], positions_[i], colours_[i]);
      top = std::max(top, work.log_terms[j]);
    }
    double sum = outlier ? std::exp(outlier_term - top) : 0.0;
    for (double& term : work.log_terms) sum += (term = std::exp(term - top));  // now π N N / e^top
    log_likelihood += weights_[i] * (top + std::log(sum));
    if (!accumulate) continue;
    for (uint32_t j = 0; j < blobs_; ++j) {
      const double r = weights_[i] * work.log_terms[j] / sum;
      if (r > 0.0) {
        const Evaluator& blob = work.evaluators[j];
        addVoxel(work.statistics[j], r, positions_[i] - blob.shape_mean, colours_[i] - blob.colour_mean);
      }
    }
  }
  return log_likelihood;
}

}  // namespace pirouette::blob_em
