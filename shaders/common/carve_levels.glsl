// The levels of the hierarchical colour visual hull (paper §5.2), one per dispatch, after
// carve_classify.comp's two: see pipelines/carve/carve_layout.h for the algorithm;
// pipelines/carve/carve_cpu.cc is the same arithmetic on the CPU. Compiled twice: carve.comp
// (CARVE_FINEST 0) for the levels above the finest, which keep cells for the next level, and
// carve_finest.comp (CARVE_FINEST 1) for the finest, which keeps voxels: each shader without
// the other's code runs faster on lavapipe (carve_layout.h).
#ifndef PIROUETTE_SHADERS_COMMON_CARVE_LEVELS_GLSL
#define PIROUETTE_SHADERS_COMMON_CARVE_LEVELS_GLSL

#include "pipelines/carve/carve_layout.h"

layout(local_size_x = CARVE_GROUP_SIZE) in;

layout(std430, binding = CARVE_BINDING_CAMERAS) readonly buffer Cameras { CarveCamera cameras[]; };
layout(std430, binding = CARVE_BINDING_PIXELS) readonly buffer Pixels { uint pixels[]; };
layout(std430, binding = CARVE_BINDING_CELLS) buffer Cells { uint cells[]; };
layout(std430, binding = CARVE_BINDING_STATE) buffer State { uint state[]; };
layout(std430, binding = CARVE_BINDING_VOXELS) writeonly buffer Voxels { Voxel voxels[]; };
layout(std430, binding = CARVE_BINDING_COUNTS) readonly buffer Counts { uint counts[]; };
layout(std430, binding = CARVE_BINDING_ROW_COUNTS) readonly buffer RowCounts { uint row_counts[]; };
layout(push_constant) uniform Push { CarveParams params; };


// The pixel of a point in camera coordinates (OpenCV's distortion); false behind the camera.
bool projectCamera(CarveCamera c, float xc, float yc, float zc, out vec2 pixel) {
  if (zc <= 1e-6) return false;
  const float x = xc / zc, y = yc / zc;
  const float r2 = x * x + y * y;
  const float radial = 1.0 + r2 * (c.distortion.x + r2 * (c.distortion.y + r2 * c.extra.x));
  const float xd = x * radial + 2.0 * c.distortion.z * x * y + c.distortion.w * (r2 + 2.0 * x * x);
  const float yd = y * radial + c.distortion.z * (r2 + 2.0 * y * y) + 2.0 * c.distortion.w * x * y;
  pixel = vec2(c.focal_centre.x * xd + c.focal_centre.z, c.focal_centre.y * yd + c.focal_centre.w);
  return true;
}


uvec3 decode(uint cell) {
  return uvec3(cell & CARVE_AXIS_MASK, (cell >> CARVE_AXIS_BITS) & CARVE_AXIS_MASK, (cell >> (2 * CARVE_AXIS_BITS)) & CARVE_AXIS_MASK);
}

uint encode(uvec3 c) { return c.x | (c.y << CARVE_AXIS_BITS) | (c.z << (2 * CARVE_AXIS_BITS)); }

// A level's lattice offset: the box's first coarse cell in the bigger grid, in that level's cells.
uvec3 latticeOffset(uint level) { return uvec3(params.coarse_offset_x, params.coarse_offset_y, params.coarse_offset_z) << level; }

// A lattice point of a level: origin + (index + offset) × size, the one formula every cell corner
// uses (so corners shared by neighbouring cells, and by a box and its bigger grid, are the same
// float point; the CPU reference alike).
vec3 latticePoint(uvec3 index, uint level, float size) { return params.origin_voxel.xyz + vec3(index + latticeOffset(level)) * size; }

// The pixel rectangle (x0, x1, y0, y1) of projected corners' bounds lo..hi, clipped to the image.
ivec4 pixelRect(CarveCamera camera, vec2 lo, vec2 hi) {
  const int width = int(camera.image.y), height = int(camera.image.z);
  return ivec4(max(0, int(floor(lo.x + 0.5))), min(width - 1, int(floor(hi.x + 0.5))), max(0, int(floor(lo.y + 0.5))),
               min(height - 1, int(floor(hi.y + 0.5))));
}

