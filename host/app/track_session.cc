#include "app/track_session.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <thread>

#include <spdlog/spdlog.h>

#include "body/kinematics.h"
#include "app/frame_range.h"
#include "core/error.h"
#include "core/progress.h"
#include "core/timer.h"

namespace pirouette::app {
namespace {

Eigen::Vector3d vector3(const nlohmann::json& j) { return {j.at(0).get<double>(), j.at(1).get<double>(), j.at(2).get<double>()}; }

// What carve::observe decides for a sequence, for cameras whose backgrounds were learned live.
carve::Observation liveObservation(const io::Calibration& calibration, double voxel, LiveInput& live) {
  carve::Observation observation;
  observation.volume = carve::carvedVolume(calibration.cameras, calibration.volume);
  observation.grid = carve::CarveGrid::fit(observation.volume, voxel);
  observation.foreground = std::move(live.foreground);
  observation.backgrounds = std::move(live.backgrounds);
  return observation;
}

}  // namespace

tracking::Voxels voxelsOf(const carve::CarveGrid& grid, const carve::CarveResult& hull, const std::vector<vision::Camera>& cameras) {
  tracking::Voxels voxels;
  voxels.positions.reserve(hull.voxels.size());
  voxels.colours.reserve(hull.voxels.size());
  for (const carve::Voxel& v : hull.voxels) {
    voxels.positions.push_back(grid.centre(v.cell).cast<float>());
    voxels.colours.push_back(Eigen::Vector3f(v.colour & 255, (v.colour >> 8) & 255, (v.colour >> 16) & 255) / 255.0f);
  }
  voxels.dark_cameras = hull.dark_cameras;
  for (const vision::Camera& camera : cameras) voxels.camera_centres.push_back(camera.centre().cast<float>());
  return voxels;
}

int defaultParticles(tracking::FilterKind filter) {
  return filter == tracking::FilterKind::kCondensation ? 5000 : 1000;
}

body::BodyModel subjectOf(const std::filesystem::path& folder) {
  body::BodyModel subject = body::BodyModel::builtin();
  const auto meta = folder / "meta.json";
  std::ifstream in(meta);
  if (!in) return subject;
  try {
    const nlohmann::json json = nlohmann::json::parse(in);
    if (!json.contains("subject")) return subject;
    for (const nlohmann::json& segment : json.at("subject").at("segments")) {
      const int s = subject.findSegment(segment.at("name").get<std::string>());
      if (s < 0) throw Error(fmt::format("{}: subject segment '{}' is not in the body model", meta.string(),
                                         segment.at("name").get<std::string>()));
      subject.setSegmentGeometry(s, vector3(segment.at("joint_offset")), vector3(segment.at("bone")));
    }
    spdlog::info("subject proportions from {}", meta.string());
  } catch (const nlohmann::json::exception& e) {
    throw Error(fmt::format("{}: {}", meta.string(), e.what()));
  }
  return subject;
}

TrackSession::TrackSession(const GlobalOptions& global, const TrackSessionOptions& options, std::optional<LiveInput> live)
    : sequence_(live ? std::nullopt : std::optional<io::Sequence>(io::Sequence::open(options.sequence))),
      calibration_(live ? std::move(live->calibration) : io::calibrationOf(*sequence_)),
      observation_(live ? liveObservation(calibration_, options.tracker.observation.voxel, *live)
                        : carve::observe(*sequence_, options.tracker.observation.voxel, carve::parseForegroundSource(options.foreground))),
      backend_(openBackend(global)),
      carver_(carve::createVoxelCarver(backend_)),
      fitter_(blob_em::createBlobFitter(backend_)),
      evaluator_(particle_kl::createParticleKl(backend_)),
      model_(motion::loadMotionModel(options.model)) {
  observation_.follow = options.follow;
  hull_.emplace(*carver_, calibration_.cameras, observation_);
  body::BodyModel subject = subjectOf(calibration_.folder);
  vision::AppearanceModel appearance = options.appearance.empty() ? vision::AppearanceModel::fromLayout(subject)
                                                                 : vision::AppearanceModel::load(options.appearance, subject);
  points_ = io::groundTruthPoints(subject);
  tracker_ = std::make_unique<tracking::Tracker>(std::move(subject), model_, std::move(appearance), *fitter_, *evaluator_,
                                                 options.tracker);
  run_.filter = tracking::toString(options.tracker.filter);
  run_.fps = calibration_.fps;
  run_.provenance = {{live ? "calibration" : "sequence", live ? calibration_.folder.string() : options.sequence},
                     {"model", options.model},
                     {"appearance", options.appearance.empty() ? "learned" : options.appearance},
                     {"particles", options.tracker.particles},
                     {"voxel_m", options.tracker.observation.voxel},
                     {"follow_m", options.follow},
                     {"foreground", observation_.foreground},
                     {"seed", options.tracker.seed},
                     {"backend", backend_.describe()}};
}

std::vector<std::string> TrackSession::jointNames() const {
  std::vector<std::string> names;
  for (const auto& [name, point] : points_) names.push_back(name);
  return names;
}

const io::Sequence& TrackSession::sequence() const {
  if (!sequence_) throw Error("a live tracking session has no recorded sequence");
  return *sequence_;
}

io::TrackFrame TrackSession::track(int frame) {
  Stopwatch watch;
  return estimate(frame, hull_->carveFrame(sequence(), frame), watch);
}

// A live frame set: its images carved in memory (live frames have backgrounds, never silhouettes).
io::TrackFrame TrackSession::track(int frame, const std::vector<cv::Mat>& images) {
  Stopwatch watch;
  return estimate(frame, hull_->carve(images), watch);
}

io::TrackFrame TrackSession::estimate(int frame, const carve::CarveResult& hull, Stopwatch& watch) {
  if (hull.overflow) spdlog::warn("frame {}: the hull overflowed its buffers; tracking on what it kept", frame);
  voxels_ = voxelsOf(observation_.grid, hull, calibration_.cameras);
  const double hull_ms = watch.lap() * 1e3;
  const tracking::FrameEstimate estimate = tracker_->step(voxels_);
  io::TrackFrame out;
  out.frame = frame;
  out.pose = estimate.pose;
  const auto frames = body::forwardKinematics(tracker_->subject(), estimate.pose);
  for (const auto& [name, point] : points_) out.joints.push_back(body::pointPosition(frames, point));
  out.cluster = estimate.cluster;
  out.vlmm_state = estimate.state;
  out.log_likelihood = estimate.log_likelihood;
  out.fit_gain = estimate.fit_gain;
  out.divergence = estimate.divergence;
  out.lost = estimate.lost;
  out.recovered = estimate.recovered;
  out.effective_particles = estimate.effective_particles;
  out.particle_evaluations = estimate.evaluations;
  out.voxels = estimate.voxels;
  out.observed = estimate.observed;
  out.timings.push_back({"hull", hull_ms});
  for (const StageTiming& t : estimate.timings) out.timings.push_back(t);
  out.frame_ms = hull_ms + watch.seconds() * 1e3;
  return out;
}

TrackSummary trackInto(TrackSession& session, const std::string& frames, const std::filesystem::path& out, bool force,
                       const FrameHook& hook) {
  const auto [first, end] = frameRange(frames, session.sequence().frameCount());
  io::TrackWriter writer(out, session.tracker().subject(), session.jointNames(), session.run(), force);
  Progress progress(fmt::format("track ({})", session.run().filter), end - first);
  const Stopwatch watch;
  TrackSummary summary;
  long long evaluations = 0;
  for (int frame = first; frame < end; ++frame) {
    const io::TrackFrame result = session.track(frame);
    writer.write(result);
    summary.lost += result.lost;
    summary.recoveries += result.recovered;
    evaluations += result.particle_evaluations;
    ++summary.frames;
    progress.update(frame - first + 1);
    if (hook) {
      std::vector<cv::Mat> images;
      for (std::size_t c = 0; c < session.sequence().cameras().size(); ++c)
        images.push_back(session.sequence().image(static_cast<int>(c), frame));
      if (!hook(result, images)) break;
    }
  }
  writer.finish();
  session.tracker().appearance().save(out / "appearance.txt", session.tracker().subject());
  summary.particle_evals = static_cast<double>(evaluations) / summary.frames;
  summary.fps = summary.frames / watch.seconds();
  summary.backend = session.backendName();
  return summary;
}

namespace {

// The nearest-rank quantile q of `values` (sorted in place); 0 when there are none.
double quantile(std::vector<double>& values, double q) {
  if (values.empty()) return 0;
  std::sort(values.begin(), values.end());
  const auto rank = static_cast<std::size_t>(std::ceil(q * values.size()));
  return values[std::clamp<std::size_t>(rank, 1, values.size()) - 1];
}

}  // namespace

LiveSummary trackLiveInto(TrackSession& session, io::FrameSync& sync, const LiveTrackOptions& options) {
  io::TrackRun run = session.run();
  run.provenance.update(options.provenance);
  io::TrackWriter writer(options.out, session.tracker().subject(), session.jointNames(), run, options.force);
  const Stopwatch watch;
  LiveSummary summary;
  long long evaluations = 0;
  std::vector<double> latencies;
  while (!options.stop->load()) {
    // A short wait, so that a stop is seen while no frame set comes.
    std::optional<io::FrameSet> set = sync.pop(std::chrono::milliseconds(100));
    if (!set) {
      if (sync.finished()) break;
      continue;
    }
    const io::TrackFrame result = session.track(static_cast<int>(set->index), set->images);
    if (options.throttle_ms > 0) std::this_thread::sleep_for(std::chrono::milliseconds(options.throttle_ms));
    const std::string line = writer.write(result);
    if (options.stream) options.stream->send(line);
    latencies.push_back(std::chrono::duration<double, std::milli>(io::LiveClock::now() - set->grabbed).count());
    summary.lost += result.lost;
    summary.recoveries += result.recovered;
    evaluations += result.particle_evaluations;
    ++summary.frames;
    if (options.hook && !options.hook(result, set->images)) break;
  }
  summary.ended = options.stop->load() ? "interrupted" : sync.endReason();
  writer.finish();
  session.tracker().appearance().save(options.out / "appearance.txt", session.tracker().subject());
  summary.particle_evals = summary.frames > 0 ? static_cast<double>(evaluations) / summary.frames : 0;
  summary.fps = summary.frames / watch.seconds();
  summary.backend = session.backendName();
  summary.dropped = sync.dropped();
  summary.latency_median_ms = quantile(latencies, 0.5);
  summary.latency_p95_ms = quantile(latencies, 0.95);
  return summary;
}

void addCoarseFitOptions(CLI::App* command, int& coarse_stride, int& coarse_iterations) {
  command
      ->add_option("--coarse-stride", coarse_stride,
                   "Blob EM per frame: the chosen start's iterations before --coarse-iterations fit every K-th voxel (weight K), "
                   "the rest every voxel (1: every voxel)")
      ->check(CLI::Range(1, 16))
      ->capture_default_str();
  command
      ->add_option("--coarse-iterations", coarse_iterations,
                   "Blob EM per frame: the chosen start's iterations before this one (never the last) fit every --coarse-stride-th voxel")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
}

void addRefineOptions(CLI::App* command, tracking::RefineOptions& refine) {
  command
      ->add_option("--ghost-sigma", refine.ghost_sigma,
                   "Articulated EM: a voxel outside every blob's K-sigma shell that every camera sees a blob's shell behind or in "
                   "front of is a ghost of the pose's own hull and pulls no blob (0: every voxel is the body's)")
      ->check(CLI::Range(0.0, 10.0))
      ->capture_default_str();
  command
      ->add_option("--silhouette-weight", refine.silhouette_weight,
                   "Articulated EM, the limb search and a search's ranking score a pose by L less this times the share of the "
                   "cameras' rays through the hull that pass no blob (0: by L alone)")
      ->check(CLI::Range(0.0, 100.0))
      ->capture_default_str();
  command
      ->add_option("--silhouette-sigma", refine.silhouette_sigma, "A ray through the hull passes a blob when it comes within this many sigma of it")
      ->check(CLI::Range(0.5, 10.0))
      ->capture_default_str();
  command
      ->add_option("--silhouette-pull", refine.silhouette_pull,
                   "Articulated EM: each ray that passes no blob pulls the blob it passes nearest toward it, with this weight against "
                   "a voxel's (0: rays only score)")
      ->check(CLI::Range(0.0, 100.0))
      ->capture_default_str();
}

void addPropagationOptions(CLI::App* command, tracking::PropagationOptions& propagation) {
  command->add_option("--attenuation", propagation.attenuation, "VLMM filter: λ of eq. 3, the share of a cluster's spread its noise has")
      ->check(CLI::Range(0.0, 10.0))
      ->capture_default_str();
  command
      ->add_option("--density-exponent", propagation.density_exponent,
                   "VLMM filter: the exponent on N(X; μ_k, Σ_k) in eq. 2 (1: the paper; toward 0 the VLMM's prediction chooses the "
                   "next cluster)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  command
      ->add_option("--velocity-pull", propagation.velocity_pull,
                   "VLMM filter: inside a cluster the velocities move this share of the way toward the cluster's mean velocity at "
                   "the particle's angles before eq. 3's noise (0: eq. 3 as published)")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
}

}  // namespace pirouette::app
