#pragma once
// What the rest of the program may know about Vulkan devices, without including Vulkan.
#include <cstddef>
#include <string>
#include <vector>

#include "core/error.h"

namespace pirouette::gpu {

// No Vulkan loader, no instance, or no usable device: the CPU backend can take over.
class Unavailable : public Error {
 public:
  using Error::Error;
};

struct ContextOptions {
  // Index into the device list or a case-insensitive part of the device name; empty: the
  // PIROUETTE_DEVICE environment variable, else the best device (discrete > integrated >
  // virtual > CPU).
  std::string device;
  // Khronos validation layer; also on when PIROUETTE_VALIDATION=1.
  bool validation = false;
  // Loader library to dlopen; empty: PIROUETTE_VULKAN_LOADER, else libvulkan.so.1.
  std::string loader;
};

struct DeviceInfo {
  unsigned index = 0;  // position in the driver's enumeration
  std::string name;
  std::string type;  // "discrete", "integrated", "virtual", "cpu", "other"
  std::string driver;
  std::string driver_info;
  std::string api_version;  // "1.3.230"
  bool usable = false;      // Vulkan ≥ 1.1 with a compute queue
  bool chosen = false;      // what ContextOptions would select
};

// Validation errors reported by every Context of this process so far: the CLI exits non-zero
// when a run with PIROUETTE_VALIDATION=1 produced any.
std::size_t validationErrorsInProcess();

// Every device the loader reports, the chosen one marked. Throws Unavailable.
std::vector<DeviceInfo> listDevices(const ContextOptions& options);

}  // namespace pirouette::gpu
