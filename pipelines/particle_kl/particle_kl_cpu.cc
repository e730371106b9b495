#include "pipelines/particle_kl/particle_kl_cpu.h"

#include <cmath>

#include "body/kinematics.h"
#include "core/error.h"
#include "core/parallel.h"

namespace pirouette::particle_kl {
namespace {

Eigen::Matrix3d lowerMatrix(const vec4& diag, const vec4& low) {
  Eigen::Matrix3d m;
  m << diag.x, 0, 0, low.x, diag.y, 0, low.y, low.z, diag.z;
  return m;
}

WhitenedGaussian3 unpackObserved(const ObservedBlob& packed) {
  WhitenedGaussian3 g;
  g.mean = {packed.mean_log_weight.x, packed.mean_log_weight.y, packed.mean_log_weight.z};
  g.whitening = lowerMatrix(packed.whitening_diag, packed.whitening_off);
  g.log_det_cov = packed.whitening_diag.w;
  return g;
}

Eigen::Vector3d vector3(const vec4& v) { return {v.x, v.y, v.z}; }

Eigen::Matrix3d axisRotation(const Eigen::Vector3d& axis, double angle) { return Eigen::AngleAxisd(angle, axis).toRotationMatrix(); }

}  // namespace

double referencePosedDivergence(std::span<const float> pose, std::span<const KinematicSegment> segments,
                                std::span<const SegmentBlob> blobs, std::span<const ObservedBlob> observed) {
  std::vector<Eigen::Matrix3d> rotation(segments.size());
  std::vector<Eigen::Vector3d> joint(segments.size());
  for (std::size_t s = 0; s < segments.size(); ++s) {
    const KinematicSegment& segment = segments[s];
    const Eigen::Vector3d offset = vector3(segment.joint_offset);
    if (segment.links.x == PARTICLE_KL_ROOT) {
      rotation[s] = body::rootRotation(pose[3], pose[4], pose[5]);
      joint[s] = Eigen::Vector3d(pose[0], pose[1], pose[2]) + offset;
    } else {
      rotation[s] = rotation[segment.links.x];
      joint[s] = joint[segment.links.x] + rotation[s] * offset;
    }
    if (segment.links.y > 0) rotation[s] = rotation[s] * axisRotation(vector3(segment.axis0), pose[segment.links.z]);
    if (segment.links.y > 1) rotation[s] = rotation[s] * axisRotation(vector3(segment.axis1), pose[segment.links.w]);
  }
  double total = 0.0;
  for (std::size_t b = 0; b < blobs.size(); ++b) {
    const SegmentBlob& f = blobs[b];
    const double alpha = f.mean_weight.w;
    if (alpha == 0.0) continue;
    const uint32_t s = f.segment.x;
    const Eigen::Matrix3d factor = rotation[s] * lowerMatrix(f.factor_diag, f.factor_off);
    const Gaussian3 shape{joint[s] + rotation[s] * vector3(f.mean_weight), factor * factor.transpose()};
    total += alpha * (klDivergence(shape, unpackObserved(observed[b])) + std::log(alpha) - observed[b].mean_log_weight.w);
  }
  return total;
}

double referenceDivergence(std::span<const ModelBlob> model, uint32_t particle, uint32_t particle_count,
                           std::span<const ObservedBlob> observed) {
  double total = 0.0;
  for (uint32_t b = 0; b < observed.size(); ++b) {
    const Blob f = unpackModelBlob(model[PARTICLE_KL_MODEL_INDEX(std::size_t{particle}, b, particle_count)]);
    if (f.weight == 0.0) continue;
    const double log_beta = observed[b].mean_log_weight.w;
    total += f.weight * (klDivergence(f.shape, unpackObserved(observed[b])) + std::log(f.weight) - log_beta);
  }
  return total;
}

void ParticleKlCpu::resize(uint32_t particles, uint32_t blobs) {
  particles_ = particles;
  blobs_ = blobs;
  segment_count_ = pose_size_ = 0;
  allocateBody();
  model_.resize(std::size_t{particles} * blobs);
  observed_.resize(blobs);
  divergence_.resize(particles);
}

std::span<const float> ParticleKlCpu::run() {
  const Stopwatch watch;
  parallelFor(particles_, [&](std::size_t begin, std::size_t end) {
    for (std::size_t p = begin; p < end; ++p) {
      divergence_[p] = static_cast<float>(referenceDivergence(model_, static_cast<uint32_t>(p), particles_, observed_));
    }
  });
  timings_ = {{"particle_kl", watch.seconds() * 1e3}};
  return divergence_;
}

void ParticleKlCpu::allocateBody() {
  poses_.assign(std::size_t{particles_} * pose_size_, 0.0f);
  segments_.resize(segment_count_);
  segment_blobs_.resize(pose_size_ > 0 ? blobs_ : 0);
}

std::span<const float> ParticleKlCpu::runPosed() {
  if (pose_size_ == 0) throw Error("runPosed: no body (setBody)");
  const Stopwatch watch;
  parallelFor(particles_, [&](std::size_t begin, std::size_t end) {
    for (std::size_t p = begin; p < end; ++p) {
      divergence_[p] = static_cast<float>(referencePosedDivergence(std::span<const float>(poses_).subspan(p * pose_size_, pose_size_),
                                                                   segments_, segment_blobs_, observed_));
    }
  });
  timings_ = {{"particle_kl", watch.seconds() * 1e3}};
  return divergence_;
}

}  // namespace pirouette::particle_kl
