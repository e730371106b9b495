#include "body/retarget.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Cholesky>
#include <fmt/format.h>

#include "body/kinematics.h"
#include "body/point_fit.h"
#include "core/error.h"
#include "core/random.h"
#include "core/tree.h"

namespace pirouette::body {
namespace {

// BVH files we write are Y up: file = kFileFromWorld · world.
const Eigen::Matrix3d kWorldFromFile = (Eigen::Matrix3d() << 1, 0, 0, 0, 0, -1, 0, 1, 0).finished();
constexpr double kCentimetresPerMetre = 100.0;

struct MappedPoint {
  int joint = 0;
  bool end_site = false;
};

std::vector<Eigen::Vector3d> mappedPositions(const BvhMotion& motion, const std::vector<Eigen::Isometry3d>& global,
                                             const std::vector<MappedPoint>& mapped, const Eigen::Matrix3d& axes,
                                             double units) {
  std::vector<Eigen::Vector3d> out;
  out.reserve(mapped.size());
  for (const MappedPoint& m : mapped) {
    const Eigen::Vector3d p = m.end_site ? Eigen::Vector3d(global[m.joint] * *motion.joints[m.joint].end_site)
                                         : Eigen::Vector3d(global[m.joint].translation());
    out.push_back(units * (axes * p));
  }
  return out;
}

std::vector<MappedPoint> resolve(const BvhMotion& motion, const SkeletonMap& map) {
  std::vector<MappedPoint> mapped;
  for (const PointMapping& p : map.points) {
    const int joint = motion.findJoint(p.bvh_joint);
    if (joint < 0) throw Error(fmt::format("skeleton '{}': the file has no joint '{}'", map.name, p.bvh_joint));
    if (p.end_site && !motion.joints[joint].end_site) {
      throw Error(fmt::format("skeleton '{}': joint '{}' has no End Site", map.name, p.bvh_joint));
    }
    mapped.push_back({joint, p.end_site});
  }
  return mapped;
}

int mapIndex(const SkeletonMap& map, const std::string& point) {
  for (std::size_t i = 0; i < map.points.size(); ++i) {
    if (map.points[i].model_point == point) return static_cast<int>(i);
  }
  return -1;
}

// A first guess for a frame with no predecessor: the root at the pelvis target, facing the
// way the hips say (the model's left is +X at yaw 0), every joint at rest.
Eigen::VectorXd initialPose(const BodyModel& model, const SkeletonMap& map, const std::vector<Eigen::Vector3d>& targets) {
  Eigen::VectorXd q = model.restPose();
  q.head<3>() = targets[mapIndex(map, "pelvis")];
  const int left = mapIndex(map, "l_thigh"), right = mapIndex(map, "r_thigh");
  if (left >= 0 && right >= 0) {
    const Eigen::Vector3d across = targets[left] - targets[right];
    q[3] = std::atan2(across.y(), across.x());
  }
  return q;
}

// A fit with no usable previous frame (the first, or after a warm start got stuck). First the
// root and spine are fitted to the torso's points alone (the limbs cannot pull the body round
// into a wrong turn there), then everything, then again from joint angles drawn at random
// within their bounds (seeded: deterministic); the best fit is kept.
class ColdFitter {
 public:
  ColdFitter(const BodyModel& model, const SkeletonMap& map, const std::vector<ModelPoint>& points)
      : model_(model), map_(map), full_(model, points), torso_(model, torsoPoints(map, model, torso_index_)) {}

  Eigen::VectorXd fit(const std::vector<Eigen::Vector3d>& targets, int restarts, std::uint64_t seed) const {
    std::vector<Eigen::Vector3d> torso_targets;
    for (const int i : torso_index_) torso_targets.push_back(targets[i]);
    const Eigen::VectorXd torso = torso_.solve(initialPose(model_, map_, targets), torso_targets, 100);
    Eigen::VectorXd best = full_.solve(torso, targets, 300);
    double best_cost = full_.residual(best, targets).squaredNorm();
    Rng rng(seed);
    for (int attempt = 0; attempt < restarts; ++attempt) {
      Eigen::VectorXd start = torso;
      for (std::size_t d = 0; d < model_.dofs().size(); ++d) {
        start[kRootDofs + d] = rng.uniform(model_.dofs()[d].min, model_.dofs()[d].max);
      }
      const Eigen::VectorXd candidate = full_.solve(start, targets, 300);
      const double cost = full_.residual(candidate, targets).squaredNorm();
      if (cost < best_cost) {
        best = candidate;
        best_cost = cost;
      }
    }
    return best;
  }

 private:
  static std::vector<ModelPoint> torsoPoints(const SkeletonMap& map, const BodyModel& model, std::vector<int>& index) {
    std::vector<ModelPoint> points;
    for (const char* name : {"pelvis", "abdomen", "chest", "head", "l_thigh", "r_thigh", "l_upper_arm", "r_upper_arm"}) {
      const int i = mapIndex(map, name);
      if (i < 0) continue;
      index.push_back(i);
      points.push_back(model.point(name));
    }
    return points;
  }