// The foreground pixels of an image rectangle (x0, x1, y0, y1, inclusive) from the camera's
// summed-area table: four reads. Pixels outside the window count as background.
uint foregroundCount(CarveCamera camera, ivec4 rect) {
  const ivec4 window = ivec4(camera.window);
  const int x0 = max(rect.x, window.x) - window.x, x1 = min(rect.y, window.x + window.z - 1) - window.x;
  const int y0 = max(rect.z, window.y) - window.y, y1 = min(rect.w, window.y + window.w - 1) - window.y;
  if (x0 > x1 || y0 > y1) return 0u;
  const uint stride = camera.window.z + 1u;
  const uint top = camera.image.w + uint(y0) * stride, bottom = camera.image.w + uint(y1 + 1) * stride;
  return counts[bottom + uint(x1 + 1)] - counts[bottom + uint(x0)] - counts[top + uint(x1 + 1)] + counts[top + uint(x0)];
}

// The foreground pixels of row y between columns x0 and x1 (inclusive) from the camera's row
// counts: two reads. Pixels outside the window count as background.
uint rowForegroundCount(CarveCamera camera, int y, int x0, int x1) {
  const ivec4 window = ivec4(camera.window);
  const int from = max(x0, window.x) - window.x, to = min(x1, window.x + window.z - 1) - window.x;
  if (from > to || y < window.y || y >= window.y + window.w) return 0u;
  const uint row = camera.image.w + uint(y - window.y + 1) * (camera.window.z + 1u);
  return row_counts[row + uint(to + 1)] - row_counts[row + uint(from)];
}

uint rectArea(ivec4 rect) { return uint((rect.y - rect.x + 1) * (rect.w - rect.z + 1)); }

// The outline of a finest voxel's 8 projected corners (corner k at (k & 1, k >> 1 & 1, k >> 2))
// as the shape a parallelepiped projects to: centre, three half-edges, and each half-edge's
// reach Σ_j |e_i × e_j|: p is inside when |e_i × (p − centre)| ≤ reach_i for all three (the CPU
// reference's Outline, the same arithmetic).
struct Outline {
  vec2 centre;
  vec2 half_edge[3];
  float reach[3];
  float inverse_v[3];  // 1 / half_edge.y (0 when it is level)
};

float cross2(vec2 a, vec2 b) { return a.x * b.y - a.y * b.x; }

Outline outlineOf(vec2 k[8]) {
  Outline o;
  o.centre = (((k[0] + k[1]) + (k[2] + k[3])) + ((k[4] + k[5]) + (k[6] + k[7]))) * 0.125;
  o.half_edge[0] = (((k[1] - k[0]) + (k[3] - k[2])) + ((k[5] - k[4]) + (k[7] - k[6]))) * 0.125;
  o.half_edge[1] = (((k[2] - k[0]) + (k[3] - k[1])) + ((k[6] - k[4]) + (k[7] - k[5]))) * 0.125;
  o.half_edge[2] = (((k[4] - k[0]) + (k[5] - k[1])) + ((k[6] - k[2]) + (k[7] - k[3]))) * 0.125;
  const float c01 = abs(cross2(o.half_edge[0], o.half_edge[1])), c02 = abs(cross2(o.half_edge[0], o.half_edge[2])),
              c12 = abs(cross2(o.half_edge[1], o.half_edge[2]));
  o.reach[0] = c01 + c02;
  o.reach[1] = c01 + c12;
  o.reach[2] = c02 + c12;
  [[unroll]] for (uint i = 0u; i < 3u; ++i) o.inverse_v[i] = o.half_edge[i].y == 0.0 ? 0.0 : 1.0 / o.half_edge[i].y;
  return o;
}

