#include "tracking/tracker.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include <Eigen/LU>
#include <fmt/format.h>

#include "body/kinematics.h"
#include "core/error.h"
#include "core/log.h"
#include "core/parallel.h"
#include "tracking/resample.h"

namespace pirouette::tracking {
namespace {

constexpr double kColourFloor = 0.02;
// Log-likelihood per voxel within which blob fits count as explaining the hull equally well:
// EM from right and wrong starts differs by ~0.25 nats/voxel on the studio's frames, and a
// start whose blobs found no voxels (and so never moved) falls well below.
constexpr double kFitTolerance = 0.25;  // sd of a flat colour: sensor noise and 8-bit steps

// A per-particle generator, so parallel propagation is deterministic for any thread count.
Rng particleRng(std::uint64_t frame_seed, std::size_t particle) {
  return Rng(frame_seed ^ (0x9E3779B97F4A7C15ull * (particle + 1)));
}

double wrapAngle(double a) { return std::remainder(a, 2 * M_PI); }

// Where the hypothesis' blobs are centred, weighted by the model weights.
Eigen::Vector3d blobCentroid(const std::vector<ColourBlob>& blobs) {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  double total = 0;
  for (const ColourBlob& b : blobs) sum += b.weight * b.shape.mean, total += b.weight;
  return sum / total;
}

double gaussianEntropyTerm(const Eigen::Matrix3d& cov) {  // −(average log-likelihood) of an ML Gaussian
  return 0.5 * (std::log((2 * M_PI * cov).determinant()) + 3.0);
}

}  // namespace

FilterKind parseFilterKind(const std::string& text) {
  if (text == "vlmm") return FilterKind::kVlmm;
  if (text == "condensation") return FilterKind::kCondensation;
  if (text == "apf" || text == "annealed") return FilterKind::kAnnealed;
  throw Error(fmt::format("unknown filter '{}' (expected vlmm, condensation or apf)", text));
}

std::string toString(FilterKind kind) {
  switch (kind) {
    case FilterKind::kVlmm: return "vlmm";
    case FilterKind::kCondensation: return "condensation";
    case FilterKind::kAnnealed: return "apf";
  }
  return "?";
}

Tracker::Tracker(body::BodyModel subject, const motion::MotionModel& model, vision::AppearanceModel appearance,
                 blob_em::BlobFitter& fitter, particle_kl::ParticleKl& evaluator, TrackerOptions options)
    : subject_(std::move(subject)),
      model_(model),
      appearance_(std::move(appearance)),
      fitter_(fitter),
      evaluator_(evaluator),
      options_(options),
      propagator_(model, subject_, options.propagation),
      rng_(options.seed) {
  if (options_.particles < 1) throw Error("the tracker needs at least one particle");
  if (options_.hypotheses < 1) throw Error("blob EM needs at least one hypothesis");
  last_pose_ = subject_.restPose();
}

double Tracker::singleGaussianLogLikelihood(const Voxels& voxels) const {
  const std::size_t n = voxels.size();
  Eigen::Vector3d mx = Eigen::Vector3d::Zero(), mc = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < n; ++i) mx += voxels.positions[i].cast<double>(), mc += voxels.colours[i].cast<double>();
  mx /= n, mc /= n;
  Eigen::Matrix3d cx = Eigen::Matrix3d::Zero(), cc = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d dx = voxels.positions[i].cast<double>() - mx, dc = voxels.colours[i].cast<double>() - mc;
    cx += dx * dx.transpose(), cc += dc * dc.transpose();
  }
  cx = cx / n + Eigen::Matrix3d::Identity() * options_.voxel * options_.voxel / 12;
  cc = cc / n + Eigen::Matrix3d::Identity() * kColourFloor * kColourFloor;
  return -gaussianEntropyTerm(cx) - gaussianEntropyTerm(cc);
}

