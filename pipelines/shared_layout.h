// Lets one header define the structs a shader and its host class share (DESIGN §2: one
// definition per struct). Included from GLSL (std430 rules) and from C++.
//
// Rules for shared structs, so that std430 and the C++ layout agree by construction:
//   - members are vec4 / uvec4 (16-byte aligned) or 4-byte scalars (uint, float) only;
//   - scalars are grouped in fours, so every struct is a multiple of 16 bytes;
//   - each struct is followed by PIROUETTE_CHECK_SIZE / PIROUETTE_CHECK_OFFSET lines, which
//     are static_asserts in C++ and vanish in GLSL.
#ifndef PIROUETTE_PIPELINES_SHARED_LAYOUT_H
#define PIROUETTE_PIPELINES_SHARED_LAYOUT_H  // include guard, not #pragma once: GLSL includes this too
#ifdef __cplusplus
#include <cstddef>
#include <cstdint>

namespace pirouette::glsl {
using uint = std::uint32_t;
struct alignas(16) vec4 {
  float x, y, z, w;
};
struct alignas(16) uvec4 {
  uint x, y, z, w;
};
}  // namespace pirouette::glsl

#define PIROUETTE_SHARED_BEGIN(name) \
  namespace pirouette::name {        \
  using namespace ::pirouette::glsl;
#define PIROUETTE_SHARED_END }
#define PIROUETTE_CHECK_SIZE(type, bytes) static_assert(sizeof(type) == (bytes), #type " size");
#define PIROUETTE_CHECK_OFFSET(type, member, bytes) \
  static_assert(offsetof(type, member) == (bytes), #type "." #member " offset");
#else
#define PIROUETTE_SHARED_BEGIN(name)
#define PIROUETTE_SHARED_END
#define PIROUETTE_CHECK_SIZE(type, bytes)
#define PIROUETTE_CHECK_OFFSET(type, member, bytes)
#endif

#endif  // PIROUETTE_PIPELINES_SHARED_LAYOUT_H