// The pixels of row y between columns x0 and x1 whose centre lies in the outline (first, last;
// first > last: none).
ivec2 outlineSpan(Outline o, int y, int x0, int x1) {
  const float dv = float(y) - o.centre.y;
  float low = -1e30, high = 1e30;  // of x − centre.x
  [[unroll]] for (uint i = 0u; i < 3u; ++i) {
    const float a = o.half_edge[i].x * dv;
    const float d0 = (a - o.reach[i]) * o.inverse_v[i], d1 = (a + o.reach[i]) * o.inverse_v[i];
    // A level half-edge bounds no column: its slab holds the whole row or none of it.
    const bool level = o.inverse_v[i] == 0.0, level_miss = level && abs(a) > o.reach[i];
    low = level_miss ? 1e30 : (level ? low : max(low, min(d0, d1)));
    high = level ? high : min(high, max(d0, d1));
  }
  const float from = max(float(x0), ceil(o.centre.x + low)), to = min(float(x1), floor(o.centre.x + high));
  return from > to ? ivec2(1, 0) : ivec2(int(from), int(to));
}

// Whether at least half of the pixels a finest voxel paints in a camera are foreground: those of
// its footprint rectangle `rect` whose centre lies in its outline, as the CPU reference's
// paintedPixels counts them; when it paints none, the rectangle's (`rect_foreground` of
// `rect_area` pixels). Measured on lavapipe: deciding from the painted pixels' count first and
// reading the table only when that leaves it open is no faster; an early return for a level
// half-edge in outlineSpan (instead of the selects) made the whole carve 40–50 % slower.
bool paintsMostlyForeground(CarveCamera camera, vec2 corners[8], ivec4 rect, uint rect_foreground, uint rect_area) {
  const Outline outline = outlineOf(corners);
  uint painted = 0u, foreground = 0u;
  for (int y = rect.z; y <= rect.w; ++y) {
    const ivec2 span = outlineSpan(outline, y, rect.x, rect.y);
    if (span.x <= span.y) {
      painted += uint(span.y - span.x + 1);
      foreground += rowForegroundCount(camera, y, span.x, span.y);
    }
  }
  if (painted == 0u) return 2u * rect_foreground >= rect_area;
  return 2u * foreground >= painted;
}

// 8 cells of a level tested together (the children of a cell the level before kept, or at
// level 0 a block of coarse cells; `alive`: those to test): the 27 lattice points of their
// corners are projected once per camera. A cell's footprint in a camera is the pixel rectangle
// its corners project to; a camera with a corner behind it cannot judge the cell. Returns the
// cells kept (bit c: cell first + (c & 1, c >> 1 & 1, c >> 2)) and in `full` those found full.
// Above the finest level a cell is dropped when its footprint holds no foreground pixel in some
// camera (or lies outside its image), and full when it holds only foreground pixels in every
// camera; at the finest level it is kept when at least half of the pixels it paints (those
// inside its corners' outline; its footprint when none) are foreground in every camera that
// can judge it.
uint testChildren(uvec3 first, uint level, uint alive, out uint full) {
  const bool finest = CARVE_FINEST != 0;  // level == params.coarse_dims.w
  const float size = params.origin_voxel.w * float(1u << (params.coarse_dims.w - level));
  full = 255u;
  for (uint camera_index = 0u; camera_index < params.camera_count && alive != 0u; ++camera_index) {
    const CarveCamera camera = cameras[camera_index];
    // The rotation's products with the lattice's 3 coordinates per axis, shared by the 27
    // points (project()'s arithmetic: ((r·x + r·y) + r·z) + t, the same products and sums).
    vec3 along_x[3], along_y[3], along_z[3];
    [[unroll]] for (uint i = 0u; i < 3u; ++i) {
      const vec3 q = latticePoint(first + uvec3(i), level, size);
      along_x[i] = vec3(camera.row0.x, camera.row1.x, camera.row2.x) * q.x;
      along_y[i] = vec3(camera.row0.y, camera.row1.y, camera.row2.y) * q.y;
      along_z[i] = vec3(camera.row0.z, camera.row1.z, camera.row2.z) * q.z;
    }
    const vec3 t = vec3(camera.row0.w, camera.row1.w, camera.row2.w);
    vec2 points[27];
    uint in_front = 0u;  // bit p: lattice point p projects
    [[unroll]] for (uint p = 0u; p < 27u; ++p) {
      const vec3 c = along_x[p % 3u] + along_y[(p / 3u) % 3u] + along_z[p / 9u] + t;
      vec2 pixel = vec2(0.0);
      if (projectCamera(camera, c.x, c.y, c.z, pixel)) in_front |= 1u << p;
      points[p] = pixel;
    }
    [[unroll]] for (uint child = 0u; child < 8u; ++child) {
      if ((alive & (1u << child)) == 0u) continue;
      const uint base = (child & 1u) + 3u * ((child >> 1) & 1u) + 9u * (child >> 2);
      vec2 lo = vec2(1e30), hi = vec2(-1e30), corners[8];
      bool judged = true;
      [[unroll]] for (uint corner = 0u; corner < 8u; ++corner) {
        const uint p = base + (corner & 1u) + 3u * ((corner >> 1) & 1u) + 9u * (corner >> 2);
        judged = judged && (in_front & (1u << p)) != 0u;
        corners[corner] = points[p];
        lo = min(lo, points[p]);
        hi = max(hi, points[p]);
      }
      if (!judged) {
        full &= ~(1u << child);
        continue;
      }
      const ivec4 rect = pixelRect(camera, lo, hi);
      bool keep = rect.x <= rect.y && rect.z <= rect.w;
      if (keep) {
        const uint foreground_pixels = foregroundCount(camera, rect), area = rectArea(rect);
        if (finest) {
          // A rectangle all foreground or all background decides the painted pixels alike.
          keep = foreground_pixels == area;
          if (!keep && foreground_pixels != 0u) keep = paintsMostlyForeground(camera, corners, rect, foreground_pixels, area);
        } else {
          keep = foreground_pixels != 0u;
        }
        if (foreground_pixels != area) full &= ~(1u << child);
      }
      if (!keep) alive &= ~(1u << child);
    }
  }
  full &= alive;
  return alive;
}

