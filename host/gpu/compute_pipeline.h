#pragma once
// A compute pipeline made from an embedded shader, with its own descriptor set of storage
// buffers (bindings 0..N-1) and a push-constant block.
#include <string>

#include <vulkan/vulkan_raii.hpp>

#include "gpu/buffer.h"
#include "gpu/context.h"

namespace pirouette::gpu {

struct PipelineSpec {
  std::string shader;  // embedded shader name (file stem)
  uint32_t storage_buffers = 0;
  uint32_t push_constant_bytes = 0;
};

class ComputePipeline {
 public:
  ComputePipeline(const Context& context, const PipelineSpec& spec);

  // Points a binding at a buffer. Done when buffers are (re)allocated, not per dispatch.
  void bind(uint32_t binding, const Buffer& buffer);

  const PipelineSpec& spec() const { return spec_; }
  vk::Pipeline pipeline() const { return *pipeline_; }
  vk::PipelineLayout layout() const { return *layout_; }
  vk::DescriptorSet descriptorSet() const { return *set_; }

 private:
  const Context& context_;
  PipelineSpec spec_;
  vk::raii::DescriptorSetLayout set_layout_;
  vk::raii::PipelineLayout layout_;
  vk::raii::Pipeline pipeline_;
  vk::raii::DescriptorPool pool_;
  vk::raii::DescriptorSet set_;
};

}  // namespace pirouette::gpu
