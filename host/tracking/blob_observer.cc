#include "tracking/blob_observer.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <optional>

#include <Eigen/LU>
#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "body/kinematics.h"
#include "core/error.h"
#include "core/gaussian.h"

namespace pirouette::tracking {
namespace {

constexpr double kColourFloor = 0.02;  // sd of a flat colour: sensor noise and 8-bit steps
// Log-likelihood per voxel within which blob fits count as explaining the hull equally well:
// EM from right and wrong starts differs by ~0.25 nats/voxel on the studio's frames, and a
// start whose blobs found no voxels (and so never moved) falls well below.
constexpr double kFitTolerance = 0.25;

double gaussianEntropyTerm(const Eigen::Matrix3d& cov) {  // −(average log-likelihood) of an ML Gaussian
  return 0.5 * (std::log((2 * M_PI * cov).determinant()) + 3.0);
}

}  // namespace

std::vector<StrideLevel> frameFitLevels(const ObserverOptions& options, std::uint32_t iterations, bool pruned) {
  std::vector<StrideLevel> levels;
  if (pruned) levels.push_back({static_cast<std::uint32_t>(options.prune_after), static_cast<std::uint32_t>(options.starts_stride), true});
  // The last iteration always sees every voxel.
  const auto coarse_end = std::min(iterations - 1, static_cast<std::uint32_t>(options.coarse_iterations));
  if (options.coarse_stride > 1 && coarse_end > (levels.empty() ? 0 : levels.back().end))
    levels.push_back({coarse_end, static_cast<std::uint32_t>(options.coarse_stride), false});
  levels.push_back({iterations, 1, false});
  return levels;
}

std::string toString(Presence presence) {
  switch (presence) {
    case Presence::kBody: return "body";
    case Presence::kTooFewVoxels: return "too few voxels";
    case Presence::kTooMuchHull: return "too much hull";
    case Presence::kCameraDark: return "a camera is dark";
  }
  return "?";
}

BlobObserver::BlobObserver(const body::BodyModel& subject, vision::AppearanceModel appearance, blob_em::BlobFitter& fitter,
                           ObserverOptions options)
    : subject_(subject), appearance_(std::move(appearance)), skeletal_appearance_(appearance_), fitter_(fitter), options_(options) {
  if (options_.em_iterations < 1 || options_.learn_iterations < 1) throw Error("blob EM needs at least one iteration");
  if (options_.fit_block < 1) throw Error(fmt::format("blob EM on blocks of {} voxels (at least 1)", options_.fit_block));
  if (options_.starts_stride < 1 || options_.coarse_stride < 1 || options_.coarse_iterations < 0)
    throw Error(fmt::format("blob EM's starts on every {}-th voxel, then every {}-th for {} iterations (strides ≥ 1, iterations ≥ 0)",
                            options_.starts_stride, options_.coarse_stride, options_.coarse_iterations));
}

// The same voxels and floor as the fits, so that the gain compares like with like.
double BlobObserver::singleGaussianLogLikelihood(const VoxelSummary& voxels) {
  double n = 0;
  Eigen::Vector3d mx = Eigen::Vector3d::Zero(), mc = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < voxels.size(); ++i) {
    const double w = voxels.weights[i];
    n += w, mx += w * voxels.positions[i].cast<double>(), mc += w * voxels.colours[i].cast<double>();
  }
  mx /= n, mc /= n;
  Eigen::Matrix3d cx = Eigen::Matrix3d::Zero(), cc = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < voxels.size(); ++i) {
    const Eigen::Vector3d dx = voxels.positions[i].cast<double>() - mx, dc = voxels.colours[i].cast<double>() - mc;
    cx += voxels.weights[i] * dx * dx.transpose(), cc += voxels.weights[i] * dc * dc.transpose();
  }
  cx = cx / n + Eigen::Matrix3d::Identity() * voxels.block_size * voxels.block_size / 12;
  cc = cc / n + Eigen::Matrix3d::Identity() * kColourFloor * kColourFloor;
  return -gaussianEntropyTerm(cx) - gaussianEntropyTerm(cc);
}

