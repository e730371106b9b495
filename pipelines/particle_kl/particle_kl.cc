#include "pipelines/particle_kl/particle_kl.h"

#include <algorithm>
#include <cmath>

#include <Eigen/Cholesky>
#include <fmt/format.h>

#include "core/error.h"
#include "pipelines/particle_kl/particle_kl_cpu.h"
#include "pipelines/particle_kl/particle_kl_vulkan.h"

namespace pirouette::particle_kl {
namespace {

vec4 vec4Of(const Eigen::Vector3d& v, double w) {
  return {static_cast<float>(v.x()), static_cast<float>(v.y()), static_cast<float>(v.z()), static_cast<float>(w)};
}
vec4 diagonalOf(const Eigen::Matrix3d& m, double w) { return vec4Of(m.diagonal(), w); }
vec4 upperOf(const Eigen::Matrix3d& m) { return vec4Of(Eigen::Vector3d(m(0, 1), m(0, 2), m(1, 2)), 0.0); }
vec4 lowerOf(const Eigen::Matrix3d& m) { return vec4Of(Eigen::Vector3d(m(1, 0), m(2, 0), m(2, 1)), 0.0); }

// What the shader indexes with: every parent, pose entry and blob segment in range.
void checkBody(const PosedBody& body) {
  if (body.segments.empty() || body.segments.size() > PARTICLE_KL_MAX_SEGMENTS)
    throw Error(fmt::format("the posed body has {} segments (1 to {})", body.segments.size(), PARTICLE_KL_MAX_SEGMENTS));
  if (body.pose_size < body::kRootDofs) throw Error(fmt::format("the posed body's poses have {} entries (at least 6)", body.pose_size));
  for (std::size_t s = 0; s < body.segments.size(); ++s) {
    const uvec4& links = body.segments[s].links;
    if (links.x != PARTICLE_KL_ROOT && links.x >= s) throw Error(fmt::format("posed body segment {}: its parent comes after it", s));
    if (links.y > 2 || (links.y > 0 && links.z >= body.pose_size) || (links.y > 1 && links.w >= body.pose_size))
      throw Error(fmt::format("posed body segment {}: DOFs outside the pose", s));
  }
  for (std::size_t b = 0; b < body.blobs.size(); ++b) {
    if (body.blobs[b].segment.x >= body.segments.size()) throw Error(fmt::format("posed body blob {}: no such segment", b));
    if (!(body.blobs[b].mean_weight.w >= 0.0f)) throw Error(fmt::format("posed body blob {}: weight must be ≥ 0", b));
  }
}

}  // namespace

ModelBlob packModelBlob(const Blob& blob) {
  if (!(blob.weight >= 0.0)) throw Error("model blob weight must be ≥ 0");
  if (!isSymmetricPositiveDefinite(blob.shape.cov)) throw Error("model blob covariance is not SPD");
  return {vec4Of(blob.shape.mean, blob.weight), diagonalOf(blob.shape.cov, 0.0), upperOf(blob.shape.cov)};
}

ObservedBlob packObservedBlob(const Blob& blob) {
  if (!(blob.weight > 0.0)) throw Error("observed blob weight must be > 0");
  const WhitenedGaussian3 g = whiten(blob.shape);
  return {vec4Of(g.mean, std::log(blob.weight)), diagonalOf(g.whitening, g.log_det_cov), lowerOf(g.whitening)};
}

Blob unpackModelBlob(const ModelBlob& packed) {
  Blob blob;
  blob.shape.mean = {packed.mean_weight.x, packed.mean_weight.y, packed.mean_weight.z};
  const auto& d = packed.cov_diag;
  const auto& o = packed.cov_off;
  blob.shape.cov << d.x, o.x, o.y, o.x, d.y, o.z, o.y, o.z, d.z;
  blob.weight = packed.mean_weight.w;
  return blob;
}

void copyInputs(ParticleKl& from, ParticleKl& to, const PosedBody* body) {
  to.resize(from.particleCount(), from.blobCount());
  std::copy(from.modelBlobs().begin(), from.modelBlobs().end(), to.modelBlobs().begin());
  std::copy(from.observedBlobs().begin(), from.observedBlobs().end(), to.observedBlobs().begin());
  if (!body) return;
  to.setBody(*body);
  std::copy(from.poses().begin(), from.poses().end(), to.poses().begin());
}

PosedBody packBody(const body::BodyModel& body, const vision::AppearanceModel& appearance) {
  const auto& segments = body.segments();
  PosedBody packed;
  packed.pose_size = static_cast<uint32_t>(body.poseSize());
  for (std::size_t s = 0; s < segments.size(); ++s) {
    const body::Segment& segment = segments[s];
    if (segment.dofs.size() > 2) throw Error(fmt::format("segment '{}' has {} DOFs; the posed batch takes 2", segment.name, segment.dofs.size()));
    KinematicSegment k{};
    k.links = {segment.parent < 0 ? PARTICLE_KL_ROOT : static_cast<uint32_t>(segment.parent),
               static_cast<uint32_t>(segment.dofs.size()), 0, 0};
    k.joint_offset = vec4Of(segment.joint_offset, 0.0);
    vec4* axes[2] = {&k.axis0, &k.axis1};
    uint32_t* entries[2] = {&k.links.z, &k.links.w};
    for (std::size_t d = 0; d < segment.dofs.size(); ++d) {
      *axes[d] = vec4Of(body.dofs()[segment.dofs[d]].axis.normalized(), 0.0);
      *entries[d] = static_cast<uint32_t>(body::kRootDofs + segment.dofs[d]);
    }
    packed.segments.push_back(k);
  }
  for (std::size_t i = 0; i < appearance.size(); ++i) {
    const Eigen::LLT<Eigen::Matrix3d> llt(appearance.localCov(i));
    if (llt.info() != Eigen::Success) throw Error(fmt::format("model blob {}: its covariance is not SPD", i));
    const Eigen::Matrix3d factor = llt.matrixL();
    const double log_det = 2.0 * factor.diagonal().array().log().sum();
    packed.blobs.push_back({vec4Of(appearance.localMean(i), appearance.blobs()[i].weight), diagonalOf(factor, log_det),
                            lowerOf(factor), {static_cast<uint32_t>(appearance.blobs()[i].segment), 0, 0, 0}});
  }
  checkBody(packed);
  return packed;
}

void ParticleKl::setPose(uint32_t particle, const Eigen::VectorXd& pose) {
  if (pose.size() != static_cast<Eigen::Index>(pose_size_))
    throw Error(fmt::format("a pose of {} entries; the posed body takes {}", pose.size(), pose_size_));
  const std::span<float> slot = this->pose(particle);
  for (std::size_t i = 0; i < slot.size(); ++i) slot[i] = static_cast<float>(pose[static_cast<Eigen::Index>(i)]);
}

void ParticleKl::setBody(const PosedBody& body) {
  if (body.blobs.size() != blobs_)
    throw Error(fmt::format("the posed body has {} blobs; the batch was sized for {}", body.blobs.size(), blobs_));
  checkBody(body);
  const auto segment_count = static_cast<uint32_t>(body.segments.size());
  if (segment_count != segment_count_ || body.pose_size != pose_size_) {
    segment_count_ = segment_count;
    pose_size_ = body.pose_size;
    allocateBody();
  }
  std::copy(body.segments.begin(), body.segments.end(), segments().begin());
  std::copy(body.blobs.begin(), body.blobs.end(), segmentBlobs().begin());
}

double maxRelativeDifference(std::span<const float> expected, std::span<const float> actual) {
  if (expected.size() != actual.size()) throw Error("maxRelativeDifference: sizes differ");
  double worst = 0.0;
  for (std::size_t i = 0; i < expected.size(); ++i) {
    const double e = expected[i];
    worst = std::max(worst, std::abs(double{actual[i]} - e) / std::max(1.0, std::abs(e)));
  }
  return worst;
}

std::unique_ptr<ParticleKl> createParticleKl(const gpu::Backend& backend) {
  if (backend.isVulkan()) return std::make_unique<ParticleKlVulkan>(backend.context());
  return std::make_unique<ParticleKlCpu>();
}

}  // namespace pirouette::particle_kl
