#pragma once
// One Vulkan device with one compute queue: what every pass in pipelines/ is built on.
#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include <vulkan/vulkan_raii.hpp>

#include "gpu/backend.h"
#include "gpu/devices.h"
#include "gpu/instance.h"

namespace pirouette::gpu {

class Context {
 public:
  // Throws Unavailable (no loader, instance or device) or Error (bad selector, no validation
  // layer when asked for).
  explicit Context(const ContextOptions& options = {});
  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  const DeviceInfo& info() const { return info_; }
  const vk::raii::Device& device() const { return *device_; }
  const vk::raii::Queue& queue() const { return *queue_; }
  uint32_t queueFamily() const { return queue_family_; }

  // Nanoseconds per timestamp tick; 0 when the queue has no timestamps.
  double timestampPeriodNs() const { return timestamp_period_ns_; }

  // A memory type with all `required` flags, preferring one that also has `preferred`.
  uint32_t memoryType(uint32_t type_bits, vk::MemoryPropertyFlags required,
                      vk::MemoryPropertyFlags preferred) const;

  // Counted by CommandBatch; atomics (and a mutex for the times), as passes on other threads
  // may share the context.
  void countDispatch() const { ++dispatches_; }
  void countSubmit() const { ++submits_; }
  void addDeviceTime(const std::string& stage, double ms) const;
  DeviceWork work() const;

  bool validationEnabled() const { return validation_; }
  // Validation errors reported since creation (or the last takeValidationMessages()).
  std::size_t validationErrorCount() const { return validation_errors_; }
  std::vector<std::string> takeValidationMessages();

 private:
  static VKAPI_ATTR VkBool32 VKAPI_CALL onDebugMessage(VkDebugUtilsMessageSeverityFlagBitsEXT severity,
                                                       VkDebugUtilsMessageTypeFlagsEXT types,
                                                       const VkDebugUtilsMessengerCallbackDataEXT* data,
                                                       void* self);
  vk::DebugUtilsMessengerCreateInfoEXT messengerInfo();

  bool validation_ = false;
  std::atomic<std::size_t> validation_errors_ = 0;
  mutable std::atomic<std::uint64_t> dispatches_ = 0, submits_ = 0;
  mutable std::mutex device_ms_mutex_;
  mutable std::map<std::string, double> device_ms_;
  std::mutex messages_mutex_;
  std::vector<std::string> messages_;

  InstanceBundle bundle_;
  std::unique_ptr<vk::raii::DebugUtilsMessengerEXT> messenger_;
  std::unique_ptr<vk::raii::PhysicalDevice> physical_;
  std::unique_ptr<vk::raii::Device> device_;
  std::unique_ptr<vk::raii::Queue> queue_;
  vk::PhysicalDeviceMemoryProperties memory_properties_;
  DeviceInfo info_;
  uint32_t queue_family_ = 0;
  double timestamp_period_ns_ = 0.0;
};

}  // namespace pirouette::gpu