Presence BlobObserver::load(const Voxels& voxels) {
  loaded_ = false;
  written_ = nullptr;
  const double volume = static_cast<double>(voxels.size()) * std::pow(options_.voxel, 3);
  if (!voxels.dark_cameras.empty()) return Presence::kCameraDark;
  if (static_cast<int>(voxels.size()) < options_.min_voxels) return Presence::kTooFewVoxels;
  if (volume > options_.max_hull_volume) return Presence::kTooMuchHull;
  // The outlier density: uniform over the hull's box (grown by 10 cm) × the colour cube.
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(INFINITY), hi = -lo;
  for (const Eigen::Vector3f& p : voxels.positions) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const double box = ((hi - lo).cast<double>().array() + 0.2).prod();
  fit_options_.iterations = static_cast<std::uint32_t>(options_.em_iterations);
  fit_options_.outlier_weight = options_.outlier_weight;
  fit_options_.outlier_log_density = -std::log(box);
  fit_options_.colour_floor = kColourFloor;
  full_ = detailedVoxels(voxels, 1);
  if (options_.fit_block > 1) summary_ = detailedVoxels(voxels, options_.fit_block);  // else kFrame reads full_
  if (options_.starts_stride > 1) starts_ = everyKthVoxel(detailed(Detail::kFrame).voxels, options_.starts_stride);
  if (options_.coarse_stride > 1) coarse_ = everyKthVoxel(detailed(Detail::kFrame).voxels, options_.coarse_stride);
  // kSearch reads full_ with search_stride 1, else search_; both it and search_starts_ are built when first asked for.
  search_built_ = search_starts_built_ = false;
  loaded_ = true;
  return Presence::kBody;
}

BlobObserver::Detailed BlobObserver::detailedVoxels(const Voxels& voxels, int block) const {
  Detailed detailed{summariseVoxels(voxels, options_.voxel, block)};
  detailed.single = singleGaussianLogLikelihood(detailed.voxels);
  return detailed;
}

BlobObserver::Detailed BlobObserver::everyKthVoxel(const VoxelSummary& voxels, int k) const {
  Detailed detailed;
  VoxelSummary& picked = detailed.voxels;
  picked.block_size = voxels.block_size;
  const std::size_t stride = static_cast<std::size_t>(k);
  for (std::size_t i = 0; i < voxels.size(); i += stride) {
    picked.positions.push_back(voxels.positions[i]);
    picked.colours.push_back(voxels.colours[i]);
    const std::size_t end = std::min(i + stride, voxels.size());  // each stands for itself and the k − 1 after it
    picked.weights.push_back(std::accumulate(voxels.weights.begin() + i, voxels.weights.begin() + end, 0.0f));
  }
  return detailed;
}

const BlobObserver::Detailed& BlobObserver::detailed(Detail detail) {
  if (detail == Detail::kSearch || detail == Detail::kRecovery) {
    if (options_.search_stride == 1) return full_;
    if (!search_built_) {  // a search's fits end on these voxels: its failure test needs their one-Gaussian L/N
      search_ = everyKthVoxel(full_.voxels, options_.search_stride);
      search_.single = singleGaussianLogLikelihood(search_.voxels);
      search_built_ = true;
    }
    return search_;
  }
  return detail == Detail::kFull || options_.fit_block == 1 ? full_ : summary_;
}

const BlobObserver::Detailed& BlobObserver::searchStarts() {
  if (!search_starts_built_) {
    search_starts_ = everyKthVoxel(detailed(Detail::kSearch).voxels, options_.search_starts_stride);
    search_starts_built_ = true;
  }
  return search_starts_;
}

void BlobObserver::sizeFitter(std::uint32_t hypotheses, std::size_t voxels) {
  const auto count = static_cast<std::uint32_t>(voxels);
  const auto blobs = static_cast<std::uint32_t>(appearance_.size());
  // Resizing allocates: it happens when the search's batch comes or goes, or the hull grows.
  if (fitter_.hypothesisCount() != hypotheses || fitter_.maxVoxels() < count || fitter_.blobCount() != blobs) {
    fitter_.resize(std::max(fitter_.maxVoxels(), count + count / 2), hypotheses, blobs);
    written_ = nullptr;
  }
}

