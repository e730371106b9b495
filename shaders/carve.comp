#version 450
// The hierarchical colour visual hull (paper §5.2), one level per dispatch: see
// pipelines/carve/carve_layout.h for the algorithm; pipelines/carve/carve_cpu.cc is the same
// arithmetic on the CPU.
#extension GL_GOOGLE_include_directive : require

#include "pipelines/carve/carve_layout.h"

layout(local_size_x = CARVE_GROUP_SIZE) in;

layout(std430, binding = CARVE_BINDING_CAMERAS) readonly buffer Cameras { CarveCamera cameras[]; };
layout(std430, binding = CARVE_BINDING_PIXELS) readonly buffer Pixels { uint pixels[]; };
layout(std430, binding = CARVE_BINDING_BACKGROUND) readonly buffer Background { BackgroundStats background[]; };
layout(std430, binding = CARVE_BINDING_CELLS) buffer Cells { uint cells[]; };
layout(std430, binding = CARVE_BINDING_STATE) buffer State { uint state[]; };
layout(std430, binding = CARVE_BINDING_VOXELS) writeonly buffer Voxels { Voxel voxels[]; };
layout(push_constant) uniform Push { CarveParams params; };

const uint kEmpty = 0u, kPartial = 1u, kFull = 2u;

bool project(CarveCamera c, vec3 p, out vec2 pixel) {
  // Written out rather than dot(), in the CPU reference's order, so both round alike.
  const float xc = c.row0.x * p.x + c.row0.y * p.y + c.row0.z * p.z + c.row0.w;
  const float yc = c.row1.x * p.x + c.row1.y * p.y + c.row1.z * p.z + c.row1.w;
  const float zc = c.row2.x * p.x + c.row2.y * p.y + c.row2.z * p.z + c.row2.w;
  if (zc <= 1e-6) return false;
  const float x = xc / zc, y = yc / zc;
  const float r2 = x * x + y * y;
  const float radial = 1.0 + r2 * (c.distortion.x + r2 * (c.distortion.y + r2 * c.extra.x));
  const float xd = x * radial + 2.0 * c.distortion.z * x * y + c.distortion.w * (r2 + 2.0 * x * x);
  const float yd = y * radial + c.distortion.z * (r2 + 2.0 * y * y) + 2.0 * c.distortion.w * x * y;
  pixel = vec2(c.focal_centre.x * xd + c.focal_centre.z, c.focal_centre.y * yd + c.focal_centre.w);
  return true;
}

bool foreground(uint index) {
  const uint pixel = pixels[index];
  if (params.use_silhouettes != 0u) return (pixel >> 24) > 127u;
  const vec3 colour = vec3(float(pixel & 255u), float((pixel >> 8) & 255u), float((pixel >> 16) & 255u));
  const vec3 mean = background[index].mean.xyz, inv_sigma = background[index].inv_sigma.xyz;
  const vec3 e = mean * inv_sigma;
  // Summed in channel order, as the CPU reference does, so both round alike.
  const float numerator = colour.x * inv_sigma.x * e.x + colour.y * inv_sigma.y * e.y + colour.z * inv_sigma.z * e.z;
  const float denominator = e.x * e.x + e.y * e.y + e.z * e.z;
  const float alpha = denominator > 1e-6 ? numerator / denominator : 1.0;
  const vec3 d = (colour - alpha * mean) * inv_sigma;
  const float chroma2 = d.x * d.x + d.y * d.y + d.z * d.z;
  return chroma2 > params.chroma_threshold * params.chroma_threshold || alpha < params.darkest_shadow ||
         alpha > params.brightest;
}

uvec3 decode(uint cell) {
  return uvec3(cell & CARVE_AXIS_MASK, (cell >> CARVE_AXIS_BITS) & CARVE_AXIS_MASK, (cell >> (2 * CARVE_AXIS_BITS)) & CARVE_AXIS_MASK);
}

uint encode(uvec3 c) { return c.x | (c.y << CARVE_AXIS_BITS) | (c.z << (2 * CARVE_AXIS_BITS)); }

vec3 cellLow(uint cell, float size) { return params.origin_voxel.xyz + vec3(decode(cell)) * size; }

// The pixel rectangle a cell's corners project to in one camera (x0, x1, y0, y1); false when
// a corner is behind the camera (then the camera cannot judge the cell).
bool footprint(CarveCamera camera, vec3 low, float size, out ivec4 rect) {
  vec2 lo = vec2(1e30), hi = vec2(-1e30);
  for (uint corner = 0u; corner < 8u; ++corner) {
    vec2 pixel;
    if (!project(camera, low + vec3(float(corner & 1u), float((corner >> 1) & 1u), float(corner >> 2)) * size, pixel)) return false;
    lo = min(lo, pixel);
    hi = max(hi, pixel);
  }
  const int width = int(camera.image.y), height = int(camera.image.z);
  rect = ivec4(max(0, int(floor(lo.x + 0.5))), min(width - 1, int(floor(hi.x + 0.5))), max(0, int(floor(lo.y + 0.5))),
               min(height - 1, int(floor(hi.y + 0.5))));
  return true;
}

