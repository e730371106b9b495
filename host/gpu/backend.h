#pragma once
// The choice between the Vulkan passes and their CPU references (`--backend`), made once per
// run. Does not include Vulkan: code outside gpu/ and pipelines/ only sees this.
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <string_view>

#include "gpu/devices.h"

namespace pirouette::gpu {

class Context;

enum class BackendKind { kAuto, kCpu, kVulkan };

// Device work recorded and submitted so far (all zero on the CPU backend): what `bench track`
// reports per frame, since every dispatch beyond the first of a submission should be a reason.
struct DeviceWork {
  std::uint64_t dispatches = 0;  // direct and indirect
  std::uint64_t submits = 0;
  // Device time (timestamps) per CommandBatch stage name — a pass's own ("carve", "blob_em",
  // "particle_kl") — summed over every submission; empty without timestamps.
  std::map<std::string, double> device_ms;
};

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
  DeviceWork work() const;

 private:
  explicit Backend(std::shared_ptr<Context> context) : context_(std::move(context)) {}
  std::shared_ptr<Context> context_;
};

}  // namespace pirouette::gpu
