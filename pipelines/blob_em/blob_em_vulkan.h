#pragma once
#include <memory>
#include <optional>

#include "gpu/buffer.h"
#include "gpu/command_batch.h"
#include "gpu/compute_pipeline.h"
#include "gpu/context.h"
#include "pipelines/blob_em/blob_em.h"

namespace pirouette::blob_em {

// shaders/blob_em_expect.comp, blob_em_accumulate.comp and blob_em_update.comp: per iteration an
// expect and an accumulate dispatch (one workgroup per tile of voxels and group of 16
// hypotheses) and an update dispatch (one per hypothesis), then one expect dispatch for the
// log-likelihood; every hypothesis and iteration in one command buffer, one submit.
class BlobFitterVulkan final : public BlobFitter {
 public:
  // Creates the pipelines and runs a one-voxel fit, so lavapipe compiles the shaders at
  // start-up, not in the first frame.
  explicit BlobFitterVulkan(std::shared_ptr<const gpu::Context> context);

  std::span<EmVoxel> voxels() override;
  std::span<EmBlob> initialBlobs() override;
  std::string name() const override { return "vulkan"; }
  std::vector<StageTiming> timings() const override { return batch_.stageTimings(); }
  static uint32_t dispatchesPerFit(uint32_t iterations) { return 3 * iterations + 1; }

 protected:
  void allocate() override;
  void fit(const FitOptions& options) override;

 private:
  struct Buffers {
    gpu::Buffer voxels;
    gpu::Buffer blobs;
    gpu::Buffer densities;
    gpu::Buffer partials;
  };

  void record(const FitOptions& options);
  void readResults(uint32_t iterations);

  std::shared_ptr<const gpu::Context> context_;  // outlives the members below
  gpu::ComputePipeline expect_;
  gpu::ComputePipeline accumulate_;
  gpu::ComputePipeline update_;
  gpu::CommandBatch batch_;
  std::optional<Buffers> buffers_;
};

}  // namespace pirouette::blob_em