void BlobObserver::writeVoxels(const Detailed& chosen) {
  if (written_ == &chosen) return;
  const VoxelSummary& voxels = chosen.voxels;
  const auto count = static_cast<std::uint32_t>(voxels.size());
  std::span<blob_em::EmVoxel> slots = fitter_.voxels();
  if (slots.size() < count) throw Error("blob EM: the fitter was sized for fewer voxels");  // a bug: sizeFitter first
  for (std::uint32_t i = 0; i < count; ++i) {
    slots[i] = blob_em::packVoxel(voxels.positions[i].cast<double>(), voxels.colours[i].cast<double>(), voxels.weights[i]);
  }
  fitter_.setVoxelCount(count);
  written_ = &chosen;
}

std::vector<std::vector<Blob>> BlobObserver::placeStarts(const std::vector<Eigen::VectorXd>& poses) {
  std::vector<std::vector<Blob>> starts(poses.size());
  for (std::uint32_t h = 0; h < poses.size(); ++h) {
    const auto placed = appearance_.place(body::forwardKinematics(subject_, poses[h]));
    for (std::uint32_t b = 0; b < placed.size(); ++b) {
      ColourBlob blob = placed[b];
      starts[h].push_back({blob.shape, blob.weight});
      blob.weight *= 1.0 - fit_options_.outlier_weight;
      fitter_.initialBlob(h, b) = blob_em::packBlob(blob);
    }
  }
  return starts;
}

namespace {

// D_KL(F_h‖G_h) of eq. 6 for every hypothesis fitted (slot i: start slots[i]): how far EM pulled its blobs.
std::vector<double> divergences(const blob_em::BlobFitResult& results, const std::vector<std::vector<Blob>>& starts,
                                const std::vector<std::uint32_t>& slots) {
  std::vector<double> divergence(results.hypotheses.size());
  for (std::size_t h = 0; h < divergence.size(); ++h) {
    const std::vector<ColourBlob>& fitted = results.hypotheses[h].blobs;
    double total = 0;
    for (const ColourBlob& g : fitted) total += g.weight;
    std::vector<Blob> observed;
    bool usable = true;  // float M-steps can leave a starved blob's covariance singular
    for (const ColourBlob& g : fitted) {
      observed.push_back({g.shape, g.weight / total});
      usable = usable && isSymmetricPositiveDefinite(g.shape.cov);
    }
    divergence[h] = usable ? matchedMixtureKl(starts[slots[h]], observed) : INFINITY;
  }
  return divergence;
}

// Among the fits that explain the voxels about as well as the best one, the most consistent:
// −D_KL per hypothesis, −∞ for those that explain the voxels too poorly.
std::vector<double> scoresOf(const blob_em::BlobFitResult& results, const std::vector<double>& divergence) {
  double best_fit = -INFINITY;
  for (const auto& h : results.hypotheses) best_fit = std::max(best_fit, h.log_likelihood_per_voxel);
  std::vector<double> score(divergence.size());
  for (std::size_t h = 0; h < score.size(); ++h) {
    const bool explains = results.hypotheses[h].log_likelihood_per_voxel >= best_fit - kFitTolerance;
    score[h] = explains && std::isfinite(divergence[h]) ? -divergence[h] : -INFINITY;
  }
  return score;
}

// Whether EM can go on from a fit: blob_em::packBlob takes its every blob (float M-steps can
// leave a starved blob's covariance singular).
bool canGoOn(const blob_em::HypothesisFit& fit) {
  return std::all_of(fit.blobs.begin(), fit.blobs.end(), [](const ColourBlob& g) {
    return g.weight > 0 && std::isfinite(g.weight) && isSymmetricPositiveDefinite(g.shape.cov) &&
           isSymmetricPositiveDefinite(g.colour_cov);
  });
}

std::vector<std::uint32_t> firstSlots(std::size_t count) {
  std::vector<std::uint32_t> slots(count);
  std::iota(slots.begin(), slots.end(), 0u);
  return slots;
}

}  // namespace

