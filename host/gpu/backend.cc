#include "gpu/backend.h"

#include <spdlog/spdlog.h>

#include "core/parallel.h"
#include "gpu/context.h"

namespace pirouette::gpu {

BackendKind parseBackendKind(std::string_view text) {
  if (text == "auto") return BackendKind::kAuto;
  if (text == "cpu") return BackendKind::kCpu;
  if (text == "vulkan") return BackendKind::kVulkan;
  throw Error(fmt::format("unknown backend '{}' (expected auto, cpu or vulkan)", text));
}

std::string_view toString(BackendKind kind) {
  switch (kind) {
    case BackendKind::kAuto: return "auto";
    case BackendKind::kCpu: return "cpu";
    case BackendKind::kVulkan: return "vulkan";
  }
  return "?";
}

Backend Backend::open(BackendKind kind, const ContextOptions& options) {
  if (kind == BackendKind::kCpu) return cpu();
  try {
    return vulkan(std::make_shared<Context>(options));
  } catch (const Unavailable& e) {
    if (kind == BackendKind::kVulkan) throw Unavailable(fmt::format("--backend vulkan: {}", e.what()));
    spdlog::warn("{}: using the CPU reference backend", e.what());
    return cpu();
  }
}

const std::shared_ptr<Context>& Backend::context() const {
  if (!context_) throw Error("the CPU backend has no Vulkan context");
  return context_;
}

std::string Backend::describe() const {
  if (context_) return "vulkan: " + context_->info().name;
  return fmt::format("cpu: reference, {} threads", cpuThreadCount());
}

DeviceWork Backend::work() const { return context_ ? context_->work() : DeviceWork{}; }

}  // namespace pirouette::gpu
