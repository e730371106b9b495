#pragma once
// The particle_kl pass: D_KL(F‖G) of paper eq. 6 for a batch of particles, each with B model
// blobs, against one observed mixture of B blobs with fixed correspondences f_i ↔ g_i. Two
// batches: the placed one takes every particle's blobs in the world (run()); the posed one, the
// tracker's, takes every particle's pose and the body, and places the blobs itself by forward
// kinematics (setBody(), poses(), runPosed()).
//
// Two implementations behind one interface: ParticleKlCpu (the reference, Eigen, double) and
// ParticleKlVulkan (shaders/particle_kl.comp, shaders/particle_pose_kl.comp). Inputs are written
// in place into the pass's own buffers (persistently mapped on Vulkan), so a frame costs no
// allocation and no copy.
#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "body/body_model.h"
#include "core/gaussian.h"
#include "core/timer.h"
#include "gpu/backend.h"
#include "pipelines/particle_kl/particle_kl_layout.h"
#include "vision/appearance.h"

namespace pirouette::particle_kl {

// The body and its model blobs as the posed batch takes them (particle_kl_layout.h).
struct PosedBody {
  std::vector<KinematicSegment> segments;
  std::vector<SegmentBlob> blobs;
  uint32_t pose_size = 0;
};
// Throws Error for more than PARTICLE_KL_MAX_SEGMENTS segments, a segment with more than 2
// DOFs or listed before its parent, or a blob covariance that is not SPD.
PosedBody packBody(const body::BodyModel& body, const vision::AppearanceModel& appearance);

// Throws Error for a negative weight or a covariance that is not SPD.
ModelBlob packModelBlob(const Blob& blob);
// Whitens Σ in double on the host; throws Error for a non-positive weight or a non-SPD Σ.
ObservedBlob packObservedBlob(const Blob& blob);
Blob unpackModelBlob(const ModelBlob& packed);

class ParticleKl {
 public:
  virtual ~ParticleKl() = default;

  // (Re)allocates for `particles` × `blobs` and forgets the posed batch's body. With setBody()
  // the only places the pass allocates.
  virtual void resize(uint32_t particles, uint32_t blobs) = 0;
  uint32_t particleCount() const { return particles_; }
  uint32_t blobCount() const { return blobs_; }

  // particleCount() × blobCount() blobs in the device order (particle_kl_layout.h); write
  // them through modelBlob() before run().
  virtual std::span<ModelBlob> modelBlobs() = 0;
  ModelBlob& modelBlob(uint32_t particle, uint32_t blob) {
    return modelBlobs()[PARTICLE_KL_MODEL_INDEX(std::size_t{particle}, blob, particles_)];
  }
  // blobCount() blobs, the frame's observed mixture.
  virtual std::span<ObservedBlob> observedBlobs() = 0;
  // Evaluates the batch; the span (one divergence per particle) stays valid until the next
  // resize() or run().
  virtual std::span<const float> run() = 0;

  // The posed batch (forward kinematics in the pass, the tracker's path): the body once, or
  // whenever it changes (blobCount() blobs; cheap when its sizes stay), then per batch one
  // pose per particle into poses(), particle-major, and runPosed() instead of run(). Throws
  // Error for a body whose parents, pose entries or blob segments are out of range.
  void setBody(const PosedBody& body);
  uint32_t poseSize() const { return pose_size_; }
  uint32_t segmentCount() const { return segment_count_; }
  virtual std::span<float> poses() = 0;  // particleCount() × poseSize()
  std::span<float> pose(uint32_t particle) { return poses().subspan(std::size_t{particle} * pose_size_, pose_size_); }
  // Writes one particle's pose (poseSize() entries, rounded to float). Throws Error for a pose
  // of another size.
  void setPose(uint32_t particle, const Eigen::VectorXd& pose);
  virtual std::span<const float> runPosed() = 0;

  virtual std::string name() const = 0;
  // Per-stage times of the last run(): device timestamps on Vulkan, wall clock on the CPU.
  virtual std::vector<StageTiming> timings() const = 0;

 protected:
  // For particles_, blobs_, segment_count_ and pose_size_: the posed batch's inputs.
  virtual void allocateBody() = 0;
  virtual std::span<KinematicSegment> segments() = 0;
  virtual std::span<SegmentBlob> segmentBlobs() = 0;

  uint32_t particles_ = 0;
  uint32_t blobs_ = 0;
  uint32_t segment_count_ = 0;
  uint32_t pose_size_ = 0;
};

std::unique_ptr<ParticleKl> createParticleKl(const gpu::Backend& backend);

// Resizes `to` like `from` and copies its inputs, so two backends evaluate the same batch
// (the posed batch's too, when `from` has a body: give it as `body`).
void copyInputs(ParticleKl& from, ParticleKl& to, const PosedBody* body = nullptr);
// max |actual − expected| / max(1, |expected|): how far a backend strays from the reference.
double maxRelativeDifference(std::span<const float> expected, std::span<const float> actual);

}  // namespace pirouette::particle_kl
