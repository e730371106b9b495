#include "app/track_session.h"

#include <fstream>

#include <spdlog/spdlog.h>

#include "body/kinematics.h"
#include "app/frame_range.h"
#include "core/error.h"
#include "core/progress.h"
#include "core/timer.h"

namespace pirouette::app {
namespace {

Eigen::Vector3d vector3(const nlohmann::json& j) { return {j.at(0).get<double>(), j.at(1).get<double>(), j.at(2).get<double>()}; }

}  // namespace

tracking::Voxels voxelsOf(const carve::CarveGrid& grid, const carve::CarveResult& hull) {
  tracking::Voxels voxels;
  voxels.positions.reserve(hull.voxels.size());
  voxels.colours.reserve(hull.voxels.size());
  for (const carve::Voxel& v : hull.voxels) {
    voxels.positions.push_back(grid.centre(v.cell).cast<float>());
    voxels.colours.push_back(Eigen::Vector3f(v.colour & 255, (v.colour >> 8) & 255, (v.colour >> 16) & 255) / 255.0f);
  }
  voxels.dark_cameras = hull.dark_cameras;
  return voxels;
}

int defaultParticles(tracking::FilterKind filter) {
  return filter == tracking::FilterKind::kCondensation ? 5000 : 1000;
}

body::BodyModel subjectOf(const io::Sequence& sequence) {
  body::BodyModel subject = body::BodyModel::builtin();
  const auto meta = sequence.folder() / "meta.json";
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

TrackSession::TrackSession(const GlobalOptions& global, const TrackSessionOptions& options)
    : sequence_(io::Sequence::open(options.sequence)),
      observation_(carve::observe(sequence_, options.tracker.observation.voxel, carve::parseForegroundSource(options.foreground))),
      backend_(openBackend(global)),
      carver_(carve::createVoxelCarver(backend_)),
      fitter_(blob_em::createBlobFitter(backend_)),
      evaluator_(particle_kl::createParticleKl(backend_)),
      model_(motion::loadMotionModel(options.model)) {
  body::BodyModel subject = subjectOf(sequence_);
  vision::AppearanceModel appearance = options.appearance.empty() ? vision::AppearanceModel::fromLayout(subject)
                                                                 : vision::AppearanceModel::load(options.appearance, subject);
  points_ = io::groundTruthPoints(subject);
  tracker_ = std::make_unique<tracking::Tracker>(std::move(subject), model_, std::move(appearance), *fitter_, *evaluator_,
                                                 options.tracker);
  run_.filter = tracking::toString(options.tracker.filter);
  run_.fps = sequence_.fps();
  run_.provenance = {{"sequence", options.sequence},
                     {"model", options.model},
                     {"appearance", options.appearance.empty() ? "learned" : options.appearance},
                     {"particles", options.tracker.particles},
                     {"voxel_m", options.tracker.observation.voxel},
                     {"foreground", observation_.foreground},
                     {"seed", options.tracker.seed},
                     {"backend", backend_.describe()}};
}

std::vector<std::string> TrackSession::jointNames() const {
  std::vector<std::string> names;
  for (const auto& [name, point] : points_) names.push_back(name);
  return names;
}

io::TrackFrame TrackSession::track(int frame) {
  Stopwatch watch;
  const carve::CarveResult hull = carve::carveFrame(*carver_, sequence_, observation_, frame);
  if (hull.overflow) spdlog::warn("frame {}: the hull overflowed its buffers; tracking on what it kept", frame);
  voxels_ = voxelsOf(observation_.grid, hull);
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
  out.lost = estimate.lost;
  out.recovered = estimate.recovered;
  out.effective_particles = estimate.effective_particles;
  out.particle_evaluations = estimate.evaluations;
  out.voxels = estimate.voxels;
  out.timings.push_back({"hull", hull_ms});
  for (const StageTiming& t : estimate.timings) out.timings.push_back(t);
  out.frame_ms = hull_ms + watch.seconds() * 1e3;
  return out;
}

TrackSummary trackInto(TrackSession& session, const std::string& frames, const std::filesystem::path& out, bool force) {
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
    progress.update(frame - first + 1);
  }
  writer.finish();
  session.tracker().appearance().save(out / "appearance.txt", session.tracker().subject());
  summary.frames = end - first;
  summary.particle_evals = static_cast<double>(evaluations) / summary.frames;
  summary.fps = summary.frames / watch.seconds();
  summary.backend = session.backendName();
  return summary;
}

}  // namespace pirouette::app
