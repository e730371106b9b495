#pragma once
#include <memory>
#include <optional>

#include "gpu/buffer.h"
#include "gpu/command_batch.h"
#include "gpu/compute_pipeline.h"
#include "gpu/context.h"
#include "pipelines/carve/carve.h"

namespace pirouette::carve {

// shaders/carve_classify.comp: two dispatches classify the pixels into each camera's row counts
// and summed-area table; then shaders/carve.comp and carve_finest.comp:
// one dispatch per level, the levels after the first sized by the device itself (indirect
// dispatch), all in one command buffer, one submit, no read-back between levels.
class CarveVulkan final : public VoxelCarver {
 public:
  // Creates the pipeline and runs a one-voxel carve, so lavapipe compiles the shader at
  // start-up, not in the first frame.
  explicit CarveVulkan(std::shared_ptr<const gpu::Context> context);

  std::string name() const override { return "vulkan"; }
  // One stage, "carve", for the whole chain; or, with timeEachDispatch(true), one per dispatch
  // ("classify", "sum columns", "level 0", …): where the time goes, at the price of a timestamp
  // pair per dispatch (`bench hull` shows both). A stage's start is a top-of-pipe timestamp, so
  // on a device that overlaps dispatches a stage may include waiting for the one before (an
  // upper bound); lavapipe runs them in order. Bench only: the track session's stage map would
  // get one entry per dispatch.
  std::vector<StageTiming> timings() const override { return batch_.stageTimings(); }
  void timeEachDispatch(bool each) { time_each_dispatch_ = each; }
  int dispatchesPerFrame() const { return 3 + static_cast<int>(params_.coarse_dims.w); }

 protected:
  void upload(bool static_inputs_changed) override;
  CarveResult evaluate() override;

 private:
  struct Buffers {
    gpu::Buffer cameras;
    gpu::Buffer pixels;
    gpu::Buffer background;
    gpu::Buffer cells;
    gpu::Buffer state;
    gpu::Buffer voxels;
    std::optional<gpu::Buffer> counts;      // grows with the grid's windows
    std::optional<gpu::Buffer> row_counts;  // the same size
  };

  std::shared_ptr<const gpu::Context> context_;  // outlives the members below
  gpu::ComputePipeline classify_pipeline_;  // shaders/carve_classify.comp: the tables
  gpu::ComputePipeline pipeline_;           // shaders/carve.comp: the levels above the finest
  gpu::ComputePipeline finest_pipeline_;    // shaders/carve_finest.comp: the finest level
  gpu::CommandBatch batch_;
  std::optional<Buffers> buffers_;
  bool time_each_dispatch_ = false;
};

}  // namespace pirouette::carve
