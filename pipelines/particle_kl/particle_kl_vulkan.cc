#include "pipelines/particle_kl/particle_kl_vulkan.h"

namespace pirouette::particle_kl {
namespace {

uint32_t groupsFor(uint32_t particles) { return (particles + PARTICLE_KL_GROUP_SIZE - 1) / PARTICLE_KL_GROUP_SIZE; }

}  // namespace

ParticleKlVulkan::ParticleKlVulkan(std::shared_ptr<const gpu::Context> context)
    : context_(std::move(context)),
      pipeline_(*context_, {"particle_kl", 3, sizeof(ParticleKlParams)}),
      batch_(*context_) {
  resize(1, 1);
  modelBlobs()[0] = packModelBlob({});
  observedBlobs()[0] = packObservedBlob({});
  run();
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
  particles_ = particles;
  blobs_ = blobs;
}

std::span<ModelBlob> ParticleKlVulkan::modelBlobs() {
  return buffers_->model.view<ModelBlob>(std::size_t{particles_} * blobs_);
}

std::span<ObservedBlob> ParticleKlVulkan::observedBlobs() { return buffers_->observed.view<ObservedBlob>(blobs_); }

std::span<const float> ParticleKlVulkan::run() {
  const ParticleKlParams params{particles_, blobs_, 0, 0};
  batch_.begin();
  batch_.beginStage("particle_kl");
  batch_.dispatch(pipeline_, gpu::CommandBatch::bytesOf(params), groupsFor(particles_));
  batch_.endStage();
  batch_.submitAndWait();
  return buffers_->divergence.view<float>(particles_);
}

}  // namespace pirouette::particle_kl