// Slots for n cells kept by level `params.level` (one atomic per invocation, not per cell);
// the next level's dispatch grows to cover them (so no pass between levels has to size it).
// Slots from max_cells on are not stored (overflow).
uint reserveCells(uint n) {
  const uint slot = atomicAdd(state[CARVE_STATE_CELLS(params.level)], n);
  if (slot + n > params.max_cells) state[CARVE_STATE_OVERFLOW] = 1u;
  if (slot < params.max_cells) atomicMax(state[CARVE_STATE_NEXT_GROUPS(params.level)], (min(slot + n, params.max_cells) - 1u) / CARVE_GROUP_SIZE + 1u);
  return slot;
}

void storeCell(uint slot, uint cell) {
  if (slot < params.max_cells) cells[(params.level % 2u) * params.max_cells + slot] = cell;
}

// The colour words (voxels' layout) of 8 finest voxels (bit c of `alive`: voxel first + (c & 1,
// c >> 1 & 1, c >> 2)): the mean colour of the pixels their centres project to; 0 for those not
// alive or projecting into no camera's image (then they are dropped). Camera by camera, as
// testChildren does, so each camera is read once and the centres' 2 coordinates per axis share
// their products with the rotation (project()'s arithmetic, the same products and sums).
void colourChildren(uvec3 first, uint alive, out uint colours[8]) {
  const uint finest = params.coarse_dims.w;
  uvec3 sums[8];
  uint seen[8];
  [[unroll]] for (uint child = 0u; child < 8u; ++child) sums[child] = uvec3(0u), seen[child] = 0u;
  for (uint camera_index = 0u; camera_index < params.camera_count; ++camera_index) {
    const CarveCamera camera = cameras[camera_index];
    const int width = int(camera.image.y), height = int(camera.image.z);
    vec3 along_x[2], along_y[2], along_z[2];
    [[unroll]] for (uint i = 0u; i < 2u; ++i) {
      const vec3 q = params.origin_voxel.xyz + (vec3(first + uvec3(i) + latticeOffset(finest)) + 0.5) * params.origin_voxel.w;
      along_x[i] = vec3(camera.row0.x, camera.row1.x, camera.row2.x) * q.x;
      along_y[i] = vec3(camera.row0.y, camera.row1.y, camera.row2.y) * q.y;
      along_z[i] = vec3(camera.row0.z, camera.row1.z, camera.row2.z) * q.z;
    }
    const vec3 t = vec3(camera.row0.w, camera.row1.w, camera.row2.w);
    [[unroll]] for (uint child = 0u; child < 8u; ++child) {
      if ((alive & (1u << child)) == 0u) continue;
      const vec3 c = along_x[child & 1u] + along_y[(child >> 1) & 1u] + along_z[child >> 2] + t;
      vec2 pixel;
      if (!projectCamera(camera, c.x, c.y, c.z, pixel)) continue;
      const int x = int(floor(pixel.x + 0.5)), y = int(floor(pixel.y + 0.5));
      if (x < 0 || x >= width || y < 0 || y >= height) continue;
      const uint value = pixels[camera.image.x + uint(y * width + x)];
      sums[child] += uvec3((value >> 16) & 255u, (value >> 8) & 255u, value & 255u);  // BGR → RGB
      ++seen[child];
    }
  }
  [[unroll]] for (uint child = 0u; child < 8u; ++child) {
    const uvec3 mean = sums[child] / max(seen[child], 1u);
    colours[child] = seen[child] == 0u ? 0u : mean.x | (mean.y << 8) | (mean.z << 16) | (seen[child] << 24);
  }
}

