// `pirouette devices`: the Vulkan devices the loader reports, the chosen one marked with '*'.
#include <fmt/format.h>

#include "app/commands.h"
#include "gpu/devices.h"

namespace pirouette::app {

void addDevicesCommand(CLI::App& app, const GlobalOptions& options) {
  auto* command = app.add_subcommand("devices", "List Vulkan devices and mark the one pirouette would use");
  command->callback([&options] {
    const auto devices = gpu::listDevices(contextOptions(options));
    if (devices.empty()) {
      fmt::print("no Vulkan device\n");
      return;
    }
    for (const gpu::DeviceInfo& d : devices) {
      fmt::print("{} {}: {} [{}] driver {} ({}), Vulkan {}{}\n", d.chosen ? '*' : ' ', d.index, d.name, d.type,
                 d.driver, d.driver_info, d.api_version, d.usable ? "" : " (not usable: needs Vulkan 1.1 + compute)");
    }
  });
}

}  // namespace pirouette::app
