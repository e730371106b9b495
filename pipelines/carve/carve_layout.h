// Buffers of the carve pass (hierarchical colour visual hull, paper §5.2), shared by
// shaders/carve_classify.comp, shaders/common/carve_levels.glsl and the host classes.
//
// First the pixels: in each camera, only those inside its window (the rectangle the whole grid
// projects to, with a margin; pixels nobody looks at are never classified) are classified
// once per frame as foreground or background (background model or given silhouette), one
// invocation per window row, left to right, into that row's running counts (the row counts); a
// second dispatch, one invocation per window column, sums them down the column. The result is a
// summed-area table (as cv::integral's): entry (row, column) counts the foreground pixels of the
// window's first `row` rows and first `column` columns (row 0 and column 0 are zero). A
// rectangle's foreground count is then four reads whatever its size (the column counts alone
// needed two per column: measured, the reads were ~30 % of the carve on lavapipe), and a row
// span's two reads of the row counts (measured: classifying by rows rather than by columns, with
// the spans read from the row counts, took classify 1.2 → 0.93 ms and the finest level 3.03 →
// 2.83, the sums 0.36 → 0.50).
//
// What did not pay on lavapipe (bench hull on the test phrase's frame 0, binaries alternated;
// each within 0.05 ms of the kept version, or slower): row bitmasks and popcounts for the spans
// (one read a row), the background statistics pre-divided (no division in the test), a cheaper
// outline span (slopes and offsets per slab), the camera loop made uniform across invocations,
// the children loop not unrolled, the classify loop unrolled by four, workgroups of 32 or 128,
// and a finest voxel's colour taken while it is tested from the pixel under its projected
// corners' centre (the finest level 2.83 → 3.18 ms). What the finest level's 2.83 ms are (hacks that change the answer): the
// painted-pixel rule ~1.0, the colours 0.4, the lens distortion 0.2, an empty dispatch of its 39
// workgroups 0.4.

// Then the hierarchy. Level 0 tests every coarse cell of the grid; each level after it tests
// the 8 children of each cell the level before kept. One invocation tests 8 cells together (a
// parent's children, or at level 0 a block of 2 × 2 × 2 coarse cells) and projects the 27
// lattice points of their corners once per camera.
// A cell's footprint in a camera is the pixel rectangle its corners project to; its foreground
// count comes from the table (pixels outside the window count as background: the window is made
// wide enough that no footprint reaches past it). No foreground pixel in some camera → the
// cell is empty and dropped; only foreground pixels in every camera → full (its children are
// kept untested); otherwise it is subdivided. A finest voxel is kept when at least half of the
// pixels it paints are foreground in every camera (or its parent was full), and gets the mean
// colour of the pixels its centre projects to. The pixels it paints are those whose centre lies
// in the outline of its projected corners (what hullSilhouette draws, to a fraction of a pixel:
// the outline is taken as a parallelepiped's, three slabs; the footprint rectangle when it holds
// no pixel centre), counted from the row counts one row span at a time. (A majority rather than the
// centre's pixel alone: a voxel straddling a silhouette's edge is decided by how much of it is
// inside. A majority of the pixels it paints rather than of its rectangle: the rectangle
// reaches past the outline, so half of it could be foreground while most of the voxel's own
// pixels were background.)
//
// Dispatches per frame: classify, sum the columns (shaders/carve_classify.comp), then one per
// level (shaders/carve.comp above the finest, shaders/carve_finest.comp for it, both
// shaders/common/carve_levels.glsl; 2 + levels below the coarse one + 1), all in one command
// buffer. Three shaders because lavapipe runs a small shader's invocations faster: with the
// levels' code in the same shader, classify and the sums took 0.93 and 0.50 ms, alone 0.75 and
// 0.23; with the finest level's painted-pixel and colour code in theirs, levels 0–2 took 0.32 /
// 0.17 / 0.41 ms, without it 0.22 / 0.14 / 0.31 (bench hull, binaries alternated: the carve 4.8
// → 4.5 → 4.2 ms). Each level sizes the next one's indirect dispatch as it keeps cells
// (atomicMax of the groups needed), so nothing runs between levels.
//
// Binding 0: cameras. 1: pixels, RGBA8 per pixel, all cameras one after another, with the
// given silhouette in alpha (255 = foreground). 2: background statistics per pixel (same
// order). 3: two cell lists (ping-pong, max_cells each: level l writes list l % 2). 4:
// counters, and per level the cells it kept and the next level's indirect dispatch size. 5:
// voxels out. 6: the summed-area tables, one uint per entry, (window columns + 1) × (window
// rows + 1) per camera (CARVE_TABLE_ENTRIES), row-major, cameras one after another. 7: the row
// counts, laid out as binding 6: entry (row + 1, column) counts the foreground pixels of window
// row `row`'s first `column` columns (table row 0 unused).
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
#define CARVE_BINDING_COUNTS 6
#define CARVE_BINDING_ROW_COUNTS 7
#define CARVE_BINDINGS 8

