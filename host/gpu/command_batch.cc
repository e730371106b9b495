#include "gpu/command_batch.h"

#include <limits>

namespace pirouette::gpu {
namespace {

vk::raii::CommandBuffer allocateCommands(const Context& context, const vk::raii::CommandPool& pool) {
  vk::raii::CommandBuffers buffers(context.device(),
                                   vk::CommandBufferAllocateInfo(*pool, vk::CommandBufferLevel::ePrimary, 1));
  return std::move(buffers.front());
}

}  // namespace

CommandBatch::CommandBatch(const Context& context, uint32_t max_stages)
    : context_(context),
      pool_(context.device(),
            vk::CommandPoolCreateInfo(vk::CommandPoolCreateFlagBits::eResetCommandBuffer, context.queueFamily())),
      commands_(allocateCommands(context, pool_)),
      fence_(context.device(), vk::FenceCreateInfo()),
      max_stages_(max_stages) {
  if (context.timestampPeriodNs() > 0) {
    queries_ = std::make_unique<vk::raii::QueryPool>(
        context.device(), vk::QueryPoolCreateInfo({}, vk::QueryType::eTimestamp, 2 * max_stages));
  }
}

void CommandBatch::begin() {
  if (recording_) throw Error("CommandBatch::begin while recording");
  commands_.reset();
  commands_.begin(vk::CommandBufferBeginInfo(vk::CommandBufferUsageFlagBits::eOneTimeSubmit));
  if (queries_) commands_.resetQueryPool(**queries_, 0, 2 * max_stages_);
  stage_names_.clear();
  recording_ = true;
}

void CommandBatch::beginStage(const std::string& name) {
  if (stage_open_) throw Error("CommandBatch: stage '" + stage_names_.back() + "' still open");
  if (stage_names_.size() == max_stages_) throw Error("CommandBatch: too many stages");
  stage_names_.push_back(name);
  stage_open_ = true;
  if (queries_) {
    commands_.writeTimestamp(vk::PipelineStageFlagBits::eTopOfPipe, **queries_,
                             2 * static_cast<uint32_t>(stage_names_.size() - 1));
  }
}

void CommandBatch::endStage() {
  if (!stage_open_) throw Error("CommandBatch::endStage without beginStage");
  stage_open_ = false;
  if (queries_) {
    commands_.writeTimestamp(vk::PipelineStageFlagBits::eBottomOfPipe, **queries_,
                             2 * static_cast<uint32_t>(stage_names_.size() - 1) + 1);
  }
}

void CommandBatch::bind(const ComputePipeline& pipeline, std::span<const std::byte> push_constants) {
  if (push_constants.size() != pipeline.spec().push_constant_bytes) {
    throw Error(pipeline.spec().shader + ": push constants of the wrong size");
  }
  commands_.bindPipeline(vk::PipelineBindPoint::eCompute, pipeline.pipeline());
  commands_.bindDescriptorSets(vk::PipelineBindPoint::eCompute, pipeline.layout(), 0, pipeline.descriptorSet(),
                               nullptr);
  if (!push_constants.empty()) {
    commands_.pushConstants<std::byte>(pipeline.layout(), vk::ShaderStageFlagBits::eCompute, 0, push_constants);
  }
}

void CommandBatch::dispatch(const ComputePipeline& pipeline, std::span<const std::byte> push_constants,
                            uint32_t groups_x, uint32_t groups_y, uint32_t groups_z) {
  bind(pipeline, push_constants);
  if (groups_x > 0 && groups_y > 0 && groups_z > 0) {
    commands_.dispatch(groups_x, groups_y, groups_z);
    context_.countDispatch();
  }
}

void CommandBatch::dispatchIndirect(const ComputePipeline& pipeline, std::span<const std::byte> push_constants,
                                    const Buffer& indirect, vk::DeviceSize offset) {
  bind(pipeline, push_constants);
  commands_.dispatchIndirect(indirect.handle(), offset);
  context_.countDispatch();
}

void CommandBatch::barrier() {
  const vk::MemoryBarrier barrier(vk::AccessFlagBits::eShaderWrite,
                                  vk::AccessFlagBits::eShaderRead | vk::AccessFlagBits::eShaderWrite |
                                      vk::AccessFlagBits::eIndirectCommandRead);
  commands_.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader,
                            vk::PipelineStageFlagBits::eComputeShader | vk::PipelineStageFlagBits::eDrawIndirect, {}, barrier,
                            nullptr, nullptr);
}

void CommandBatch::submitAndWait() {
  if (stage_open_) endStage();
  const vk::MemoryBarrier to_host(vk::AccessFlagBits::eShaderWrite, vk::AccessFlagBits::eHostRead);
  commands_.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader, vk::PipelineStageFlagBits::eHost, {}, to_host,
                            nullptr, nullptr);
  commands_.end();
  recording_ = false;
  const vk::CommandBuffer buffer = *commands_;
  context_.queue().submit(vk::SubmitInfo({}, {}, buffer), *fence_);
  context_.countSubmit();
  const auto result = context_.device().waitForFences(*fence_, VK_TRUE, std::numeric_limits<uint64_t>::max());
  if (result != vk::Result::eSuccess) throw Error("vulkan: waiting for the fence failed: " + vk::to_string(result));
  context_.device().resetFences(*fence_);
  timings_ = readTimings();
  for (const StageTiming& stage : timings_) context_.addDeviceTime(stage.name, stage.ms);
}

std::vector<StageTiming> CommandBatch::readTimings() const {
  std::vector<StageTiming> timings;
  if (!queries_ || stage_names_.empty()) return timings;
  const auto count = static_cast<uint32_t>(2 * stage_names_.size());
  const auto [result, ticks] = queries_->getResults<uint64_t>(0, count, count * sizeof(uint64_t), sizeof(uint64_t),
                                                              vk::QueryResultFlagBits::e64 | vk::QueryResultFlagBits::eWait);
  if (result != vk::Result::eSuccess) return timings;
  for (std::size_t s = 0; s < stage_names_.size(); ++s) {
    const double ns = static_cast<double>(ticks[2 * s + 1] - ticks[2 * s]) * context_.timestampPeriodNs();
    timings.push_back({stage_names_[s], ns * 1e-6});
  }
  return timings;
}

}  // namespace pirouette::gpu