const blob_em::BlobFitResult* BlobObserver::iterate(const Schedule& schedule, std::uint32_t from, std::uint32_t to,
                                                    std::uint32_t hypotheses) {
  const blob_em::BlobFitResult* results = nullptr;
  for (const Schedule::Level& level : schedule.levels) {
    if (level.end <= from) continue;
    if (from >= to) break;
    const std::uint32_t end = std::min(to, level.end);
    if (results != nullptr) {  // the same starts go on, on the finer voxels
      for (std::uint32_t h = 0; h < hypotheses; ++h)
        if (!canGoOn(results->hypotheses[h])) return nullptr;
      fitter_.continueFrom(firstSlots(hypotheses));
    }
    writeVoxels(*level.voxels);
    fit_options_.iterations = end - from;
    fit_options_.hypotheses = hypotheses;
    // A blob needs as many coarse voxels behind it as it needs voxels: else a single coarse voxel
    // (weight k) moves it, and its covariance collapses onto that voxel.
    fit_options_.min_count = blob_em::FitOptions().min_count * level.stride;
    fit_options_.voxel_size = level.voxels->voxels.block_size;  // the floor for the voxels' own size
    results = &fitter_.run(fit_options_);
    from = end;
  }
  return results;
}

std::optional<BlobObserver::Chosen> BlobObserver::runSchedule(const Schedule& schedule,
                                                              const std::vector<std::vector<Blob>>& starts) {
  const auto hypotheses = static_cast<std::uint32_t>(starts.size());
  const bool prune = schedule.keep < hypotheses;
  Chosen chosen;
  const blob_em::BlobFitResult* results =
      iterate(schedule, 0, prune ? schedule.prune_after : schedule.iterations(), hypotheses);
  if (results == nullptr) return std::nullopt;
  std::vector<std::uint32_t> slots = firstSlots(hypotheses);
  chosen.divergence = divergences(*results, starts, slots);
  chosen.score = scoresOf(*results, chosen.divergence);
  if (prune) {
    // The order the kept starts are taken in: by score, and those that do not explain the voxels
    // well enough yet by how well they explain them (after five iterations they may).
    std::vector<std::uint32_t> order = slots;
    std::stable_sort(order.begin(), order.end(), [&](std::uint32_t a, std::uint32_t b) {
      if (chosen.score[a] != chosen.score[b]) return chosen.score[a] > chosen.score[b];
      return results->hypotheses[a].log_likelihood_per_voxel > results->hypotheses[b].log_likelihood_per_voxel;
    });
    // The best start is not usable yet: all of them have to go the whole way.
    if (!(std::isfinite(chosen.score[order[0]]) && canGoOn(results->hypotheses[order[0]]))) return std::nullopt;
    // The kept starts go on from where they are (slot i: start slots[i]); the others score −∞
    // (see ObserverOptions::prune_after for why so few can be kept).
    slots.clear();
    for (std::size_t r = 0; r < order.size() && slots.size() < schedule.keep; ++r)
      if (canGoOn(results->hypotheses[order[r]])) slots.push_back(order[r]);
    fitter_.continueFrom(slots);
    results = iterate(schedule, schedule.prune_after, schedule.iterations(), static_cast<std::uint32_t>(slots.size()));
    if (results == nullptr) return std::nullopt;
    const std::vector<double> kept_divergence = divergences(*results, starts, slots);
    const std::vector<double> kept_score = scoresOf(*results, kept_divergence);
    std::fill(chosen.score.begin(), chosen.score.end(), -INFINITY);
    for (std::size_t i = 0; i < slots.size(); ++i) {
      chosen.score[slots[i]] = kept_score[i];
      chosen.divergence[slots[i]] = kept_divergence[i];
    }
  }
  // The best start among those fitted to the end, and its slot in the last run.
  std::size_t slot = 0;
  for (std::size_t i = 1; i < slots.size(); ++i)
    if (chosen.score[slots[i]] > chosen.score[slots[slot]]) slot = i;
  chosen.start = slots[slot];
  chosen.fit = &results->hypotheses[slot];
  return chosen;
}

