// Buffers of the carve pass (hierarchical colour visual hull, paper §5.2), shared by
// shaders/carve.comp and the host classes.
//
// Level 0 tests every coarse cell of the grid; each level after it tests the 8 children of
// the cells the level before kept, down to the finest voxels. A cell is tested in every camera
// against the pixels of its projected footprint, each classified on the spot (background
// model or given silhouette): no foreground pixel in some camera → the cell is empty and
// dropped; only foreground pixels in every camera → full (its children are kept untested);
// otherwise it is subdivided. A finest voxel is kept when at least half of its footprint is
// foreground in every camera (or its parent was full), and gets the mean colour of the pixels
// its centre projects to. (The footprint's majority rather than the centre's pixel alone: a
// voxel straddling a silhouette's edge is decided by how much of it is inside.)
//
// Binding 0: cameras. 1: pixels, RGBA8 per pixel, all cameras one after another, with the
// given silhouette in alpha (255 = foreground). 2: background statistics per pixel (same
// order). 3: two cell lists (ping-pong, CARVE_MAX_CELLS each). 4: counters and the indirect
// dispatch size of the next level. 5: voxels out.
#ifndef PIROUETTE_PIPELINES_CARVE_LAYOUT_H
#define PIROUETTE_PIPELINES_CARVE_LAYOUT_H  // include guard, not #pragma once: GLSL includes this too
#include "pipelines/shared_layout.h"

#define CARVE_GROUP_SIZE 64
#define CARVE_BINDING_CAMERAS 0
#define CARVE_BINDING_PIXELS 1
#define CARVE_BINDING_BACKGROUND 2
#define CARVE_BINDING_CELLS 3
#define CARVE_BINDING_STATE 4
#define CARVE_BINDING_VOXELS 5
#define CARVE_BINDINGS 6

// A cell: x | y << 10 | z << 20 in units of its level's cell size, bit 30 = full.
#define CARVE_AXIS_BITS 10
#define CARVE_AXIS_MASK 1023u
#define CARVE_FULL_BIT (1u << 30)

#define CARVE_MODE_TEST 0u     // test the cells of `level`
#define CARVE_MODE_PREPARE 1u  // one invocation: size the next level's dispatch

// Binding 4 as words (GLSL atomics want plain uints); CarveState below is the same memory.
#define CARVE_STATE_COUNT(list) (list)  // cells in list 0 / 1
#define CARVE_STATE_VOXELS 2u
#define CARVE_STATE_OVERFLOW 3u
#define CARVE_STATE_INDIRECT 4u         // x, y, z groups of the next level (16-byte offset)

PIROUETTE_SHARED_BEGIN(carve)

struct CarveCamera {
  vec4 focal_centre;  // fx, fy, cx, cy
  vec4 distortion;    // k1, k2, p1, p2
  vec4 row0;          // R row 0, w = t.x  (Xc = R·Xw + t)
  vec4 row1;          // R row 1, w = t.y
  vec4 row2;          // R row 2, w = t.z
  vec4 extra;         // k3, unused ×3
  uvec4 image;        // first pixel's index in binding 1, width, height, unused
};
PIROUETTE_CHECK_SIZE(CarveCamera, 112)
PIROUETTE_CHECK_OFFSET(CarveCamera, row0, 32)
PIROUETTE_CHECK_OFFSET(CarveCamera, image, 96)

struct BackgroundStats {
  vec4 mean;       // E (B, G, R), unused
  vec4 inv_sigma;  // 1/σ (B, G, R), unused
};
PIROUETTE_CHECK_SIZE(BackgroundStats, 32)

struct CarveParams {
  vec4 origin_voxel;  // xyz = grid origin (m), w = finest voxel size (m)
  uvec4 coarse_dims;  // coarse cells along x, y, z; w = levels below the coarse one
  uint level;
  uint camera_count;
  uint use_silhouettes;  // 1: alpha of binding 1; 0: the background model
  uint mode;
  float chroma_threshold;
  float darkest_shadow;
  float brightest;
  uint max_cells;  // per list
  uint max_voxels;
  uint reserved0;
  uint reserved1;
  uint reserved2;
};
PIROUETTE_CHECK_SIZE(CarveParams, 80)
PIROUETTE_CHECK_OFFSET(CarveParams, chroma_threshold, 48)

struct CarveState {
  uvec4 counts;    // cells in list 0, cells in list 1, voxels, overflow (1: a list or the voxels were full)
  uvec4 indirect;  // the next level's dispatch: groups x, y, z, unused
};
PIROUETTE_CHECK_SIZE(CarveState, 32)

struct Voxel {
  uint cell;    // finest-level cell (x | y << 10 | z << 20)
  uint colour;  // RGBA8: r | g << 8 | b << 16, a = cameras averaged
  uint reserved0;
  uint reserved1;
};
PIROUETTE_CHECK_SIZE(Voxel, 16)

PIROUETTE_SHARED_END

#endif  // PIROUETTE_PIPELINES_CARVE_LAYOUT_H
