#pragma once
// A storage buffer in host-visible, coherent memory, mapped for its whole life: the host
// writes inputs and reads results in place, with no staging copies and no per-frame
// allocation. (On lavapipe and on integrated or ReBAR GPUs this memory is also device-local.)
#include <span>

#include <vulkan/vulkan_raii.hpp>

#include "gpu/context.h"

namespace pirouette::gpu {

enum class BufferRole {
  kInput,    // written by the host, read by shaders: prefer device-local
  kReadback  // written by shaders, read by the host: prefer host-cached
};

class Buffer {
 public:
  Buffer(const Context& context, vk::DeviceSize bytes, BufferRole role);

  vk::Buffer handle() const { return *buffer_; }
  vk::DeviceSize bytes() const { return bytes_; }

  template <typename T>
  std::span<T> view(std::size_t count) {
    if (count * sizeof(T) > bytes_) throw Error("buffer view larger than the buffer");
    return {static_cast<T*>(mapped_), count};
  }

 private:
  vk::DeviceSize bytes_;
  vk::raii::Buffer buffer_;
  vk::raii::DeviceMemory memory_;
  void* mapped_ = nullptr;
};

}  // namespace pirouette::gpu
