#include "tracking/pose_refiner.h"

#include <algorithm>
#include <cmath>
#include <optional>

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include "body/kinematics.h"
#include "body/point_fit.h"
#include "core/error.h"
#include "core/gaussian.h"
#include "core/parallel.h"

namespace pirouette::tracking {

namespace {
constexpr double kLogNegligible = -30.0;
// Voxels per block of the E-step (PoseRefiner::expect): the blocks are shared among the threads.
constexpr std::size_t kExpectBlock = 512;
// Silhouette voxels per block of PoseRefiner::meetRays (each has a ray from every camera).
constexpr std::size_t kRayBlock = 128;
}  // namespace

struct PoseRefiner::Placed {
  std::vector<Blob> blobs;
  std::vector<WhitenedGaussian3> space;
  std::vector<double> log_weight;  // −½ ln|2πΣ_j(q)| (the weight's and the colour's shares are in colour_terms_)
  // With ghosts: camera c's centre whitened by blob j, W_j (C_c − μ_j), at j · cameras + c.
  std::vector<Eigen::Vector3d> whitened_cameras;
};

namespace {
// The spine: the segments from the one named "head" up to the root, head first; none without a head.
std::vector<int> spineSegments(const body::BodyModel& body) {
  std::vector<int> spine;
  for (int segment = body.findSegment("head"); segment >= 0; segment = body.segments()[segment].parent) spine.push_back(segment);
  return spine;
}
}  // namespace

std::vector<int> leanEntries(const body::BodyModel& body) {
  std::vector<int> entries = {body.poseIndex("root.pitch"), body.poseIndex("root.roll")};
  for (const int segment : spineSegments(body)) {
    for (const int dof : body.segments()[segment].dofs) entries.push_back(body::kRootDofs + dof);
  }
  return entries;
}

std::vector<Limb> limbs(const body::BodyModel& body, const vision::AppearanceModel& appearance) {
  const auto& segments = body.segments();
  std::vector<bool> spine(segments.size(), false);
  for (const int segment : spineSegments(body)) spine[segment] = true;
  // Each segment's limb: the one its first ancestor off the spine (or itself) starts; -1 on the spine.
  std::vector<int> limb_of(segments.size(), -1);
  std::vector<Limb> out;
  for (std::size_t s = 0; s < segments.size(); ++s) {  // parents come before their children
    if (spine[s]) continue;
    const int parent = segments[s].parent;
    if (parent < 0) continue;  // the root off the spine: the body has no head, so no limbs
    if (spine[parent]) {
      limb_of[s] = static_cast<int>(out.size());
      out.emplace_back();
    } else {
      limb_of[s] = limb_of[parent];
    }
    if (limb_of[s] < 0) continue;
    for (const int dof : segments[s].dofs) out[limb_of[s]].entries.push_back(body::kRootDofs + dof);
  }
  for (std::size_t j = 0; j < appearance.size(); ++j) {
    if (const int limb = limb_of[appearance.blobs()[j].segment]; limb >= 0) out[limb].blobs.push_back(static_cast<int>(j));
  }
  return out;
}

PoseRefiner::PoseRefiner(const body::BodyModel& subject, const vision::AppearanceModel& appearance, const Voxels& voxels,
                         RefineOptions options)
    : subject_(subject), appearance_(appearance), options_(options) {
  if (voxels.size() == 0) throw Error("pose refinement needs voxels");
  if (options_.ghost_sigma > 0 || options_.silhouette_weight > 0)
    for (const Eigen::Vector3f& c : voxels.camera_centres) cameras_.push_back(c.cast<double>());
  if (!appearance_.learned()) held_ = leanEntries(subject_);
  limbs_ = limbs(subject_, appearance_);
  const std::size_t stride = std::max<std::size_t>(1, voxels.size() / std::max(options_.max_voxels, 1));
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(INFINITY), hi = -lo;
  for (std::size_t i = 0; i < voxels.size(); i += stride) {
    positions_.push_back(voxels.positions[i].cast<double>());
    colours_.push_back(voxels.colours[i].cast<double>());
    lo = lo.cwiseMin(positions_.back()), hi = hi.cwiseMax(positions_.back());
  }
  silhouettes_ = options_.silhouette_weight > 0 && !cameras_.empty();
  limb_stride_ = std::max<std::size_t>(1, positions_.size() / std::max(options_.limb_voxels, 1));
  // As blob EM's: uniform over the hull's box grown by 10 cm, times the unit colour cube.
  log_outlier_ = std::log(options_.outlier_weight) - std::log(((hi - lo).array() + 0.2).prod());
  // The weights and colour Gaussians do not move with the pose, so their share of every voxel's
  // log density is worked out once here rather than in every E-step (measured: the refinement
  // ~15 % faster).
  const std::size_t blobs = appearance_.size();
  double total = 0;
  for (const vision::AppearanceBlob& blob : appearance_.blobs()) total += blob.weight;
  colour_terms_.resize(positions_.size() * blobs);
  for (std::size_t j = 0; j < blobs; ++j) {
    const vision::AppearanceBlob& blob = appearance_.blobs()[j];
    const WhitenedGaussian3 colour = whiten({blob.colour_mean, blob.colour_cov});
    const double log_weight = std::log((1 - options_.outlier_weight) * blob.weight / total) - 0.5 * colour.log_det_cov - 1.5 * std::log(2 * M_PI);
    for (std::size_t i = 0; i < colours_.size(); ++i)
      colour_terms_[i * blobs + j] = log_weight - 0.5 * (colour.whitening * (colours_[i] - colour.mean)).squaredNorm();
  }
}

PoseRefiner::Placed PoseRefiner::place(const Eigen::VectorXd& pose) const {
  Placed placed;
  placed.blobs.resize(appearance_.size());
  appearance_.placeShapes(body::forwardKinematics(subject_, pose), placed.blobs);
  for (const Blob& b : placed.blobs) {
    placed.space.push_back(whiten(b.shape));
    placed.log_weight.push_back(-0.5 * placed.space.back().log_det_cov - 1.5 * std::log(2 * M_PI));
    for (const Eigen::Vector3d& c : cameras_) placed.whitened_cameras.push_back(placed.space.back().whitening * (c - b.shape.mean));
  }
  return placed;
}

// Whitened by blob j, the ray from camera c through the voxel is a + t d with a = W_j (C_c − μ_j)
// and d = W_j (x − C_c) = u_j − a, u_j = W_j (x − μ_j) (t = 0 at the camera, 1 at the voxel); its
// nearest approach to μ_j is |a|² − (a·d)² / |d|² at t = −a·d / |d|² (behind the voxel or in front
// of it: either hides the background).
namespace {
struct RayApproach {
  double distance2;  // squared, whitened
  double at;         // t
};
RayApproach approach(const Eigen::Vector3d& a, const Eigen::Vector3d& u) {
  const Eigen::Vector3d d = u - a;
  const double along = a.dot(d), length2 = d.squaredNorm();
  return {a.squaredNorm() - along * along / length2, -along / length2};
}
}  // namespace

bool PoseRefiner::isGhost(const Placed& placed, const std::vector<Eigen::Vector3d>& whitened) const {
  const double shell = options_.ghost_sigma * options_.ghost_sigma;
  const std::size_t cameras = cameras_.size();
  for (std::size_t c = 0; c < cameras; ++c) {
    bool seen = false;
    for (std::size_t j = 0; j < whitened.size() && !seen; ++j)
      seen = approach(placed.whitened_cameras[j * cameras + c], whitened[j]).distance2 <= shell;
    if (!seen) return false;  // outside the pose's silhouette in camera c: a voxel the pose cannot explain
  }
  return true;
}

double PoseRefiner::logTerm(const Placed& placed, std::size_t i, std::size_t j) const {
  const double dx = (placed.space[j].whitening * (positions_[i] - placed.space[j].mean)).squaredNorm();
  return placed.log_weight[j] + colour_terms_[i * placed.blobs.size() + j] - 0.5 * dx;
}

// One block's share of the E-step: its voxels' log densities summed, and with `with_means` their
// responsibilities' sums r_ij x_i and r_ij per blob.
void PoseRefiner::expectBlock(const Placed& placed, std::size_t begin, std::size_t end, bool with_means, Sums& sums) const {
  const std::size_t blobs = placed.blobs.size();
  if (with_means) sums.means.assign(blobs, Eigen::Vector3d::Zero()), sums.counts.assign(blobs, 0.0);
  const bool ghosts = options_.ghost_sigma > 0 && !cameras_.empty();
  const double shell = options_.ghost_sigma * options_.ghost_sigma;
  std::vector<double> p(blobs);
  std::vector<Eigen::Vector3d> whitened(blobs);
  for (std::size_t i = begin; i < end; ++i) {
    double top = log_outlier_, nearest = INFINITY;
    for (std::size_t j = 0; j < blobs; ++j) {
      whitened[j] = placed.space[j].whitening * (positions_[i] - placed.space[j].mean);
      const double dx = whitened[j].squaredNorm();
      nearest = std::min(nearest, dx);
      p[j] = placed.log_weight[j] + colour_terms_[i * blobs + j] - 0.5 * dx;
      top = std::max(top, p[j]);
    }
    if (ghosts && nearest > shell && isGhost(placed, whitened)) {
      // The pose's own hull has this voxel: it gets the density of its best blob's shell, and no
      // blob is pulled toward it.
      double best = log_outlier_;
      for (std::size_t j = 0; j < blobs; ++j) best = std::max(best, p[j] + 0.5 * (whitened[j].squaredNorm() - shell));
      sums.log_likelihood += best;
      continue;
    }
    double sum = std::exp(log_outlier_ - top);
    // log → scaled density. A term 30 nats under the largest is < 1e-13 of the sum (which is ≥ 1),
    // so it is dropped without its exponential: most blobs are far from a voxel. (A NaN still
    // goes through the exponential and shows in L.)
    for (std::size_t j = 0; j < blobs; ++j) {
      const double below_top = p[j] - top;
      sum += p[j] = below_top < kLogNegligible ? 0.0 : std::exp(below_top);
    }
    sums.log_likelihood += top + std::log(sum);
    if (!with_means) continue;
    for (std::size_t j = 0; j < blobs; ++j) {
      const double r = p[j] / sum;
      sums.means[j] += r * positions_[i];
      sums.counts[j] += r;
    }
  }
}

double PoseRefiner::expect(const Placed& placed, std::vector<Eigen::Vector3d>* means, std::vector<double>* counts) const {
  const std::size_t blobs = placed.blobs.size();
  // Fixed blocks of voxels, each with its own sums, added up in order: the result does not
  // depend on how many threads share the blocks.
  const std::size_t block_count = (positions_.size() + kExpectBlock - 1) / kExpectBlock;
  std::vector<Sums> sums(block_count);
  parallelFor(block_count, [&](std::size_t first, std::size_t last) {
    for (std::size_t block = first; block < last; ++block)
      expectBlock(placed, block * kExpectBlock, std::min(positions_.size(), (block + 1) * kExpectBlock), means != nullptr, sums[block]);
  }, 1);
  double total = 0;
  if (means) means->assign(blobs, Eigen::Vector3d::Zero()), counts->assign(blobs, 0.0);
  for (const Sums& s : sums) {
    total += s.log_likelihood;
    if (!means) continue;
    for (std::size_t j = 0; j < blobs; ++j) (*means)[j] += s.means[j], (*counts)[j] += s.counts[j];
  }
  if (means) {
    for (std::size_t j = 0; j < blobs; ++j)
      if ((*counts)[j] > 0) (*means)[j] /= (*counts)[j];
  }
  return total / static_cast<double>(positions_.size());
}

double PoseRefiner::logLikelihood(const Eigen::VectorXd& pose) const { return expect(place(pose), nullptr, nullptr); }

double PoseRefiner::score(const Eigen::VectorXd& pose) const {
  const Placed placed = place(pose);
  const double log_likelihood = expect(placed, nullptr, nullptr);
  return silhouettes_ ? log_likelihood - options_.silhouette_weight * meetRays(placed, nullptr, nullptr) : log_likelihood;
}

double PoseRefiner::silhouetteMiss(const Eigen::VectorXd& pose) const {
  return cameras_.empty() ? 0.0 : meetRays(place(pose), nullptr, nullptr);
}

void PoseRefiner::markMetRays(const Placed& placed, const std::vector<int>& blobs, std::vector<char>& met) const {
  const std::size_t cameras = cameras_.size();
  const double shell = options_.silhouette_sigma * options_.silhouette_sigma;
  parallelFor(rayVoxels(), [&](std::size_t first, std::size_t last) {
    for (std::size_t v = first; v < last; ++v) {
      char* ray = &met[v * cameras];
      if (std::all_of(ray, ray + cameras, [](char m) { return m != 0; })) continue;
      const Eigen::Vector3d& x = positions_[v * limb_stride_];
      for (const int j : blobs) {
        const Eigen::Vector3d u = placed.space[j].whitening * (x - placed.space[j].mean);
        for (std::size_t c = 0; c < cameras; ++c)
          if (!ray[c]) ray[c] = approach(placed.whitened_cameras[j * cameras + c], u).distance2 <= shell;
      }
    }
  }, kRayBlock);
}

std::size_t PoseRefiner::raysLeft(const Placed& placed, const std::vector<int>& blobs, const std::vector<char>& met,
                                  const std::vector<std::size_t>& open) const {
  const std::size_t cameras = cameras_.size();
  const double shell = options_.silhouette_sigma * options_.silhouette_sigma;
  std::size_t left = 0;
  std::vector<char> ray(cameras);
  for (const std::size_t v : open) {
    std::copy(met.begin() + static_cast<std::ptrdiff_t>(v * cameras), met.begin() + static_cast<std::ptrdiff_t>((v + 1) * cameras), ray.begin());
    const Eigen::Vector3d& x = positions_[v * limb_stride_];
    for (const int j : blobs) {
      const Eigen::Vector3d u = placed.space[j].whitening * (x - placed.space[j].mean);
      for (std::size_t c = 0; c < cameras; ++c)
        if (!ray[c]) ray[c] = approach(placed.whitened_cameras[j * cameras + c], u).distance2 <= shell;
    }
    left += static_cast<std::size_t>(std::count(ray.begin(), ray.end(), 0));
  }
  return left;
}

std::size_t PoseRefiner::rayVoxels() const { return (positions_.size() + limb_stride_ - 1) / limb_stride_; }

// One block of silhouette voxels: its missed rays, and with `pulls` where on them (the point
// nearest the centre of the blob they pass nearest) they pull each blob, summed.
void PoseRefiner::meetRaysBlock(const Placed& placed, std::size_t begin, std::size_t end, RaySums& sums, bool with_pulls) const {
  const std::size_t cameras = cameras_.size(), blobs = placed.blobs.size();
  const double shell = options_.silhouette_sigma * options_.silhouette_sigma;
  if (with_pulls) sums.pulls.assign(blobs, Eigen::Vector3d::Zero()), sums.pulled.assign(blobs, 0.0);
  std::vector<Eigen::Vector3d> u(blobs);  // W_j (x − μ_j), worked out when first needed
  std::vector<char> whitened(blobs);
  std::size_t last_met = 0;  // neighbouring rays mostly pass the same blob: it is tried first
  for (std::size_t v = begin; v < end; ++v) {
    const Eigen::Vector3d& x = positions_[v * limb_stride_];
    std::fill(whitened.begin(), whitened.end(), 0);
    for (std::size_t c = 0; c < cameras; ++c) {
      RayApproach nearest{INFINITY, 0};
      std::size_t best = 0;
      for (std::size_t k = 0; k < blobs && nearest.distance2 > shell; ++k) {
        const std::size_t j = (last_met + k) % blobs;
        if (!whitened[j]) u[j] = placed.space[j].whitening * (x - placed.space[j].mean), whitened[j] = 1;
        const RayApproach r = approach(placed.whitened_cameras[j * cameras + c], u[j]);
        if (r.distance2 < nearest.distance2) nearest = r, best = j;
      }
      if (nearest.distance2 <= shell) {
        last_met = best;
        continue;
      }
      ++sums.missed;  // every blob was tried: `best` is the one the ray passes nearest
      if (!with_pulls) continue;
      sums.pulls[best] += cameras_[c] + nearest.at * (x - cameras_[c]);
      sums.pulled[best] += 1;
    }
  }
}

double PoseRefiner::meetRays(const Placed& placed, std::vector<Eigen::Vector3d>* means, std::vector<double>* counts) const {
  const std::size_t voxels = rayVoxels(), blobs = placed.blobs.size();
  const bool with_pulls = means != nullptr && options_.silhouette_pull > 0;
  // Fixed blocks summed in order, as in expect(): the result does not depend on the threads.
  const std::size_t block_count = (voxels + kRayBlock - 1) / kRayBlock;
  std::vector<RaySums> sums(block_count);
  parallelFor(block_count, [&](std::size_t first, std::size_t last) {
    for (std::size_t block = first; block < last; ++block)
      meetRaysBlock(placed, block * kRayBlock, std::min(voxels, (block + 1) * kRayBlock), sums[block], with_pulls);
  }, 1);
  std::size_t missed = 0;
  std::vector<Eigen::Vector3d> pulls(blobs, Eigen::Vector3d::Zero());
  std::vector<double> pulled(blobs, 0.0);
  for (const RaySums& s : sums) {
    missed += s.missed;
    if (!with_pulls) continue;
    for (std::size_t j = 0; j < blobs; ++j) pulls[j] += s.pulls[j], pulled[j] += s.pulled[j];
  }
  // A silhouette voxel stands for limb_stride_ of the E-step's voxels.
  const double weight = options_.silhouette_pull * static_cast<double>(limb_stride_);
  for (std::size_t j = 0; with_pulls && j < blobs; ++j) {
    if (pulled[j] == 0) continue;
    const double total = (*counts)[j] + weight * pulled[j];
    (*means)[j] = ((*counts)[j] * (*means)[j] + weight * pulls[j]) / total;
    (*counts)[j] = total;
  }
  const std::size_t rays = voxels * cameras_.size();
  return rays > 0 ? static_cast<double>(missed) / static_cast<double>(rays) : 0.0;
}

Eigen::VectorXd PoseRefiner::refine(Eigen::VectorXd pose, double* score) const {
  const body::PointFitter fitter(subject_, appearance_.centres());
  // The current pose's blobs and E-step: its x̄_j, N_j and score; with the silhouettes' pulls,
  // also x̄_j and N_j with the missed rays pulling (`pulled`).
  struct Targets {
    std::vector<Eigen::Vector3d> means;
    std::vector<double> counts;
  };
  struct Expected {
    Placed placed;
    Targets voxels, pulled;
    double score = 0;
  };
  const bool pulls = silhouettes_ && options_.silhouette_pull > 0;
  const auto expectAt = [&](const Eigen::VectorXd& q) {
    Expected e{place(q), {}, {}, 0};
    e.score = expect(e.placed, &e.voxels.means, &e.voxels.counts);
    if (pulls) e.pulled = e.voxels;
    if (silhouettes_)
      e.score -= options_.silhouette_weight * meetRays(e.placed, pulls ? &e.pulled.means : nullptr, pulls ? &e.pulled.counts : nullptr);
    return e;
  };
  Expected current = expectAt(pose);
  const body::PoseBounds bounds = body::boundsHolding(subject_, pose, held_);  // the lean stays, with the layout
  // The M-step toward `toward`, stretched while the score grows; false when no step gains.
  const auto stepToward = [&](const Targets& toward) {
    std::vector<Eigen::Vector3d> targets;
    std::vector<Eigen::Matrix3d> weights;
    for (std::size_t j = 0; j < toward.means.size(); ++j) {
      // A blob with no voxels has no say (its target would be where it already is).
      targets.push_back(toward.counts[j] > 0 ? toward.means[j] : current.placed.blobs[j].shape.mean);
      weights.push_back(std::sqrt(toward.counts[j]) * current.placed.space[j].whitening);
    }
    const Eigen::VectorXd step = fitter.solve(pose, targets, options_.steps, weights, held_) - pose;
    Eigen::VectorXd best = pose;
    std::optional<Expected> best_expected;
    for (double stretch = 1; stretch <= 4; stretch *= 2) {
      const Eigen::VectorXd candidate = bounds.clamp(pose + stretch * step);
      Expected e = expectAt(candidate);
      if (e.score <= (best_expected ? best_expected->score : current.score)) break;
      best = candidate;
      best_expected = std::move(e);
    }
    if (!best_expected || best_expected->score <= current.score + 1e-6) return false;
    pose = best;
    current = std::move(*best_expected);
    return true;
  };
  for (int round = 0; round < options_.rounds; ++round) {
    // The pulled step first; when it does not gain (the rays can pull against the voxels), the
    // voxels' own.
    if (pulls && stepToward(current.pulled)) continue;
    if (!stepToward(current.voxels)) break;  // converged: no step gains
  }
  if (score) *score = current.score;
  return pose;
}

namespace {
// ln Σ e^t. Terms kLogNegligible under the largest are dropped without their exponential, as
// in the E-step (a NaN is not dropped: it shows in L, as there); when only the largest is left,
// no logarithm either (most voxels are far from a limb).
double logSumExp(const std::vector<double>& terms) {
  const double top = *std::max_element(terms.begin(), terms.end());
  double sum = 0;
  for (const double t : terms)
    if (!(t - top < kLogNegligible)) sum += t == top ? 1.0 : std::exp(t - top);
  return sum == 1.0 ? top : top + std::log(sum);
}
// Candidates whose angles on `entries` differ from every one kept (the first, the pose's own,
// always kept) by more than `tolerance` somewhere: cluster centres often share a limb's angles.
std::vector<Eigen::VectorXd> distinctOn(const std::vector<int>& entries, const Eigen::VectorXd& pose,
                                        const std::vector<Eigen::VectorXd>& candidates, double tolerance) {
  std::vector<Eigen::VectorXd> kept = {pose};
  for (const Eigen::VectorXd& candidate : candidates) {
    Eigen::VectorXd trial = pose;
    for (const int e : entries) trial[e] = candidate[e];
    const bool seen = std::any_of(kept.begin(), kept.end(), [&](const Eigen::VectorXd& k) {
      return std::all_of(entries.begin(), entries.end(), [&](int e) { return std::abs(k[e] - trial[e]) <= tolerance; });
    });
    if (!seen) kept.push_back(std::move(trial));
  }
  return kept;
}
constexpr double kDistinctRad = 0.1;
}  // namespace

Eigen::VectorXd PoseRefiner::searchLimbs(Eigen::VectorXd pose, const std::vector<Eigen::VectorXd>& candidates) const {
  const std::size_t blobs = appearance_.size();
  const std::size_t stride = limb_stride_;
  const std::size_t voxels = (positions_.size() + stride - 1) / stride;  // voxel v is positions_[v · stride]
  std::vector<double> rest(voxels);
  for (const Limb& limb : limbs_) {
    if (limb.blobs.empty()) continue;
    const std::vector<Eigen::VectorXd> trials = distinctOn(limb.entries, pose, candidates, kDistinctRad);
    if (trials.size() == 1) continue;  // nothing to choose from but the pose's own angles
    std::vector<bool> in_limb(blobs, false);
    for (const int j : limb.blobs) in_limb[j] = true;
    // Every voxel's log density from the outliers and the blobs off the limb, which no candidate
    // moves (a blob is placed from its own segment's frame alone).
    const Placed placed = place(pose);
    parallelFor(voxels, [&](std::size_t first, std::size_t last) {
      std::vector<double> terms;
      for (std::size_t i = first; i < last; ++i) {
        terms.assign(1, log_outlier_);
        for (std::size_t j = 0; j < blobs; ++j)
          if (!in_limb[j]) terms.push_back(logTerm(placed, i * stride, j));
        rest[i] = logSumExp(terms);
      }
    }, kExpectBlock);
    // The silhouettes' rays the blobs off the limb meet (the silhouette voxels are these voxels).
    std::vector<char> met_by_rest;
    std::vector<std::size_t> open;  // the silhouette voxels with a ray the blobs off the limb leave
    if (silhouettes_) {
      std::vector<int> rest_blobs;
      for (std::size_t j = 0; j < blobs; ++j)
        if (!in_limb[j]) rest_blobs.push_back(static_cast<int>(j));
      met_by_rest.assign(voxels * cameras_.size(), 0);
      markMetRays(placed, rest_blobs, met_by_rest);
      for (std::size_t v = 0; v < voxels; ++v) {
        const auto ray = met_by_rest.begin() + static_cast<std::ptrdiff_t>(v * cameras_.size());
        if (std::find(ray, ray + static_cast<std::ptrdiff_t>(cameras_.size()), 0) != ray + static_cast<std::ptrdiff_t>(cameras_.size()))
          open.push_back(v);
      }
    }
    // The candidates share the threads, each summed over its voxels in order: the choice does
    // not depend on the threads (and a tie keeps the first, the pose's own angles).
    std::vector<double> totals(trials.size());
    parallelFor(trials.size(), [&](std::size_t first, std::size_t last) {
      std::vector<double> terms;
      for (std::size_t c = first; c < last; ++c) {
        const Placed moved = place(trials[c]);
        double total = 0;
        for (std::size_t i = 0; i < voxels; ++i) {
          terms.assign(1, rest[i]);
          for (const int j : limb.blobs) terms.push_back(logTerm(moved, i * stride, j));
          total += logSumExp(terms);
        }
        totals[c] = total;
        if (silhouettes_) {  // the score per voxel, as score()'s
          const double missed = static_cast<double>(raysLeft(moved, limb.blobs, met_by_rest, open)) / static_cast<double>(met_by_rest.size());
          totals[c] = total / static_cast<double>(voxels) - options_.silhouette_weight * missed;
        }
      }
    }, 1);
    pose = trials[std::max_element(totals.begin(), totals.end()) - totals.begin()];
  }
  return pose;
}

}  // namespace pirouette::tracking
