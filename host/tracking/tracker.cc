#include "tracking/tracker.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include <fmt/format.h>

#include "body/kinematics.h"
#include "core/error.h"
#include "core/log.h"
#include "core/parallel.h"
#include "tracking/pose_refiner.h"
#include "tracking/resample.h"

namespace pirouette::tracking {
namespace {

// A per-particle generator, so parallel propagation is deterministic for any thread count.
Rng particleRng(std::uint64_t frame_seed, std::size_t particle) {
  return Rng(frame_seed ^ (0x9E3779B97F4A7C15ull * (particle + 1)));
}

// The tracker learns its appearance at its own estimates, which may be off: EM must be free to
// move the blobs onto the body, so learning iterates as much as tracking does.
ObserverOptions observerOptions(ObserverOptions options) {
  options.learn_iterations = options.em_iterations;
  return options;
}

double wrapAngle(double a) { return std::remainder(a, 2 * M_PI); }

// Where the hypothesis' blobs are centred, weighted by the model weights.
Eigen::Vector3d blobCentroid(const std::vector<ColourBlob>& blobs) {
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  double total = 0;
  for (const ColourBlob& b : blobs) sum += b.weight * b.shape.mean, total += b.weight;
  return sum / total;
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
      observer_(subject_, std::move(appearance), fitter, observerOptions(options.observation)),
      evaluator_(evaluator),
      options_(options),
      propagator_(model, subject_, options.propagation),
      rng_(options.seed) {
  if (options_.particles < 1) throw Error("the tracker needs at least one particle");
  if (options_.hypotheses < 1) throw Error("blob EM needs at least one hypothesis");
  last_pose_ = subject_.restPose();
  for (int k = 0; k < static_cast<int>(model_.clusters.size()); ++k)
    cluster_poses_.push_back(propagator_.clusterPose(k, last_pose_.head<6>()));
}

// The best starts are cluster centres placed by the hull's centroid (and, after a false alarm,
// the tracked pose), and a centre's angles are not the subject's. Refined (pose_refiner.h),
// they stand where the voxels say, and their likelihoods — blobs held on the skeleton — rank
// them better than blob EM's scores do (on CMU 60_12 frame 0 the best score went to a start
// facing backwards, the best L to one 6° off).
int Tracker::refineBestStarts(const Voxels& voxels, std::vector<Eigen::VectorXd>& poses, std::vector<int>& order, int count) const {
  const int refined = options_.refine.rounds > 0 ? std::min<int>(count, static_cast<int>(poses.size())) : 0;
  if (refined == 0) return 0;
  const PoseRefiner refiner(subject_, refinementAppearance(), voxels, options_.refine);
  std::vector<double> likelihood(refined);
  parallelFor(refined, [&](std::size_t begin, std::size_t end) {
    for (std::size_t r = begin; r < end; ++r) poses[order[r]] = refiner.refine(poses[order[r]], &likelihood[r]);
  }, 1);
  for (int r = 0; r < refined; ++r) {
    spdlog::debug("search: start {} (heading {:.0f}°) refined to L {:.4f} nats/voxel", r, poses[order[r]][3] * 180 / M_PI, likelihood[r]);
  }
  rankByLikelihood(order, likelihood);
  // The best few then search their limbs among the cluster centres, are refined again and are
  // ranked among themselves by their new likelihoods; they stay ahead of the rest, whose
  // likelihoods are not compared with the new ones.
  const int searched = options_.limb_search ? std::min(refined, std::max(options_.search_limb_starts, 0)) : 0;
  likelihood.resize(searched);
  parallelFor(searched, [&](std::size_t begin, std::size_t end) {
    for (std::size_t r = begin; r < end; ++r)
      poses[order[r]] = refiner.refine(refiner.searchLimbs(poses[order[r]], cluster_poses_), &likelihood[r]);
  }, 1);
  rankByLikelihood(order, likelihood);
  return refined;
}

// Puts the first likelihood.size() entries of `order` in order of their likelihoods, best first
// (ties keep their order).
void Tracker::rankByLikelihood(std::vector<int>& order, const std::vector<double>& likelihood) {
  std::vector<int> by_likelihood(likelihood.size());
  std::iota(by_likelihood.begin(), by_likelihood.end(), 0);
  std::stable_sort(by_likelihood.begin(), by_likelihood.end(), [&](int a, int b) { return likelihood[a] > likelihood[b]; });
  const std::vector<int> top(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(likelihood.size()));
  for (std::size_t r = 0; r < likelihood.size(); ++r) order[r] = top[by_likelihood[r]];
}

void Tracker::search(const Voxels& voxels, const Eigen::VectorXd* tracked, FrameEstimate& out) {
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const Eigen::Vector3f& p : voxels.positions) centroid += p.cast<double>();
  centroid /= static_cast<double>(voxels.size());
  const int headings = std::max(options_.search_headings, 1);
  std::vector<Eigen::VectorXd> poses;
  std::vector<int> clusters;  // per hypothesis
  for (int k = 0; k < static_cast<int>(model_.clusters.size()); ++k) {
    for (int j = 0; j < headings; ++j) {
      Global global = Global::Zero();
      global[3] = wrapAngle(2 * M_PI * j / headings);
      Eigen::VectorXd pose = propagator_.clusterPose(k, global);
      const Eigen::Vector3d centre = blobCentroid(observer_.appearance().place(body::forwardKinematics(subject_, pose)));
      global.head<3>() = centroid - centre;
      poses.push_back(propagator_.clusterPose(k, global));
      clusters.push_back(k);
    }
  }
  std::vector<double> scores;
  // A frame lost while tracking ranks the starts on fewer voxels (ObserverOptions::
  // search_starts_stride); the first frame's search, whose lead the appearance is learned at, does not.
  BlobFit best = observer_.fit(poses, &scores, tracked != nullptr ? Detail::kRecovery : Detail::kSearch);
  std::vector<int> order(poses.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return scores[a] > scores[b]; });
  // A frame the failure test flagged while tracking: the pose the tracker had competes with the
  // best starts, refined and ranked alike, so the search's lead (the observed blobs, the most
  // particles) is never a pose that ranks below it. Needs the refinement (refine.rounds and
  // refine_starts > 0): unrefined starts are ranked by another score. (On CMU 135_04, seed 1,
  // a false alarm at frame 90 made the search lead with a pose whose right foot's tip was 1.2 m
  // off, kept for eight frames, where the tracked pose was at most 14 cm off.)
  int candidates = options_.refine_starts;
  if (tracked != nullptr && options_.refine.rounds > 0 && candidates > 0) {
    order.insert(order.begin(), static_cast<int>(poses.size()));
    poses.push_back(*tracked);
    clusters.push_back(last_cluster_);
    ++candidates;
  }
  const int refined = refineBestStarts(voxels, poses, order, candidates);
  // The observed blobs of the lead from every voxel (the search's may have been on a subset).
  if (refined > 0 || options_.observation.search_stride > 1) best = observer_.fit({poses[order[0]]}, nullptr, Detail::kFull);
  // Bias toward the best starts by rank (scale-free): weight halves every 2 ranks.
  std::vector<double> rank_scores(poses.size());
  std::vector<bool> is_refined(poses.size(), false);
  for (std::size_t r = 0; r < order.size(); ++r) {
    rank_scores[order[r]] = -0.35 * static_cast<double>(r);
    is_refined[order[r]] = static_cast<int>(r) < refined;
  }
  const std::vector<int> picks = recoveryClusters(rank_scores, options_.particles, 0.1, rng_);
  particles_.clear();
  const double heading_step = M_PI / headings;
  for (const int h : picks) {
    if (is_refined[h]) {
      particles_.push_back(propagator_.sampleAt(clusters[h], poses[h], rng_));
      continue;
    }
    Global global = poses[h].head<6>();
    for (int i = 0; i < 3; ++i) global[i] += rng_.uniform(-0.05, 0.05);
    global[3] = wrapAngle(global[3] + rng_.uniform(-heading_step, heading_step));
    particles_.push_back(propagator_.sample(clusters[h], global, rng_));
  }
  out.observed = best.blobs;
  out.log_likelihood = best.log_likelihood;
  out.fit_gain = best.gain;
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
  const auto blobs = static_cast<std::uint32_t>(appearance().size());
  const auto count = static_cast<std::uint32_t>(particles_.size());
  if (evaluator_.particleCount() != count || evaluator_.blobCount() != blobs) evaluator_.resize(count, blobs);
  double observed_weight = 0;
  for (const ColourBlob& g : observed) observed_weight += g.weight;
  for (std::uint32_t b = 0; b < blobs; ++b) {
    evaluator_.observedBlobs()[b] = particle_kl::packObservedBlob({observed[b].shape, observed[b].weight / observed_weight});
  }
  // The pass does forward kinematics and places the blobs: the body goes in once per frame (the
  // appearance may have been learned since), the particles as poses.
  evaluator_.setBody(particle_kl::packBody(subject_, appearance()));
  for (int layer = 0; layer < layer_count; ++layer) {
    parallelFor(count, [&](std::size_t begin, std::size_t end) {
      for (std::size_t p = begin; p < end; ++p) {
        evaluator_.setPose(static_cast<std::uint32_t>(p), propagator_.pose(particles_[p]));
      }
    });
    const std::span<const float> divergences = evaluator_.runPosed();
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

void Tracker::estimate(const Voxels& voxels, FrameEstimate& out) {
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
  if (options_.refine_estimate) {
    const PoseRefiner refiner(subject_, refinementAppearance(), voxels, options_.refine);
    if (options_.limb_search) mean = refiner.searchLimbs(mean, limbCandidates());
    mean = refiner.refine(mean);
  }
  out.pose = mean;
  out.cluster = particles_[heaviest].cluster;
  out.state = particles_[heaviest].state;
  out.effective_particles = effectiveSampleSize(weights_);
  last_pose_ = mean;
  last_cluster_ = out.cluster;
  last_state_ = out.state;
}

std::vector<Eigen::VectorXd> Tracker::limbCandidates() const {
  std::vector<Eigen::VectorXd> candidates = cluster_poses_;
  std::vector<std::size_t> order(particles_.size());
  std::iota(order.begin(), order.end(), 0);
  const auto heaviest = std::min<std::size_t>(order.size(), std::max(options_.limb_particles, 0));
  std::partial_sort(order.begin(), order.begin() + heaviest, order.end(), [&](std::size_t a, std::size_t b) {
    return weights_[a] > weights_[b] || (weights_[a] == weights_[b] && a < b);  // ties by index: the same picks every run
  });
  for (std::size_t c = 0; c < heaviest; ++c) candidates.push_back(propagator_.pose(particles_[order[c]]));
  return candidates;
}

void Tracker::moveToEstimate(const Eigen::VectorXd& pose) {
  if (options_.estimate_share <= 0) return;
  const auto every = static_cast<std::size_t>(std::max(1.0, std::round(1 / options_.estimate_share)));
  const int joints = static_cast<int>(subject_.dofs().size());
  // After resampling the particles are in no order, so every k-th is a fair draw.
  for (std::size_t p = 0; p < particles_.size(); p += every) {
    particles_[p].global = pose.head<6>();
    particles_[p].feature.head(joints) = pose.tail(joints);
  }
}

void Tracker::resample() {
  const std::vector<int> picks = systematicResample(weights_, static_cast<int>(particles_.size()), rng_);
  std::vector<Particle> next;
  next.reserve(picks.size());
  for (const int i : picks) next.push_back(particles_[i]);
  particles_ = std::move(next);
  weights_.assign(particles_.size(), 1.0 / static_cast<double>(particles_.size()));
}

FrameEstimate Tracker::step(const Voxels& voxels) {
  FrameEstimate out;
  out.voxels = static_cast<int>(voxels.size());
  const int frame = frame_++;
  if (const Presence presence = observer_.load(voxels); presence != Presence::kBody) {
    if (tracking_) {
      std::string why = fmt::format("{} voxels: {}", voxels.size(), toString(presence));
      for (const std::string& camera : voxels.dark_cameras) why += " " + camera;
      spdlog::info("frame {}: lost ({})", frame, why);
    }
    out.lost = true;
    out.pose = last_pose_;
    tracking_ = false;
    return out;
  }
  Stopwatch watch;
  if (tracking_) {
    propagateAll();
    out.timings.push_back({"propagate", watch.lap() * 1e3});
    std::vector<Eigen::VectorXd> poses = {last_pose_};
    if (options_.filter == FilterKind::kVlmm) {
      for (const int k : propagator_.predictedClusters(last_state_, last_cluster_, options_.hypotheses - 1))
        poses.push_back(propagator_.clusterPose(k, last_pose_.head<6>()));
    }
    const BlobFit fit = observer_.fit(poses);
    out.observed = fit.blobs;
    out.log_likelihood = fit.log_likelihood;
    out.fit_gain = fit.gain;
    out.divergence = fit.divergence;
    out.timings.push_back({"blob_em", watch.lap() * 1e3});
    if (const std::string reason = observer_.lostReason(fit); !reason.empty()) {
      out.lost = true;
      spdlog::info("frame {}: lost ({}); searching every cluster", frame, reason);
    }
  }
  if (!tracking_ || out.lost) {
    search(voxels, tracking_ ? &last_pose_ : nullptr, out);
    out.timings.push_back({"search", watch.lap() * 1e3});
    if (out.fit_gain < options_.observation.lost_gain) {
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
  estimate(voxels, out);
  out.timings.push_back({"estimate", watch.lap() * 1e3});  // the weighted mean and its refinement
  resample();
  if (options_.refine_estimate) moveToEstimate(out.pose);
  out.timings.push_back({"resample", watch.lap() * 1e3});
  tracking_ = ever_tracked_ = true;
  if (options_.appearance_frames > 0 && !appearance().learned()) {
    learning_voxels_.push_back(voxels);
    learning_poses_.push_back(out.pose);
    if (static_cast<int>(learning_voxels_.size()) >= options_.appearance_frames) {
      observer_.learnAppearance(learning_voxels_, learning_poses_);
      learning_voxels_.clear();
      learning_poses_.clear();
      out.timings.push_back({"appearance", watch.lap() * 1e3});
    }
  }
  return out;
}

}  // namespace pirouette::tracking