uint cellCoverage(uint cell, uint level) {
  const float size = params.origin_voxel.w * float(1u << (params.coarse_dims.w - level));
  const vec3 low = cellLow(cell, size);
  bool all_full = true;
  for (uint camera_index = 0u; camera_index < params.camera_count; ++camera_index) {
    const CarveCamera camera = cameras[camera_index];
    ivec4 rect;
    if (!footprint(camera, low, size, rect)) {
      all_full = false;
      continue;
    }
    if (rect.x > rect.y || rect.z > rect.w) return kEmpty;  // outside this camera's image
    const int width = int(camera.image.y);
    bool any_foreground = false, any_background = false;
    for (int y = rect.z; y <= rect.w && !(any_foreground && any_background); ++y)
      for (int x = rect.x; x <= rect.y && !(any_foreground && any_background); ++x) {
        const bool fg = foreground(camera.image.x + uint(y * width + x));
        any_foreground = any_foreground || fg;
        any_background = any_background || !fg;
      }
    if (!any_foreground) return kEmpty;
    all_full = all_full && !any_background;
  }
  return all_full ? kFull : kPartial;
}

// A finest voxel stays when at least half of its footprint is foreground in every camera that
// can judge it.
bool mostlyForeground(uint cell) {
  const float size = params.origin_voxel.w;
  const vec3 low = cellLow(cell, size);
  for (uint camera_index = 0u; camera_index < params.camera_count; ++camera_index) {
    const CarveCamera camera = cameras[camera_index];
    ivec4 rect;
    if (!footprint(camera, low, size, rect)) continue;
    if (rect.x > rect.y || rect.z > rect.w) return false;
    const int width = int(camera.image.y);
    uint foreground_pixels = 0u, pixel_count = 0u;
    for (int y = rect.z; y <= rect.w; ++y)
      for (int x = rect.x; x <= rect.y; ++x) {
        foreground_pixels += foreground(camera.image.x + uint(y * width + x)) ? 1u : 0u;
        ++pixel_count;
      }
    if (2u * foreground_pixels < pixel_count) return false;
  }
  return true;
}

void keepVoxel(uint cell) {
  const bool full = (cell & CARVE_FULL_BIT) != 0u;
  if (!full && !mostlyForeground(cell)) return;
  const vec3 centre = params.origin_voxel.xyz + (vec3(decode(cell)) + 0.5) * params.origin_voxel.w;
  uvec3 sum = uvec3(0u);
  uint seen = 0u;
  for (uint camera_index = 0u; camera_index < params.camera_count; ++camera_index) {
    const CarveCamera camera = cameras[camera_index];
    const int width = int(camera.image.y), height = int(camera.image.z);
    vec2 pixel;
    if (!project(camera, centre, pixel)) continue;
    const int x = int(floor(pixel.x + 0.5)), y = int(floor(pixel.y + 0.5));
    if (x < 0 || x >= width || y < 0 || y >= height) continue;
    const uint value = pixels[camera.image.x + uint(y * width + x)];
    sum += uvec3((value >> 16) & 255u, (value >> 8) & 255u, value & 255u);  // BGR → RGB
    ++seen;
  }
  if (seen == 0u) return;
  const uint slot = atomicAdd(state[CARVE_STATE_VOXELS], 1u);
  if (slot >= params.max_voxels) {
    state[CARVE_STATE_OVERFLOW] = 1u;
    return;
  }
  const uvec3 mean = sum / seen;
  voxels[slot] = Voxel(cell & ~CARVE_FULL_BIT, mean.x | (mean.y << 8) | (mean.z << 16) | (seen << 24), 0u, 0u);
}

// After level `level`: the next level runs 8 invocations per cell kept, and writes the list
// this level read, so that list's count starts again from zero.
void prepare() {
  const uint kept = min(state[CARVE_STATE_COUNT(params.level % 2u)], params.max_cells);
  state[CARVE_STATE_INDIRECT] = (8u * kept + CARVE_GROUP_SIZE - 1u) / CARVE_GROUP_SIZE;
  state[CARVE_STATE_INDIRECT + 1u] = 1u;
  state[CARVE_STATE_INDIRECT + 2u] = 1u;
  state[CARVE_STATE_COUNT((params.level + 1u) % 2u)] = 0u;
}

void main() {
  if (params.mode == CARVE_MODE_PREPARE) {
    if (gl_GlobalInvocationID.x == 0u) prepare();
    return;
  }
  const uint id = gl_GlobalInvocationID.x;
  const uint levels = params.coarse_dims.w;
  uint cell;
  if (params.level == 0u) {
    const uvec3 dims = params.coarse_dims.xyz;
    if (id >= dims.x * dims.y * dims.z) return;
    cell = encode(uvec3(id % dims.x, (id / dims.x) % dims.y, id / (dims.x * dims.y)));
  } else {
    const uint input_list = (params.level + 1u) % 2u;
    const uint parent_index = id >> 3;
    if (parent_index >= min(state[CARVE_STATE_COUNT(input_list)], params.max_cells)) return;
    const uint parent = cells[input_list * params.max_cells + parent_index];
    const uint child = id & 7u;
    cell = encode(2u * decode(parent) + uvec3(child & 1u, (child >> 1) & 1u, child >> 2)) | (parent & CARVE_FULL_BIT);
  }
  if (params.level == levels) {
    keepVoxel(cell);
    return;
  }
  if ((cell & CARVE_FULL_BIT) == 0u) {
    const uint coverage = cellCoverage(cell, params.level);
    if (coverage == kEmpty) return;
    if (coverage == kFull) cell |= CARVE_FULL_BIT;
  }
  const uint output_list = params.level % 2u;
  const uint slot = atomicAdd(state[CARVE_STATE_COUNT(output_list)], 1u);
  if (slot >= params.max_cells) {
    state[CARVE_STATE_OVERFLOW] = 1u;
    return;
  }
  cells[output_list * params.max_cells + slot] = cell;
}