Tracker::Fit Tracker::fitFrom(const std::vector<Eigen::VectorXd>& poses, std::vector<double>* scores) {
  const auto blobs = static_cast<std::uint32_t>(appearance_.size());
  const auto hypotheses = static_cast<std::uint32_t>(poses.size());
  const auto count = static_cast<std::uint32_t>(voxels_->size());
  // Resizing allocates: it happens when the search's batch comes or goes, or the hull grows.
  if (fitter_.hypothesisCount() != hypotheses || fitter_.maxVoxels() < count || fitter_.blobCount() != blobs) {
    fitter_.resize(std::max(fitter_.maxVoxels(), count + count / 2), hypotheses, blobs);
    voxels_written_ = false;
  }
  if (!voxels_written_) {
    std::span<blob_em::EmVoxel> slots = fitter_.voxels();
    for (std::uint32_t i = 0; i < count; ++i)
      slots[i] = blob_em::packVoxel(voxels_->positions[i].cast<double>(), voxels_->colours[i].cast<double>());
    fitter_.setVoxelCount(count);
    voxels_written_ = true;
  }
  std::vector<std::vector<Blob>> starts(hypotheses);
  for (std::uint32_t h = 0; h < hypotheses; ++h) {
    const auto placed = appearance_.place(body::forwardKinematics(subject_, poses[h]));
    for (std::uint32_t b = 0; b < blobs; ++b) {
      ColourBlob blob = placed[b];
      starts[h].push_back({blob.shape, blob.weight});
      blob.weight *= 1.0 - fit_options_.outlier_weight;
      fitter_.initialBlob(h, b) = blob_em::packBlob(blob);
    }
  }
  const blob_em::BlobFitResult& results = fitter_.run(fit_options_);
  // How far EM had to pull each hypothesis' blobs: D_KL(F_h‖G_h) of eq. 6.
  std::vector<double> divergence(hypotheses);
  for (std::uint32_t h = 0; h < hypotheses; ++h) {
    const std::vector<ColourBlob>& fitted = results.hypotheses[h].blobs;
    double total = 0;
    for (const ColourBlob& g : fitted) total += g.weight;
    std::vector<Blob> observed;
    bool usable = true;  // float M-steps can leave a starved blob's covariance singular
    for (const ColourBlob& g : fitted) {
      observed.push_back({g.shape, g.weight / total});
      usable = usable && isSymmetricPositiveDefinite(g.shape.cov);
    }
    divergence[h] = usable ? matchedMixtureKl(starts[h], observed) : INFINITY;
  }
  // Among the fits that explain the voxels about as well as the best one, the most consistent.
  double best_fit = -INFINITY;
  for (const auto& h : results.hypotheses) best_fit = std::max(best_fit, h.log_likelihood_per_voxel);
  std::vector<double> score(hypotheses);
  for (std::uint32_t h = 0; h < hypotheses; ++h) {
    const bool explains = results.hypotheses[h].log_likelihood_per_voxel >= best_fit - kFitTolerance;
    score[h] = explains && std::isfinite(divergence[h]) ? -divergence[h] : -INFINITY;
  }
  const auto best = static_cast<std::uint32_t>(std::max_element(score.begin(), score.end()) - score.begin());
  if (scores) *scores = score;
  return {results.hypotheses[best].blobs, results.hypotheses[best].log_likelihood_per_voxel};
}

void Tracker::loadVoxels(const Voxels& voxels) {
  // The outlier density: uniform over the hull's box (grown by 10 cm) × the colour cube.
  Eigen::Vector3f lo = Eigen::Vector3f::Constant(INFINITY), hi = -lo;
  for (const Eigen::Vector3f& p : voxels.positions) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const double volume = ((hi - lo).cast<double>().array() + 0.2).prod();
  fit_options_.iterations = static_cast<std::uint32_t>(options_.em_iterations);
  fit_options_.outlier_weight = options_.outlier_weight;
  fit_options_.outlier_log_density = -std::log(volume);
  fit_options_.voxel_size = options_.voxel;
  fit_options_.colour_floor = kColourFloor;
  voxels_ = &voxels;
  voxels_written_ = false;
}

void Tracker::search(const Voxels& voxels, FrameEstimate& out) {
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3f& p : voxels.positions) centroid += p.cast<double>();
  centroid /= static_cast<double>(voxels.size());
  const int headings = std::max(options_.search_headings, 1);
  std::vector<Eigen::VectorXd> poses;
  std::vector<std::pair<int, Global>> origins;  // cluster, global parameters per hypothesis
  for (int k = 0; k < static_cast<int>(model_.clusters.size()); ++k) {
    for (int j = 0; j < headings; ++j) {
      Global global = Global::Zero();
      global[3] = wrapAngle(2 * M_PI * j / headings);
      Eigen::VectorXd pose = propagator_.clusterPose(k, global);
      const Eigen::Vector3d centre = blobCentroid(appearance_.place(body::forwardKinematics(subject_, pose)));
      global.head<3>() = centroid - centre;
      poses.push_back(propagator_.clusterPose(k, global));
      origins.push_back({k, global});
    }
  }
  std::vector<double> scores;
  const Fit best = fitFrom(poses, &scores);
  // Bias toward the best fits by rank (scale-free): weight halves every 2 ranks.
  std::vector<int> order(scores.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return scores[a] > scores[b]; });
  std::vector<double> rank_scores(scores.size());
  for (std::size_t r = 0; r < order.size(); ++r) rank_scores[order[r]] = -0.35 * static_cast<double>(r);
  const std::vector<int> picks = recoveryClusters(rank_scores, options_.particles, 0.1, rng_);
  particles_.clear();
  const double heading_step = M_PI / headings;
  for (const int h : picks) {
    Global global = origins[h].second;
    for (int i = 0; i < 3; ++i) global[i] += rng_.uniform(-0.05, 0.05);
    global[3] = wrapAngle(global[3] + rng_.uniform(-heading_step, heading_step));
    particles_.push_back(propagator_.sample(origins[h].first, global, rng_));
  }
  out.observed = best.blobs;
  out.log_likelihood = best.log_likelihood;
}

