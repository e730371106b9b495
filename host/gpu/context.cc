#include "gpu/context.h"

#include <spdlog/spdlog.h>

namespace pirouette::gpu {
namespace {
std::atomic<std::size_t> process_validation_errors = 0;
}  // namespace

std::size_t validationErrorsInProcess() { return process_validation_errors; }

Context::Context(const ContextOptions& options) : validation_(validationRequested(options)) {
  const auto messenger_info = messengerInfo();
  bundle_ = createInstance(options, validation_, &messenger_info);
  if (validation_) {
    messenger_ = std::make_unique<vk::raii::DebugUtilsMessengerEXT>(*bundle_.instance, messenger_info);
  }

  vk::raii::PhysicalDevices physical(*bundle_.instance);
  std::vector<DeviceInfo> devices;
  for (unsigned i = 0; i < physical.size(); ++i) devices.push_back(describe(physical[i], i));
  const unsigned chosen = chooseDevice(devices, options);
  info_ = devices[chosen];
  info_.chosen = true;
  physical_ = std::make_unique<vk::raii::PhysicalDevice>(std::move(physical[chosen]));

  const auto families = physical_->getQueueFamilyProperties();
  // Prefer a compute-only family (async compute on discrete GPUs); any compute family will do.
  int best = -1;
  for (uint32_t i = 0; i < families.size(); ++i) {
    if (!(families[i].queueFlags & vk::QueueFlagBits::eCompute)) continue;
    const bool compute_only = !(families[i].queueFlags & vk::QueueFlagBits::eGraphics);
    if (best < 0 || compute_only) best = static_cast<int>(i);
    if (compute_only) break;
  }
  queue_family_ = static_cast<uint32_t>(best);

  const float priority = 1.0f;
  const vk::DeviceQueueCreateInfo queue_info({}, queue_family_, 1, &priority);
  device_ = std::make_unique<vk::raii::Device>(*physical_, vk::DeviceCreateInfo({}, queue_info));
  queue_ = std::make_unique<vk::raii::Queue>(*device_, queue_family_, 0);
  memory_properties_ = physical_->getMemoryProperties();

  if (families[queue_family_].timestampValidBits > 0) {
    timestamp_period_ns_ = physical_->getProperties().limits.timestampPeriod;
  }
  spdlog::debug("vulkan: {} ({}, {}), queue family {}, validation {}", info_.name, info_.driver,
                info_.api_version, queue_family_, validation_ ? "on" : "off");
}

Context::~Context() = default;

uint32_t Context::memoryType(uint32_t type_bits, vk::MemoryPropertyFlags required,
                             vk::MemoryPropertyFlags preferred) const {
  int fallback = -1;
  for (uint32_t i = 0; i < memory_properties_.memoryTypeCount; ++i) {
    if (!(type_bits & (1u << i))) continue;
    const auto flags = memory_properties_.memoryTypes[i].propertyFlags;
    if ((flags & required) != required) continue;
    if ((flags & preferred) == preferred) return i;
    if (fallback < 0) fallback = static_cast<int>(i);
  }
  if (fallback < 0) throw Error(fmt::format("{} has no memory type with {}", info_.name, vk::to_string(required)));
  return static_cast<uint32_t>(fallback);
}

void Context::addDeviceTime(const std::string& stage, double ms) const {
  std::lock_guard lock(device_ms_mutex_);
  device_ms_[stage] += ms;
}

DeviceWork Context::work() const {
  std::lock_guard lock(device_ms_mutex_);
  return {dispatches_.load(), submits_.load(), device_ms_};
}

std::vector<std::string> Context::takeValidationMessages() {
  std::lock_guard lock(messages_mutex_);
  validation_errors_ = 0;
  return std::exchange(messages_, {});
}

vk::DebugUtilsMessengerCreateInfoEXT Context::messengerInfo() {
  using Severity = vk::DebugUtilsMessageSeverityFlagBitsEXT;
  using Type = vk::DebugUtilsMessageTypeFlagBitsEXT;
  return vk::DebugUtilsMessengerCreateInfoEXT(
      {}, Severity::eWarning | Severity::eError, Type::eGeneral | Type::eValidation | Type::ePerformance,
      &Context::onDebugMessage, this);
}

VKAPI_ATTR VkBool32 VKAPI_CALL Context::onDebugMessage(VkDebugUtilsMessageSeverityFlagBitsEXT severity,
                                                       VkDebugUtilsMessageTypeFlagsEXT types,
                                                       const VkDebugUtilsMessengerCallbackDataEXT* data,
                                                       void* self) {
  auto* context = static_cast<Context*>(self);
  const bool error = severity & VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT;
  const bool validation = types & VK_DEBUG_UTILS_MESSAGE_TYPE_VALIDATION_BIT_EXT;
  if (error && validation) {
    ++context->validation_errors_;
    ++process_validation_errors;
    std::lock_guard lock(context->messages_mutex_);
    context->messages_.emplace_back(data->pMessage);
    spdlog::error("vulkan validation: {}", data->pMessage);
  } else {
    spdlog::debug("vulkan: {}", data->pMessage);
  }
  return VK_FALSE;
}

}  // namespace pirouette::gpu