  const BodyModel& model_;
  const SkeletonMap& map_;
  std::vector<int> torso_index_;  // before torso_: filled while torso_ is built
  PointFitter full_;
  PointFitter torso_;
};

// Linear interpolation of the mapped points at fractional source frame u.
std::vector<Eigen::Vector3d> targetsAt(const BvhMotion& motion, const std::vector<MappedPoint>& mapped,
                                       const Eigen::Matrix3d& axes, double units, double u) {
  const int f0 = std::clamp(static_cast<int>(std::floor(u)), 0, motion.frameCount() - 1);
  const int f1 = std::min(f0 + 1, motion.frameCount() - 1);
  const double w = std::clamp(u - f0, 0.0, 1.0);
  auto a = mappedPositions(motion, bvhGlobalTransforms(motion, f0), mapped, axes, units);
  if (w == 0.0 || f1 == f0) return a;
  const auto b = mappedPositions(motion, bvhGlobalTransforms(motion, f1), mapped, axes, units);
  for (std::size_t i = 0; i < a.size(); ++i) a[i] = (1 - w) * a[i] + w * b[i];
  return a;
}

// Z-X-Y Euler angles (degrees) of R = Rz(a)·Rx(b)·Ry(c), b in [−90°, 90°].
Eigen::Vector3d eulerZxy(const Eigen::Matrix3d& r) {
  const double b = std::asin(std::clamp(r(2, 1), -1.0, 1.0));
  const double a = std::atan2(-r(0, 1), r(1, 1));
  const double c = std::atan2(-r(2, 0), r(2, 2));
  return Eigen::Vector3d(a, b, c) * 180.0 / M_PI;
}

// The rest skeleton as the take uses it: channels that never change (CMU's collars, buttocks
// and fingers hold constant non-zero rotations) keep their value, every other channel is 0.
std::vector<double> restChannels(const BvhMotion& motion) {
  std::vector<double> rest(motion.channel_count, 0.0);
  if (motion.frameCount() == 0) return rest;
  const auto first = motion.frame(0);
  for (int c = 0; c < motion.channel_count; ++c) {
    bool constant = true;
    for (int f = 1; f < motion.frameCount() && constant; ++f) constant = motion.frame(f)[c] == first[c];
    if (constant) rest[c] = first[c];
  }
  return rest;
}

}  // namespace

BodyModel subjectModel(const BvhMotion& motion, const BodyModel& model, const SkeletonMap& map, double units) {
  const auto mapped = resolve(motion, map);
  const auto rest = mappedPositions(motion, bvhGlobalTransforms(motion, restChannels(motion)), mapped, map.axes, units);
  BodyModel subject = model;
  const auto& segments = model.segments();
  auto restOf = [&](const std::string& point) -> const Eigen::Vector3d& {
    const int i = mapIndex(map, point);
    if (i < 0) throw Error(fmt::format("skeleton '{}' maps no point to '{}'", map.name, point));
    return rest[i];
  };
  for (std::size_t s = 0; s < segments.size(); ++s) {
    const Segment& segment = segments[s];
    const Eigen::Vector3d joint = restOf(segment.name);
    const Eigen::Vector3d offset = segment.parent < 0 ? segment.joint_offset : joint - restOf(segments[segment.parent].name);
    // The bone runs to the segment's mapped end, else to its first child's joint.
    Eigen::Vector3d bone = segment.bone;
    if (mapIndex(map, segment.name + ".end") >= 0) {
      bone = restOf(segment.name + ".end") - joint;
    } else {
      for (std::size_t c = s + 1; c < segments.size(); ++c) {
        if (segments[c].parent == static_cast<int>(s)) {
          bone = restOf(segments[c].name) - joint;
          break;
        }
      }
    }
    subject.setSegmentGeometry(static_cast<int>(s), offset, bone);
  }
  return subject;
}

namespace {

constexpr int kFirstFrameRestarts = 12;
constexpr int kRetryRestarts = 4;
constexpr double kRetryMargin = 0.005;  // m RMS
constexpr double kPoorFit = 0.02;       // m RMS

// RMS distance per point of a stacked 3-D residual.
double rms(const Eigen::VectorXd& residual) { return std::sqrt(3.0 * residual.squaredNorm() / residual.size()); }

}  // namespace

Retargeted retarget(const BvhMotion& motion, const BodyModel& model, const RetargetOptions& options) {
  if (motion.frameCount() == 0) throw Error("the take has no frames");
  const SkeletonMap& map = options.map ? *options.map : SkeletonMap::detectFor(motion);
  const double units = options.units.value_or(detectUnits(motion, map));
  Retargeted out{.subject = subjectModel(motion, model, map, units), .convention = map.name, .units = units};
  const double source_fps = 1.0 / motion.frame_time;
  out.fps = options.fps.value_or(source_fps);
  if (!(out.fps > 0)) throw Error("output fps must be > 0");
  for (const PointMapping& p : map.points) {
    out.points.push_back(out.subject.point(p.model_point));
    out.point_names.push_back(p.model_point);
  }

  const auto mapped = resolve(motion, map);
  const PointFitter solver(out.subject, out.points);
  const ColdFitter cold_fitter(out.subject, map, out.points);
  const int start = std::clamp(options.start_frame, 0, motion.frameCount() - 1);
  const double last = motion.frameCount() - 1 - start;  // in source frames
  // A thousandth of a frame of slack: Frame Time is printed rounded (1/30 s as 0.033333).
  const int frames = static_cast<int>(std::floor(last / source_fps * out.fps + 1e-3)) + 1;
  Eigen::VectorXd pose, r_previous;
  for (int k = 0; k < frames; ++k) {
    const double u = start + k * source_fps / out.fps;
    auto targets = targetsAt(motion, mapped, map.axes, out.units, u);
    Eigen::VectorXd r;
    if (k == 0) {
      pose = cold_fitter.fit(targets, kFirstFrameRestarts, k);
      r = solver.residual(pose, targets);
    } else {
      const double previous_yaw = pose[3];
      const double previous_rms = rms(r_previous);
      pose = solver.solve(pose, targets, 60);
      r = solver.residual(pose, targets);
      // A warm start can get stuck in a local minimum behind a joint bound, seen as a fit that
      // suddenly gets worse or is simply poor: such a frame gets a cold fit too (yaw unwrapped
      // next to the previous frame's), and the better one is kept.
      if (rms(r) > 2 * previous_rms + kRetryMargin || rms(r) > kPoorFit) {
        Eigen::VectorXd retry = cold_fitter.fit(targets, kRetryRestarts, k);
        retry[3] += 2 * M_PI * std::round((previous_yaw - retry[3]) / (2 * M_PI));
        const Eigen::VectorXd r_retry = solver.residual(retry, targets);
        if (r_retry.squaredNorm() < r.squaredNorm()) {
          pose = retry;
          r = r_retry;
        }
      }
    }
    r_previous = r;
    std::vector<double> residual(out.points.size());
    for (std::size_t i = 0; i < residual.size(); ++i) residual[i] = r.segment<3>(3 * i).norm();
    out.poses.push_back(pose);
    out.truth.push_back(std::move(targets));
    out.residuals.push_back(std::move(residual));
    if (options.progress) options.progress(k + 1, frames);
  }
  return out;
}

BvhMotion modelToBvh(const BodyModel& model, const std::vector<Eigen::VectorXd>& poses, double fps) {
  using C = BvhChannel;
  const Eigen::Matrix3d file_from_world = kWorldFromFile.transpose();
  BvhMotion bvh;
  bvh.frame_time = 1.0 / fps;
  const auto& segments = model.segments();
  // Depth-first order, as BVH requires.
  std::vector<int> parents;
  for (const Segment& segment : segments) parents.push_back(segment.parent);
  const std::vector<int> order = depthFirstOrder(parents);
  std::vector<int> joint_of(segments.size());
  for (const int s : order) {
    BvhJoint joint;
    joint.name = segments[s].name;
    joint.parent = segments[s].parent < 0 ? -1 : joint_of[segments[s].parent];
    joint.offset = kCentimetresPerMetre * (file_from_world * segments[s].joint_offset);
    joint.channels = segments[s].parent < 0
                         ? std::vector<C>{C::kXposition, C::kYposition, C::kZposition, C::kZrotation, C::kXrotation, C::kYrotation}
                         : std::vector<C>{C::kZrotation, C::kXrotation, C::kYrotation};
    joint.first_channel = bvh.channel_count;
    bvh.channel_count += static_cast<int>(joint.channels.size());
    const bool leaf = std::none_of(segments.begin(), segments.end(), [&](const Segment& other) { return other.parent == s; });
    if (leaf) joint.end_site = kCentimetresPerMetre * (file_from_world * segments[s].bone);
    joint_of[s] = static_cast<int>(bvh.joints.size());
    bvh.joints.push_back(std::move(joint));
  }
  bvh.values.reserve(poses.size() * bvh.channel_count);
  for (const Eigen::VectorXd& pose : poses) {
    const auto frames = forwardKinematics(model, pose);
    for (const int s : order) {
      const Eigen::Matrix3d parent = segments[s].parent < 0 ? Eigen::Matrix3d::Identity() : frames[segments[s].parent].rotation;
      const Eigen::Matrix3d local = file_from_world * (parent.transpose() * frames[s].rotation) * kWorldFromFile;
      if (segments[s].parent < 0) {
        const Eigen::Vector3d position = kCentimetresPerMetre * (file_from_world * pose.head<3>());
        bvh.values.insert(bvh.values.end(), position.data(), position.data() + 3);
      }
      const Eigen::Vector3d euler = eulerZxy(local);
      bvh.values.insert(bvh.values.end(), euler.data(), euler.data() + 3);
    }
  }
  return bvh;
}

}  // namespace pirouette::body