void Tracker::propagateAll() {
  const std::uint64_t frame_seed = static_cast<std::uint64_t>(rng_.uniform() * 9.007199254740992e15);
  const double sd = options_.diffusion;
  const int joints = static_cast<int>(subject_.dofs().size());
  const Eigen::VectorXd lower = subject_.lowerBounds().tail(joints), upper = subject_.upperBounds().tail(joints);
  parallelFor(particles_.size(), [&](std::size_t begin, std::size_t end) {
    for (std::size_t p = begin; p < end; ++p) {
      Rng rng = particleRng(frame_seed, p);
      Particle& particle = particles_[p];
      if (options_.filter == FilterKind::kVlmm) {
        propagator_.propagate(particle, rng);
        continue;
      }
      // The baselines: Gaussian diffusion of every parameter, no behaviour model.
      for (int j = 0; j < joints; ++j) particle.feature[j] = std::clamp(particle.feature[j] + rng.normal(0, sd), lower[j], upper[j]);
      const PropagationOptions& g = options_.propagation;
      for (int i = 0; i < 3; ++i) particle.global[i] += rng.normal(0, g.position_noise / std::sqrt(3.0));
      particle.global[3] += rng.normal(0, g.rotation_noise / std::sqrt(3.0));
      for (int i = 4; i < 6; ++i) particle.global[i] += rng.normal(0, g.rotation_noise / 4 / std::sqrt(3.0));
    }
  });
}

void Tracker::evaluate(const std::vector<ColourBlob>& observed, int layer_count, FrameEstimate& out) {
  const auto blobs = static_cast<std::uint32_t>(appearance_.size());
  const auto count = static_cast<std::uint32_t>(particles_.size());
  if (evaluator_.particleCount() != count || evaluator_.blobCount() != blobs) evaluator_.resize(count, blobs);
  double observed_weight = 0;
  for (const ColourBlob& g : observed) observed_weight += g.weight;
  for (std::uint32_t b = 0; b < blobs; ++b) {
    evaluator_.observedBlobs()[b] = particle_kl::packObservedBlob({observed[b].shape, observed[b].weight / observed_weight});
  }
  for (int layer = 0; layer < layer_count; ++layer) {
    parallelFor(count, [&](std::size_t begin, std::size_t end) {
      std::vector<Blob> shapes(blobs);
      for (std::size_t p = begin; p < end; ++p) {
        appearance_.placeShapes(body::forwardKinematics(subject_, propagator_.pose(particles_[p])), shapes);
        for (std::uint32_t b = 0; b < blobs; ++b) {
          evaluator_.modelBlob(static_cast<std::uint32_t>(p), b) = particle_kl::packModelBlob(shapes[b]);
        }
      }
    });
    const std::span<const float> divergences = evaluator_.run();
    out.evaluations += count;
    const bool last = layer + 1 == layer_count;
    // Annealing layers keep half the particles alive (Deutscher et al.'s α = 0.5).
    temperedWeights(divergences, last ? options_.survival : 0.5, options_.max_beta, weights_);
    if (!last) {
      resample();
      const double shrink = std::pow(0.5, layer + 1);
      const std::uint64_t seed = static_cast<std::uint64_t>(rng_.uniform() * 9.007199254740992e15);
      const int joints = static_cast<int>(subject_.dofs().size());
      for (std::size_t p = 0; p < particles_.size(); ++p) {
        Rng rng = particleRng(seed, p);
        for (int j = 0; j < joints; ++j) particles_[p].feature[j] += rng.normal(0, options_.diffusion * shrink);
        for (int i = 0; i < 3; ++i) particles_[p].global[i] += rng.normal(0, options_.propagation.position_noise * shrink / 2);
        particles_[p].global[3] += rng.normal(0, options_.propagation.rotation_noise * shrink / 2);
      }
    }
  }
}

void Tracker::estimate(FrameEstimate& out) {
  const int size = subject_.poseSize();
  Eigen::VectorXd mean = Eigen::VectorXd::Zero(size);
  double yaw_sin = 0, yaw_cos = 0;
  std::size_t heaviest = 0;
  for (std::size_t p = 0; p < particles_.size(); ++p) {
    const Eigen::VectorXd pose = propagator_.pose(particles_[p]);
    mean += weights_[p] * pose;
    yaw_sin += weights_[p] * std::sin(pose[3]);
    yaw_cos += weights_[p] * std::cos(pose[3]);
    if (weights_[p] > weights_[heaviest]) heaviest = p;
  }
  mean[3] = std::atan2(yaw_sin, yaw_cos);
  out.pose = mean;
  out.cluster = particles_[heaviest].cluster;
  out.state = particles_[heaviest].state;
  out.effective_particles = effectiveSampleSize(weights_);
  last_pose_ = mean;
  last_cluster_ = out.cluster;
  last_state_ = out.state;
}

