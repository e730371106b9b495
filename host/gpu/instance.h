#pragma once
// Loader, instance and device choice: the part of the Vulkan start-up that both listing devices
// and creating a Context need.
#include <memory>
#include <vector>

#include <vulkan/vulkan_raii.hpp>

#include "gpu/devices.h"

namespace pirouette::gpu {

// The dlopen'ed Vulkan loader, so that a machine without one still runs the CPU path.
class Loader {
 public:
  explicit Loader(const std::string& library);  // throws Unavailable
  ~Loader();
  Loader(const Loader&) = delete;
  Loader& operator=(const Loader&) = delete;
  PFN_vkGetInstanceProcAddr getInstanceProcAddr() const { return get_instance_proc_addr_; }

 private:
  void* handle_ = nullptr;
  PFN_vkGetInstanceProcAddr get_instance_proc_addr_ = nullptr;
};

struct InstanceBundle {
  std::unique_ptr<Loader> loader;
  std::unique_ptr<vk::raii::Context> context;
  std::unique_ptr<vk::raii::Instance> instance;
};

// Throws Unavailable when there is no loader or no instance; Error when validation is asked
// for and the layer is not installed.
InstanceBundle createInstance(const ContextOptions& options, bool validation,
                              const vk::DebugUtilsMessengerCreateInfoEXT* messenger_info);

bool validationRequested(const ContextOptions& options);

DeviceInfo describe(const vk::raii::PhysicalDevice& device, unsigned index);

// Index of the device the options select among `devices`; throws Unavailable when there is
// none, Error when the selector matches nothing usable.
unsigned chooseDevice(const std::vector<DeviceInfo>& devices, const ContextOptions& options);

}  // namespace pirouette::gpu
