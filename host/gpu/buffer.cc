#include "gpu/buffer.h"

#include <algorithm>

namespace pirouette::gpu {
namespace {

// Vulkan forbids zero-sized buffers; an empty batch still gets a valid one.
vk::DeviceSize allocationSize(vk::DeviceSize bytes) { return std::max<vk::DeviceSize>(bytes, 16); }

vk::raii::Buffer makeBuffer(const Context& context, vk::DeviceSize bytes) {
  const vk::BufferCreateInfo info({}, allocationSize(bytes),
                                  vk::BufferUsageFlagBits::eStorageBuffer | vk::BufferUsageFlagBits::eTransferSrc |
                                      vk::BufferUsageFlagBits::eTransferDst | vk::BufferUsageFlagBits::eIndirectBuffer,
                                  vk::SharingMode::eExclusive);
  return vk::raii::Buffer(context.device(), info);
}

vk::raii::DeviceMemory allocate(const Context& context, const vk::raii::Buffer& buffer, BufferRole role) {
  using Flag = vk::MemoryPropertyFlagBits;
  const auto requirements = buffer.getMemoryRequirements();
  const vk::MemoryPropertyFlags required = Flag::eHostVisible | Flag::eHostCoherent;
  const vk::MemoryPropertyFlags preferred =
      role == BufferRole::kInput ? required | Flag::eDeviceLocal : required | Flag::eHostCached;
  const uint32_t type = context.memoryType(requirements.memoryTypeBits, required, preferred);
  return vk::raii::DeviceMemory(context.device(), vk::MemoryAllocateInfo(requirements.size, type));
}

}  // namespace

Buffer::Buffer(const Context& context, vk::DeviceSize bytes, BufferRole role)
    : bytes_(bytes), buffer_(makeBuffer(context, bytes)), memory_(allocate(context, buffer_, role)) {
  buffer_.bindMemory(*memory_, 0);
  mapped_ = memory_.mapMemory(0, VK_WHOLE_SIZE);
}

}  // namespace pirouette::gpu