void Tracker::resample() {
  const std::vector<int> picks = systematicResample(weights_, static_cast<int>(particles_.size()), rng_);
  std::vector<Particle> next;
  next.reserve(picks.size());
  for (const int i : picks) next.push_back(particles_[i]);
  particles_ = std::move(next);
  weights_.assign(particles_.size(), 1.0 / static_cast<double>(particles_.size()));
}

void Tracker::learnAppearance() {
  constexpr int kRounds = 3;  // a split settles in one more round; more would only shuffle
  for (int round = 0; round < kRounds; ++round) {
    std::vector<std::vector<body::SegmentFrame>> frames;
    std::vector<std::vector<ColourBlob>> fits;
    for (std::size_t f = 0; f < learning_voxels_.size(); ++f) {
      loadVoxels(learning_voxels_[f]);
      frames.push_back(body::forwardKinematics(subject_, learning_poses_[f]));
      fits.push_back(fitFrom({learning_poses_[f]}).blobs);
    }
    const int changes = appearance_.learn(subject_, frames, fits);
    spdlog::info("appearance: round {}: {} blobs, {} split or merged", round + 1, appearance_.size(), changes);
    if (changes == 0) break;
  }
  learning_voxels_.clear();
  learning_poses_.clear();
}

FrameEstimate Tracker::step(const Voxels& voxels) {
  FrameEstimate out;
  out.voxels = static_cast<int>(voxels.size());
  const int frame = frame_++;
  const double hull_volume = static_cast<double>(voxels.size()) * std::pow(options_.voxel, 3);
  if (static_cast<int>(voxels.size()) < options_.min_voxels || hull_volume > options_.max_hull_volume) {
    if (tracking_) spdlog::info("frame {}: lost ({} voxels, {:.2f} m³: no body to fit)", frame, voxels.size(), hull_volume);
    out.lost = true;
    out.pose = last_pose_;
    tracking_ = false;
    return out;
  }
  Stopwatch watch;
  loadVoxels(voxels);
  const double single = singleGaussianLogLikelihood(voxels);
  if (tracking_) {
    propagateAll();
    out.timings.push_back({"propagate", watch.lap() * 1e3});
    std::vector<Eigen::VectorXd> poses = {last_pose_};
    if (options_.filter == FilterKind::kVlmm) {
      for (const int k : propagator_.predictedClusters(last_state_, last_cluster_, options_.hypotheses - 1))
        poses.push_back(propagator_.clusterPose(k, last_pose_.head<6>()));
    }
    const Fit fit = fitFrom(poses);
    out.observed = fit.blobs;
    out.log_likelihood = fit.log_likelihood;
    out.fit_gain = fit.log_likelihood - single;
    out.timings.push_back({"blob_em", watch.lap() * 1e3});
    if (out.fit_gain < options_.lost_gain) {
      out.lost = true;
      spdlog::info("frame {}: lost (blob fit gain {:.3f} nats/voxel < {:.3f}); searching every cluster", frame,
                out.fit_gain, options_.lost_gain);
    }
  }
  if (!tracking_ || out.lost) {
    search(voxels, out);
    out.fit_gain = out.log_likelihood - single;
    out.timings.push_back({"search", watch.lap() * 1e3});
    if (out.fit_gain < options_.lost_gain) {
      out.lost = true;
      tracking_ = false;
      out.pose = last_pose_;
      return out;
    }
    out.recovered = ever_tracked_;
    if (out.recovered) spdlog::info("frame {}: recovered (blob fit gain {:.3f} nats/voxel)", frame, out.fit_gain);
  }
  evaluate(out.observed, options_.filter == FilterKind::kAnnealed ? options_.layers : 1, out);
  out.timings.push_back({"evaluate", watch.lap() * 1e3});
  estimate(out);
  resample();
  out.timings.push_back({"resample", watch.lap() * 1e3});
  tracking_ = ever_tracked_ = true;
  if (options_.appearance_frames > 0 && !appearance_.learned()) {
    learning_voxels_.push_back(voxels);
    learning_poses_.push_back(out.pose);
    if (static_cast<int>(learning_voxels_.size()) >= options_.appearance_frames) {
      learnAppearance();
      out.timings.push_back({"appearance", watch.lap() * 1e3});
    }
  }
  return out;
}

}  // namespace pirouette::tracking