uint reserveVoxels(uint n) {
  const uint slot = atomicAdd(state[CARVE_STATE_VOXELS], n);
  if (slot + n > params.max_voxels) state[CARVE_STATE_OVERFLOW] = 1u;
  return slot;
}

void storeVoxel(uint slot, uint cell, uint colour) {
  if (slot < params.max_voxels) voxels[slot] = Voxel(cell, colour, 0u, 0u);
}

void main() {
  const uint id = gl_GlobalInvocationID.x;
  const uint levels = params.coarse_dims.w;
  uvec3 first;  // the first of the 8 cells to test
  uint alive = 255u, full = 255u;
  if (params.level == 0u) {
    // Level 0 tests the coarse cells in blocks of 2 × 2 × 2, as if they were the children of a
    // level above it (those past the grid's end left out).
    const uvec3 dims = params.coarse_dims.xyz, blocks = (dims + 1u) / 2u;
    if (id >= blocks.x * blocks.y * blocks.z) return;
    first = 2u * uvec3(id % blocks.x, (id / blocks.x) % blocks.y, id / (blocks.x * blocks.y));
    for (uint child = 0u; child < 8u; ++child)
      if (any(greaterThanEqual(first + uvec3(child & 1u, (child >> 1) & 1u, child >> 2), dims))) alive &= ~(1u << child);
    alive = testChildren(first, 0u, alive, full);
  } else {
    if (id >= min(state[CARVE_STATE_CELLS(params.level - 1u)], params.max_cells)) return;
    const uint parent = cells[((params.level + 1u) % 2u) * params.max_cells + id];
    first = 2u * decode(parent);
    if ((parent & CARVE_FULL_BIT) == 0u) alive = testChildren(first, params.level, alive, full);
  }
  if (CARVE_FINEST == 0) {
    if (alive == 0u) return;
    uint slot = reserveCells(bitCount(alive));
    for (uint child = 0u; child < 8u; ++child)
      if ((alive & (1u << child)) != 0u)
        storeCell(slot++, encode(first + uvec3(child & 1u, (child >> 1) & 1u, child >> 2)) | ((full & (1u << child)) != 0u ? CARVE_FULL_BIT : 0u));
    return;
  }
  uint colours[8];
  colourChildren(first, alive, colours);
  uint kept = 0u;
  for (uint child = 0u; child < 8u; ++child)
    if (colours[child] != 0u) kept |= 1u << child;
  if (kept == 0u) return;
  uint slot = reserveVoxels(bitCount(kept));
  for (uint child = 0u; child < 8u; ++child)
    if ((kept & (1u << child)) != 0u) storeVoxel(slot++, encode(first + uvec3(child & 1u, (child >> 1) & 1u, child >> 2)), colours[child]);
}

#endif
