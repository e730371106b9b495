#pragma once
// The choice between the Vulkan passes and their CPU references (`--backend`), made once per
// run. Does not include Vulkan: code outside gpu/ and pipelines/ only sees this.
#include <memory>
#include <string>
#include <string_view>

#include "gpu/devices.h"

namespace pirouette::gpu {

class Context;

enum class BackendKind { kAuto, kCpu, kVulkan };

BackendKind parseBackendKind(std::string_view text);  // "auto" | "cpu" | "vulkan"; throws Error
std::string_view toString(BackendKind kind);

class Backend {
 public:
  // kAuto: Vulkan when a device exists, else one log line saying why and the CPU reference.
  // kVulkan: throws Unavailable/Error with the reason. kCpu: never touches Vulkan.
  static Backend open(BackendKind kind, const ContextOptions& options = {});
  static Backend cpu() { return Backend(nullptr); }
  static Backend vulkan(std::shared_ptr<Context> context) { return Backend(std::move(context)); }

  bool isVulkan() const { return context_ != nullptr; }
  // The device, shared: passes keep it alive for as long as they exist. Throws Error on the
  // CPU backend.
  const std::shared_ptr<Context>& context() const;
  // "vulkan: llvmpipe (LLVM 15.0.6, 256 bits)" or "cpu: reference, 2 threads".
  std::string describe() const;

 private:
  explicit Backend(std::shared_ptr<Context> context) : context_(std::move(context)) {}
  std::shared_ptr<Context> context_;
};

}  // namespace pirouette::gpu
