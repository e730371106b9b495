#pragma once
#include <cstdint>
#include <span>
#include <string_view>

namespace pirouette::gpu {

// The SPIR-V of a shader compiled at build time (see cmake/PirouetteShaders.cmake), by its
// file stem: embeddedShader("particle_kl") for shaders/particle_kl.comp. Throws Error if absent.
std::span<const std::uint32_t> embeddedShader(std::string_view name);

}  // namespace pirouette::gpu
