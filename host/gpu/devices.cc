#include "gpu/devices.h"

#include "gpu/instance.h"

namespace pirouette::gpu {

std::vector<DeviceInfo> listDevices(const ContextOptions& options) {
  const InstanceBundle bundle = createInstance(options, /*validation=*/false, nullptr);
  const vk::raii::PhysicalDevices physical(*bundle.instance);
  std::vector<DeviceInfo> devices;
  for (unsigned i = 0; i < physical.size(); ++i) devices.push_back(describe(physical[i], i));
  if (!devices.empty()) devices[chooseDevice(devices, options)].chosen = true;
  return devices;
}

}  // namespace pirouette::gpu
