#include "gpu/compute_pipeline.h"

#include <vector>

#include "gpu/embedded_shaders.h"

namespace pirouette::gpu {
namespace {

vk::raii::DescriptorSetLayout makeSetLayout(const Context& context, uint32_t buffers) {
  std::vector<vk::DescriptorSetLayoutBinding> bindings;
  for (uint32_t b = 0; b < buffers; ++b) {
    bindings.emplace_back(b, vk::DescriptorType::eStorageBuffer, 1, vk::ShaderStageFlagBits::eCompute);
  }
  return vk::raii::DescriptorSetLayout(context.device(), vk::DescriptorSetLayoutCreateInfo({}, bindings));
}

vk::raii::PipelineLayout makeLayout(const Context& context, const vk::raii::DescriptorSetLayout& set_layout,
                                    uint32_t push_bytes) {
  const vk::PushConstantRange range(vk::ShaderStageFlagBits::eCompute, 0, push_bytes);
  const vk::DescriptorSetLayout set = *set_layout;
  vk::PipelineLayoutCreateInfo info({}, set);
  if (push_bytes > 0) info.setPushConstantRanges(range);
  return vk::raii::PipelineLayout(context.device(), info);
}

vk::raii::Pipeline makePipeline(const Context& context, const vk::raii::PipelineLayout& layout,
                                const std::string& shader) {
  const auto code = embeddedShader(shader);
  const vk::raii::ShaderModule module(context.device(), vk::ShaderModuleCreateInfo({}, code.size_bytes(), code.data()));
  const vk::PipelineShaderStageCreateInfo stage({}, vk::ShaderStageFlagBits::eCompute, *module, "main");
  return vk::raii::Pipeline(context.device(), nullptr, vk::ComputePipelineCreateInfo({}, stage, *layout));
}

vk::raii::DescriptorPool makePool(const Context& context, uint32_t buffers) {
  const vk::DescriptorPoolSize size(vk::DescriptorType::eStorageBuffer, std::max(buffers, 1u));
  return vk::raii::DescriptorPool(
      context.device(), vk::DescriptorPoolCreateInfo(vk::DescriptorPoolCreateFlagBits::eFreeDescriptorSet, 1, size));
}

vk::raii::DescriptorSet makeSet(const Context& context, const vk::raii::DescriptorPool& pool,
                                const vk::raii::DescriptorSetLayout& set_layout) {
  const vk::DescriptorSetLayout layout = *set_layout;
  vk::raii::DescriptorSets sets(context.device(), vk::DescriptorSetAllocateInfo(*pool, layout));
  return std::move(sets.front());
}

}  // namespace

ComputePipeline::ComputePipeline(const Context& context, const PipelineSpec& spec)
    : context_(context),
      spec_(spec),
      set_layout_(makeSetLayout(context, spec.storage_buffers)),
      layout_(makeLayout(context, set_layout_, spec.push_constant_bytes)),
      pipeline_(makePipeline(context, layout_, spec.shader)),
      pool_(makePool(context, spec.storage_buffers)),
      set_(makeSet(context, pool_, set_layout_)) {}

void ComputePipeline::bind(uint32_t binding, const Buffer& buffer) {
  if (binding >= spec_.storage_buffers) throw Error(fmt::format("{}: no binding {}", spec_.shader, binding));
  const vk::DescriptorBufferInfo info(buffer.handle(), 0, VK_WHOLE_SIZE);
  const vk::WriteDescriptorSet write(*set_, binding, 0, vk::DescriptorType::eStorageBuffer, nullptr, info);
  context_.device().updateDescriptorSets(write, nullptr);
}

}  // namespace pirouette::gpu
