#pragma once
#include <memory>
#include <optional>

#include "gpu/buffer.h"
#include "gpu/command_batch.h"
#include "gpu/compute_pipeline.h"
#include "gpu/context.h"
#include "pipelines/particle_kl/particle_kl.h"

namespace pirouette::particle_kl {

// shaders/particle_kl.comp (placed blobs) and shaders/particle_pose_kl.comp (poses): one
// invocation per particle, one dispatch per batch.
class ParticleKlVulkan final : public ParticleKl {
 public:
  // Creates the pipeline and runs it once, so the driver's shader compilation (lavapipe
  // compiles at the first dispatch) happens at start-up, not in the first frame.
  explicit ParticleKlVulkan(std::shared_ptr<const gpu::Context> context);

  void resize(uint32_t particles, uint32_t blobs) override;
  std::span<ModelBlob> modelBlobs() override;
  std::span<ObservedBlob> observedBlobs() override;
  std::span<const float> run() override;
  std::span<float> poses() override;
  std::span<const float> runPosed() override;
  std::string name() const override { return "vulkan"; }
  std::vector<StageTiming> timings() const override { return batch_.stageTimings(); }

 private:
  struct Buffers {
    gpu::Buffer model;
    gpu::Buffer observed;
    gpu::Buffer divergence;
  };
  struct BodyBuffers {
    gpu::Buffer poses;
    gpu::Buffer segments;
    gpu::Buffer blobs;
  };
  void allocateBody() override;
  std::span<KinematicSegment> segments() override;
  std::span<SegmentBlob> segmentBlobs() override;
  std::span<const float> dispatch(const gpu::ComputePipeline& pipeline);

  std::shared_ptr<const gpu::Context> context_;  // outlives the members below
  gpu::ComputePipeline pipeline_, posed_pipeline_;
  gpu::CommandBatch batch_;
  std::optional<Buffers> buffers_;
  std::optional<BodyBuffers> body_;
};

}  // namespace pirouette::particle_kl
