#include "pipelines/particle_kl/particle_kl_vulkan.h"

#include <algorithm>

#include "core/error.h"

namespace pirouette::particle_kl {
namespace {

uint32_t groupsFor(uint32_t particles) { return (particles + PARTICLE_KL_GROUP_SIZE - 1) / PARTICLE_KL_GROUP_SIZE; }

}  // namespace

ParticleKlVulkan::ParticleKlVulkan(std::shared_ptr<const gpu::Context> context)
    : context_(std::move(context)),
      pipeline_(*context_, {"particle_kl", 3, sizeof(ParticleKlParams)}),
      posed_pipeline_(*context_, {"particle_pose_kl", 5, sizeof(ParticleKlParams)}),
      batch_(*context_) {
  resize(1, 1);
  modelBlobs()[0] = packModelBlob({});
  observedBlobs()[0] = packObservedBlob({});
  run();
  // The posed shader too: a one-segment body without DOFs (pose = the root's six entries).
  PosedBody body;
  body.segments.push_back({{PARTICLE_KL_ROOT, 0, 0, 0}, {}, {}, {}});
  body.blobs.push_back({{0, 0, 0, 1}, {1, 1, 1, 0}, {}, {}});
  body.pose_size = 6;
  setBody(body);
  std::fill(poses().begin(), poses().end(), 0.0f);
  runPosed();
}

void ParticleKlVulkan::resize(uint32_t particles, uint32_t blobs) {
  const std::size_t model_count = std::size_t{particles} * blobs;
  buffers_.reset();  // release the old memory first: resizing may be large
  buffers_.emplace(Buffers{gpu::Buffer(*context_, model_count * sizeof(ModelBlob), gpu::BufferRole::kInput),
                           gpu::Buffer(*context_, blobs * sizeof(ObservedBlob), gpu::BufferRole::kInput),
                           gpu::Buffer(*context_, particles * sizeof(float), gpu::BufferRole::kReadback)});
  pipeline_.bind(PARTICLE_KL_BINDING_MODEL, buffers_->model);
  pipeline_.bind(PARTICLE_KL_BINDING_OBSERVED, buffers_->observed);
  pipeline_.bind(PARTICLE_KL_BINDING_OUT, buffers_->divergence);
  posed_pipeline_.bind(PARTICLE_KL_BINDING_OBSERVED, buffers_->observed);
  posed_pipeline_.bind(PARTICLE_KL_BINDING_OUT, buffers_->divergence);
  particles_ = particles;
  blobs_ = blobs;
  body_.reset();
  segment_count_ = pose_size_ = 0;
}

void ParticleKlVulkan::allocateBody() {
  body_.reset();
  body_.emplace(BodyBuffers{gpu::Buffer(*context_, std::max<std::size_t>(1, std::size_t{particles_} * pose_size_) * sizeof(float),
                                        gpu::BufferRole::kInput),
                            gpu::Buffer(*context_, std::max<uint32_t>(1, segment_count_) * sizeof(KinematicSegment), gpu::BufferRole::kInput),
                            gpu::Buffer(*context_, std::max<uint32_t>(1, blobs_) * sizeof(SegmentBlob), gpu::BufferRole::kInput)});
  posed_pipeline_.bind(PARTICLE_KL_BINDING_POSES, body_->poses);
  posed_pipeline_.bind(PARTICLE_KL_BINDING_SEGMENTS, body_->segments);
  posed_pipeline_.bind(PARTICLE_KL_BINDING_SEGMENT_BLOBS, body_->blobs);
}

std::span<float> ParticleKlVulkan::poses() {
  if (!body_) return {};
  return body_->poses.view<float>(std::size_t{particles_} * pose_size_);
}
std::span<KinematicSegment> ParticleKlVulkan::segments() { return body_->segments.view<KinematicSegment>(segment_count_); }
std::span<SegmentBlob> ParticleKlVulkan::segmentBlobs() { return body_->blobs.view<SegmentBlob>(blobs_); }

std::span<ModelBlob> ParticleKlVulkan::modelBlobs() {
  return buffers_->model.view<ModelBlob>(std::size_t{particles_} * blobs_);
}

std::span<ObservedBlob> ParticleKlVulkan::observedBlobs() { return buffers_->observed.view<ObservedBlob>(blobs_); }

std::span<const float> ParticleKlVulkan::run() { return dispatch(pipeline_); }

std::span<const float> ParticleKlVulkan::runPosed() {
  if (!body_) throw Error("runPosed: no body (setBody)");
  return dispatch(posed_pipeline_);
}

std::span<const float> ParticleKlVulkan::dispatch(const gpu::ComputePipeline& pipeline) {
  const ParticleKlParams params{particles_, blobs_, segment_count_, pose_size_};
  batch_.begin();
  batch_.beginStage("particle_kl");
  batch_.dispatch(pipeline, gpu::CommandBatch::bytesOf(params), groupsFor(particles_));
  batch_.endStage();
  batch_.submitAndWait();
  return buffers_->divergence.view<float>(particles_);
}

}  // namespace pirouette::particle_kl
