#include "gpu/instance.h"

#include <dlfcn.h>

#include <algorithm>
#include <cctype>
#include <cstdlib>

#include <fmt/format.h>

namespace pirouette::gpu {
namespace {

constexpr const char* kValidationLayer = "VK_LAYER_KHRONOS_validation";
constexpr const char* kDefaultLoader = "libvulkan.so.1";

std::string envOr(const char* name, const std::string& fallback) {
  const char* value = std::getenv(name);
  return value && *value ? std::string(value) : fallback;
}

std::string versionString(uint32_t version) {
  return fmt::format("{}.{}.{}", VK_API_VERSION_MAJOR(version), VK_API_VERSION_MINOR(version),
                     VK_API_VERSION_PATCH(version));
}

std::string typeName(vk::PhysicalDeviceType type) {
  switch (type) {
    case vk::PhysicalDeviceType::eDiscreteGpu: return "discrete";
    case vk::PhysicalDeviceType::eIntegratedGpu: return "integrated";
    case vk::PhysicalDeviceType::eVirtualGpu: return "virtual";
    case vk::PhysicalDeviceType::eCpu: return "cpu";
    default: return "other";
  }
}

int typeRank(const std::string& type) {
  static const std::vector<std::string> order = {"discrete", "integrated", "virtual", "cpu", "other"};
  return static_cast<int>(std::find(order.begin(), order.end(), type) - order.begin());
}

std::string lower(std::string text) {
  std::transform(text.begin(), text.end(), text.begin(), [](unsigned char c) { return std::tolower(c); });
  return text;
}

bool isIndex(const std::string& text) {
  return !text.empty() && std::all_of(text.begin(), text.end(), [](unsigned char c) { return std::isdigit(c); });
}

}  // namespace

Loader::Loader(const std::string& library) {
  handle_ = dlopen(library.c_str(), RTLD_NOW | RTLD_LOCAL);
  if (!handle_) throw Unavailable(fmt::format("no Vulkan loader ({})", dlerror()));
  get_instance_proc_addr_ =
      reinterpret_cast<PFN_vkGetInstanceProcAddr>(dlsym(handle_, "vkGetInstanceProcAddr"));
  if (!get_instance_proc_addr_) {
    dlclose(handle_);
    throw Unavailable(fmt::format("{} has no vkGetInstanceProcAddr", library));
  }
}

Loader::~Loader() { dlclose(handle_); }

bool validationRequested(const ContextOptions& options) {
  return options.validation || envOr("PIROUETTE_VALIDATION", "0") == "1";
}

InstanceBundle createInstance(const ContextOptions& options, bool validation,
                              const vk::DebugUtilsMessengerCreateInfoEXT* messenger_info) {
  InstanceBundle bundle;
  bundle.loader = std::make_unique<Loader>(options.loader.empty() ? envOr("PIROUETTE_VULKAN_LOADER", kDefaultLoader)
                                                                  : options.loader);
  bundle.context = std::make_unique<vk::raii::Context>(bundle.loader->getInstanceProcAddr());

  std::vector<const char*> layers;
  std::vector<const char*> extensions;
  if (validation) {
    const auto available = bundle.context->enumerateInstanceLayerProperties();
    const bool found = std::any_of(available.begin(), available.end(), [](const vk::LayerProperties& layer) {
      return std::string_view(layer.layerName.data()) == kValidationLayer;
    });
    if (!found) {
      throw Error(fmt::format("validation asked for, but {} is not installed (Debian: vulkan-validationlayers)",
                              kValidationLayer));
    }
    layers.push_back(kValidationLayer);
    extensions.push_back(VK_EXT_DEBUG_UTILS_EXTENSION_NAME);
  }

  const vk::ApplicationInfo app_info("pirouette", 1, "pirouette", 1, VK_API_VERSION_1_1);
  vk::InstanceCreateInfo create_info({}, &app_info, layers, extensions);
  if (validation && messenger_info) create_info.pNext = messenger_info;
  try {
    bundle.instance = std::make_unique<vk::raii::Instance>(*bundle.context, create_info);
  } catch (const vk::SystemError& e) {
    throw Unavailable(fmt::format("no Vulkan instance ({})", e.what()));
  }
  return bundle;
}

DeviceInfo describe(const vk::raii::PhysicalDevice& device, unsigned index) {
  const auto chain = device.getProperties2<vk::PhysicalDeviceProperties2, vk::PhysicalDeviceDriverProperties>();
  const auto& properties = chain.get<vk::PhysicalDeviceProperties2>().properties;
  const auto& driver = chain.get<vk::PhysicalDeviceDriverProperties>();
  DeviceInfo info;
  info.index = index;
  info.name = properties.deviceName.data();
  info.type = typeName(properties.deviceType);
  info.driver = driver.driverName.data();
  info.driver_info = driver.driverInfo.data();
  info.api_version = versionString(properties.apiVersion);
  const auto families = device.getQueueFamilyProperties();
  const bool has_compute = std::any_of(families.begin(), families.end(), [](const vk::QueueFamilyProperties& f) {
    return static_cast<bool>(f.queueFlags & vk::QueueFlagBits::eCompute);
  });
  info.usable = has_compute && properties.apiVersion >= VK_API_VERSION_1_1;
  return info;
}

unsigned chooseDevice(const std::vector<DeviceInfo>& devices, const ContextOptions& options) {
  if (devices.empty()) throw Unavailable("no Vulkan device");
  const std::string selector = options.device.empty() ? envOr("PIROUETTE_DEVICE", "") : options.device;
  std::vector<const DeviceInfo*> candidates;
  for (const DeviceInfo& d : devices) {
    const bool matches = selector.empty() || (isIndex(selector) ? d.index == std::stoul(selector)
                                                                : lower(d.name).find(lower(selector)) != std::string::npos);
    if (matches && d.usable) candidates.push_back(&d);
  }
  if (candidates.empty()) {
    if (selector.empty()) throw Unavailable("no Vulkan device with Vulkan 1.1 and a compute queue");
    std::string names;
    for (const DeviceInfo& d : devices) names += fmt::format("{}{}: {}", names.empty() ? "" : ", ", d.index, d.name);
    throw Error(fmt::format("no usable Vulkan device matches '{}' (devices: {})", selector, names));
  }
  const auto best = std::min_element(candidates.begin(), candidates.end(), [](const DeviceInfo* a, const DeviceInfo* b) {
    return typeRank(a->type) < typeRank(b->type);
  });
  return (*best)->index;
}

}  // namespace pirouette::gpu