BlobFit BlobObserver::fit(const std::vector<Eigen::VectorXd>& poses, std::vector<double>* scores, Detail detail) {
  if (!loaded_) throw Error("blob EM before any voxels were loaded");
  if (poses.empty()) throw Error("blob EM needs at least one hypothesis");
  const auto hypotheses = static_cast<std::uint32_t>(poses.size());
  // Every start for prune_after iterations, then only the best `keep` for the rest; a frame's fit
  // runs them on every starts_stride-th voxel, and the chosen start's iterations before
  // coarse_iterations on every coarse_stride-th.
  const bool frame_fit = detail == Detail::kFrame;  // else a search's, or one that has to be right
  const auto iterations = fit_options_.iterations;
  const Detailed& fine = detailed(detail);
  Schedule schedule;
  const auto keep = static_cast<std::uint32_t>(frame_fit ? 1 : options_.search_keep > 0 ? options_.search_keep : hypotheses);
  const int prune_after = frame_fit ? options_.prune_after : options_.search_prune_after;
  const bool pruned = hypotheses > keep && prune_after > 0 && static_cast<std::uint32_t>(prune_after) < iterations;
  if (pruned) {
    schedule.keep = keep;
    schedule.prune_after = static_cast<std::uint32_t>(prune_after);
  }
  if (frame_fit) {
    for (const StrideLevel& level : frameFitLevels(options_, iterations, pruned)) {
      const Detailed* voxels = level.stride == 1 ? &fine : level.starts ? &starts_ : &coarse_;
      schedule.levels.push_back({level.end, voxels, level.stride});
    }
  } else {
    const bool coarse_starts = pruned && detail == Detail::kRecovery && options_.search_starts_stride > 1;
    if (coarse_starts) schedule.levels.push_back({schedule.prune_after, &searchStarts(), static_cast<std::uint32_t>(options_.search_starts_stride)});
    schedule.levels.push_back({iterations, &fine, 1});
  }
  sizeFitter(hypotheses, fine.voxels.size());
  std::vector<std::vector<Blob>> starts = placeStarts(poses);
  std::optional<Chosen> chosen = runSchedule(schedule, starts);
  if (!chosen) {  // every start the whole way on the fine voxels (see runSchedule)
    Schedule plain;
    plain.levels.push_back({iterations, &fine, 1});
    starts = placeStarts(poses);
    chosen = runSchedule(plain, starts);
  }
  fit_options_.iterations = iterations;
  fit_options_.hypotheses = 0;
  if (scores) *scores = chosen->score;
  const double log_likelihood = chosen->fit->log_likelihood_per_voxel;
  return {chosen->fit->blobs, log_likelihood, log_likelihood - fine.single, chosen->divergence[chosen->start],
          static_cast<int>(chosen->start)};
}

std::string BlobObserver::lostReason(const BlobFit& fit) const {
  if (fit.gain < options_.lost_gain)
    return fmt::format("blob fit gain {:.3f} nats/voxel < {:.3f}: the mixture explains no more than one blob", fit.gain,
                       options_.lost_gain);
  if (fit.divergence > options_.max_divergence)
    return fmt::format("D_KL(F‖G) {:.2f} > {:.2f}: every start was wrong", fit.divergence, options_.max_divergence);
  return {};
}

int BlobObserver::learnAppearance(const std::vector<Voxels>& frames, const std::vector<Eigen::VectorXd>& poses,
                                  const vision::SplitMergeOptions& split_merge) {
  if (frames.size() != poses.size()) throw Error("appearance learning needs one pose per frame");
  constexpr int kRounds = 3;  // a split settles in one more round; more would only shuffle
  int total = 0;
  for (int round = 0; round < kRounds; ++round) {
    std::vector<std::vector<body::SegmentFrame>> segment_frames;
    std::vector<std::vector<ColourBlob>> fits;
    for (std::size_t f = 0; f < frames.size(); ++f) {
      if (load(frames[f]) != Presence::kBody) continue;
      segment_frames.push_back(body::forwardKinematics(subject_, poses[f]));
      fit_options_.iterations = static_cast<std::uint32_t>(options_.learn_iterations);
      fits.push_back(fit({poses[f]}, nullptr, Detail::kFull).blobs);
    }
    if (fits.empty()) throw Error("appearance learning: no frame holds a body");
    const int changes = appearance_.learn(subject_, segment_frames, fits, split_merge);
    // Splits and merges follow the fits' colours alone, so both models make the same ones.
    vision::SplitMergeOptions layout_geometry = split_merge;
    layout_geometry.keep_layout_geometry = true;
    skeletal_appearance_.learn(subject_, segment_frames, fits, layout_geometry);
    if (skeletal_appearance_.size() != appearance_.size()) throw Error("appearance learning: the skeletal appearance fell out of step");
    total += changes;
    spdlog::info("appearance: round {}: {} blobs, {} split or merged", round + 1, appearance_.size(), changes);
    if (changes == 0) break;
  }
  loaded_ = false;
  return total;
}

}  // namespace pirouette::tracking