// A cell: x | y << 10 | z << 20 in units of its level's cell size, bit 30 = full.
#define CARVE_AXIS_BITS 10
#define CARVE_AXIS_MASK 1023u
#define CARVE_FULL_BIT (1u << 30)

#define CARVE_MODE_TEST 0u      // test the cells of `level` (level > 0: the children of level − 1's cells)
#define CARVE_MODE_CLASSIFY 1u     // groups (window rows / CARVE_GROUP_SIZE, cameras): the row counts
#define CARVE_MODE_SUM_COLUMNS 2u  // groups ((window columns + 1) / CARVE_GROUP_SIZE, cameras): the table
// A camera's summed-area table (and its row counts): its entries, for a window of `columns` ×
// `rows` pixels.
#define CARVE_TABLE_ENTRIES(columns, rows) (((columns) + 1u) * ((rows) + 1u))
#define CARVE_MAX_LEVELS 8u     // levels below the coarse one, at most

// Binding 4 as words (GLSL atomics want plain uints); CarveState below is the same memory.
#define CARVE_STATE_VOXELS 0u
#define CARVE_STATE_OVERFLOW 1u
#define CARVE_STATE_CELLS(level) (4u + 4u * (level))        // cells level `level` kept
#define CARVE_STATE_NEXT_GROUPS(level) (5u + 4u * (level))  // x groups of level + 1 (then y = z = 1)

PIROUETTE_SHARED_BEGIN(carve)

struct CarveCamera {
  vec4 focal_centre;  // fx, fy, cx, cy
  vec4 distortion;    // k1, k2, p1, p2
  vec4 row0;          // R row 0, w = t.x  (Xc = R·Xw + t)
  vec4 row1;          // R row 1, w = t.y
  vec4 row2;          // R row 2, w = t.z
  vec4 extra;         // k3, unused ×3
  uvec4 image;        // first pixel's index in binding 1, width, height, first entry in binding 6
  uvec4 window;       // the classified pixels: first column, first row, columns, rows
};
PIROUETTE_CHECK_SIZE(CarveCamera, 128)
PIROUETTE_CHECK_OFFSET(CarveCamera, row0, 32)
PIROUETTE_CHECK_OFFSET(CarveCamera, image, 96)
PIROUETTE_CHECK_OFFSET(CarveCamera, window, 112)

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
  // A box of a bigger grid (a capture volume that follows the subject): its first coarse cell
  // in that grid, whose origin origin_voxel is. Cells are the box's own (from 0), lattice points
  // are the bigger grid's (index + offset << level), so the box sees the same float points.
  uint coarse_offset_x;
  uint coarse_offset_y;
  uint coarse_offset_z;
};
PIROUETTE_CHECK_SIZE(CarveParams, 80)
PIROUETTE_CHECK_OFFSET(CarveParams, chroma_threshold, 48)

struct CarveLevelState {
  uint cells;     // cells the level kept (may pass max_cells: then only max_cells were stored)
  uint groups_x;  // the next level's indirect dispatch: x, y, z groups (y = z = 1)
  uint groups_y;
  uint groups_z;
};
PIROUETTE_CHECK_SIZE(CarveLevelState, 16)

struct CarveState {
  uvec4 counts;  // voxels, overflow (1: a list or the voxels were full), unused ×2
  CarveLevelState levels[CARVE_MAX_LEVELS];
};
PIROUETTE_CHECK_SIZE(CarveState, 16 + 16 * CARVE_MAX_LEVELS)
PIROUETTE_CHECK_OFFSET(CarveState, levels, 16)

struct Voxel {
  uint cell;    // finest-level cell (x | y << 10 | z << 20)
  uint colour;  // RGBA8: r | g << 8 | b << 16, a = cameras averaged
  uint reserved0;
  uint reserved1;
};
PIROUETTE_CHECK_SIZE(Voxel, 16)

PIROUETTE_SHARED_END

#endif  // PIROUETTE_PIPELINES_CARVE_LAYOUT_H
