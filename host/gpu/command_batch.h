#pragma once
// Records one command buffer of dispatches, submits it once and waits on one fence: the unit
// of device work per frame (DESIGN §1). Stages bracketed by beginStage()/endStage() are timed
// with one timestamp pair each.
#include <span>
#include <string>
#include <vector>

#include <vulkan/vulkan_raii.hpp>

#include "core/timer.h"
#include "gpu/compute_pipeline.h"
#include "gpu/context.h"

namespace pirouette::gpu {

class CommandBatch {
 public:
  explicit CommandBatch(const Context& context, uint32_t max_stages = 16);

  void begin();  // starts recording; the previous submission must have completed
  void beginStage(const std::string& name);
  void endStage();
  void dispatch(const ComputePipeline& pipeline, std::span<const std::byte> push_constants, uint32_t groups_x,
                uint32_t groups_y = 1, uint32_t groups_z = 1);
  // The next level of a chain reads its size from `indirect` (three uints at `offset`).
  void dispatchIndirect(const ComputePipeline& pipeline, std::span<const std::byte> push_constants, const Buffer& indirect,
                        vk::DeviceSize offset);
  // Makes the shader writes recorded so far visible to later dispatches, indirect sizes too.
  void barrier();
  // Ends recording, submits, waits; shader writes are then visible to the host.
  void submitAndWait();

  // Device time per stage of the last submission (empty without timestamp support).
  const std::vector<StageTiming>& stageTimings() const { return timings_; }

  template <typename T>
  static std::span<const std::byte> bytesOf(const T& value) {
    return std::as_bytes(std::span<const T, 1>(&value, 1));
  }

 private:
  void bind(const ComputePipeline& pipeline, std::span<const std::byte> push_constants);
  std::vector<StageTiming> readTimings() const;  // from the query pool, after the fence

  const Context& context_;
  vk::raii::CommandPool pool_;
  vk::raii::CommandBuffer commands_;
  vk::raii::Fence fence_;
  std::unique_ptr<vk::raii::QueryPool> queries_;
  uint32_t max_stages_;
  std::vector<std::string> stage_names_;
  bool stage_open_ = false;
  bool recording_ = false;
  std::vector<StageTiming> timings_;  // of the last submission
};

}  // namespace pirouette::gpu
