// Buffers of the blob_em pass (EM of colour blobs on voxels, paper §5.3), shared by
// shaders/blob_em_expect.comp, blob_em_accumulate.comp, blob_em_update.comp (the first two through
// shaders/common/blob_em_pass.glsl) and the host classes.
//
// Binding 0: voxels, position, colour and weight, in the caller's order.
// Binding 1: blobs, 2 × H × B, hypothesis-major within each half (BLOB_EM_BLOB_INDEX): first the
//            initial blobs (host-written, never changed, so every fit starts from them), then the
//            blobs being fitted (written by every update; after the fit, the result). Iteration 0
//            reads the first half. One buffer for both, so every blob read is a uniform load.
// Binding 2: ln p(x, c) per voxel and hypothesis (voxel-major), written by every E-step; the
//            host sums the last one, times the voxels' weights, in double for L.
// Binding 3: partial sums of the M-step's statistics, one EmPartial per tile × hypothesis × blob.
//
// One fit is one command buffer: per iteration an expect dispatch (shaders/blob_em_expect.comp,
// one workgroup per tile of BLOB_EM_TILE_VOXELS voxels and group of
// BLOB_EM_HYPOTHESES_PER_GROUP hypotheses: the E-step), an accumulate dispatch
// (blob_em_accumulate.comp, the same workgroups: the tiles' partial statistics) and an update
// dispatch (one workgroup per hypothesis: sums the tiles' partials, M-step); then a last expect
// dispatch scores the returned blobs. (The E-step and the statistics were one shader with a
// barrier between them; as two, each without the other's code, the bench's default fit took
// 22.6 ms instead of 26.1, the tracker's pruned schedule 11.2 instead of 12.7, binaries
// alternated: lavapipe runs a small shader's invocations faster, see carve_layout.h.)
//
// Laid out for lavapipe, where a workgroup is one thread running SIMD groups of 8 invocations:
// arithmetic is vectorised, a load whose address is the same for every invocation costs one scalar
// load, and any other load or store goes one invocation at a time (~100 cycles a component). So
// the E-step holds BLOB_EM_VOXELS_PER_INVOCATION voxels per invocation in registers and reads the
// blobs with uniform loads; the statistics hold BLOB_EM_BLOBS_PER_INVOCATION blobs per invocation
// and read the voxels and their ln p with uniform loads; only ln p and the partial sums cross
// invocations through memory. (The bench's default fit took 580 ms here before these rules and
// ~37 ms after; the two largest steps: one buffer for initial and fitted blobs, since choosing
// between two buffers made every blob load per-invocation, and mix() instead of ?: in the loops.
// Three blobs per invocation instead of two: 24 blobs fit one SIMD group of 8 invocations, not
// two, and the default fit went from 34–37 to 28 ms, 17 blobs on 2500 voxels from 8.9 to 6.6.)
// What did not pay, measured on the bench's default fit (4 × 24 blobs, 12 000 voxels; 50 ms when
// measured): leaving out blobs by an if saves a third of what leaving them out of the loop does
// (a `continue` on every other blob took the E-step from 3.9 to 3.4 ms, the loop over half of
// them to 2.3), so a cull must shorten the loop itself;
// the statistics' cost is mostly their voxel loads, paid once per subgroup (one blob per
// invocation over three subgroups, with 512-voxel tiles and a cull per hypothesis, took the fit
// from 50 to 96 ms, its statistics ~3× as long); lanes as voxels with a subgroupAdd per blob, with
// or without a barrier per chunk of blobs, took it to 110–190 ms.
#ifndef PIROUETTE_PIPELINES_BLOB_EM_LAYOUT_H
#define PIROUETTE_PIPELINES_BLOB_EM_LAYOUT_H  // include guard, not #pragma once: GLSL includes this too
#include "pipelines/shared_layout.h"

#define BLOB_EM_GROUP_SIZE 64             // invocations per workgroup, both shaders
#define BLOB_EM_VOXELS_PER_INVOCATION 8   // E-step voxels held per invocation
#define BLOB_EM_BLOBS_PER_INVOCATION 3    // blobs whose statistics one invocation gathers
// Voxels per workgroup: one E-step batch (64 invocations × 8). 512 and not 1024 since a frame's
// fit runs its first iterations on every 8th or 4th voxel (tracking::ObserverOptions::
// starts_stride): with 1024, 1 500 voxels made a full tile and half a tile for lavapipe's 2
// threads, and 3 000 voxels 3 tiles, the third alone on one thread. Measured (bench blobs, 4 × 24 blobs): 3 000 voxels, one
// iteration, 2.23 → 1.69 ms; the tracker's schedule 6.55 → 5.95 ms (at strides 4/4, three
// coarse iterations); the whole 12 000-voxel fit 22.5 → 23.3 ms.
#define BLOB_EM_TILE_VOXELS (BLOB_EM_GROUP_SIZE * BLOB_EM_VOXELS_PER_INVOCATION)
#define BLOB_EM_MAX_BLOBS 64              // blobs per hypothesis: one update invocation each
// Hypotheses per accumulate workgroup (the dispatch's y: groups of them). Not all in one:
// lavapipe (llvmpipe's loop limiter) ends every loop of an invocation once the invocation has
// run 65 535 loop iterations in all, silently. One workgroup per tile for all of a search's
// 360 starts ran ~2 × 360 × 18 E-step and 1024 statistics iterations per start (tiles of 1024
// voxels then), and the
// statistics of every start after the ~50th were never written (their partial sums were
// whatever the memory held). 16 hypotheses: 16 × (64 + 512) ≈ 9 200 at most.
#define BLOB_EM_HYPOTHESES_PER_GROUP 16
#define BLOB_EM_BINDING_VOXELS 0
#define BLOB_EM_BINDING_BLOBS 1
#define BLOB_EM_BINDING_DENSITIES 2
#define BLOB_EM_BINDING_PARTIALS 3
#define BLOB_EM_BINDINGS 4
#define BLOB_EM_BLOB_INDEX(hypothesis, blob, blob_count) ((hypothesis) * (blob_count) + (blob))
#define BLOB_EM_PARTIAL_INDEX(tile, hypothesis, blob, hypothesis_count, blob_count) \
  (((tile) * (hypothesis_count) + (hypothesis)) * (blob_count) + (blob))


// A responsibility below e^-30 ≈ 1e-13 is dropped on the device: it moves no statistic by more
// than N·1e-13, far below float rounding.
#define BLOB_EM_LOG_NEGLIGIBLE (-30.0)

PIROUETTE_SHARED_BEGIN(blob_em)

struct EmVoxel {
  vec4 position;  // xyz = centre (m), w = weight: the voxels it stands for (> 0; 1 for a plain voxel)
  vec4 colour;    // rgb in [0, 1], w unused
};
PIROUETTE_CHECK_SIZE(EmVoxel, 32)
PIROUETTE_CHECK_OFFSET(EmVoxel, colour, 16)

// One blob: its parameters and, in the first five members, the whitened form the E-step reads
// (U = L⁻¹ lower-triangular, Σ = L Lᵀ; the host fills it in double, the update shader in float).
struct EmBlob {
  vec4 mean_log_coef;       // xyz = μ (m), w = ln π − ½ ln|Σ| − ½ ln|Λ| − 3 ln 2π
  vec4 shape_whiten_diag;   // U00, U11, U22 of Σ; w = π
  vec4 shape_whiten_off;    // U10, U20, U21 of Σ; w = N_j, the voxels behind the last M-step
  vec4 colour_mean;         // ν (rgb), w unused
  vec4 colour_whiten_diag;  // U00, U11, U22 of Λ, w unused
  vec4 colour_whiten_off;   // U10, U20, U21 of Λ, w unused
  vec4 shape_cov_diag;      // Σxx, Σyy, Σzz, w unused
  vec4 shape_cov_off;       // Σxy, Σxz, Σyz, w unused
  vec4 colour_cov_diag;     // Λrr, Λgg, Λbb, w unused
  vec4 colour_cov_off;      // Λrg, Λrb, Λgb, w unused
  vec4 cross_x;             // row x of Σ_XC (x against r, g, b), w unused
  vec4 cross_y;             // row y
  vec4 cross_z;             // row z
};
PIROUETTE_CHECK_SIZE(EmBlob, 208)
PIROUETTE_CHECK_OFFSET(EmBlob, colour_mean, 48)
PIROUETTE_CHECK_OFFSET(EmBlob, shape_cov_diag, 96)
PIROUETTE_CHECK_OFFSET(EmBlob, cross_x, 160)

// Σ_i w_i r_ij of the 28 statistics of one blob over one tile, centred at the blob's previous means
// (d = x − μ, e = c − ν), so that float keeps their precision wherever the body stands.
struct EmPartial {
  vec4 shape_sum;      // xyz = Σ r d, w = Σ r
  vec4 shape_sq;       // xyz = Σ r d∘d, w = Σ r dx dy
  vec4 colour_sum;     // xyz = Σ r e, w = Σ r dx dz
  vec4 colour_sq;      // xyz = Σ r e∘e, w = Σ r dy dz
  vec4 cross_x_rg;     // xyz = Σ r dx e, w = Σ r er eg
  vec4 cross_y_rb;     // xyz = Σ r dy e, w = Σ r er eb
  vec4 cross_z_gb;     // xyz = Σ r dz e, w = Σ r eg eb
};
PIROUETTE_CHECK_SIZE(EmPartial, 112)

struct EmParams {
  uint voxel_count;
  uint hypothesis_count;
  uint blob_count;
  uint tile_count;
  uint previous_offset;    // where the blobs the dispatch starts from are in binding 1: 0 or H·B
  uint reserved;           // unused (the E-step and the statistics are separate shaders)
  uint use_outlier;        // 1: the outlier component is on (π₀ > 0)
  float outlier_log_term;  // ln π₀ + ln u
  float shape_floor;       // s²/12 (m²), added to Σ's diagonal
  float colour_floor;      // σ_c², added to Λ's diagonal
  float min_count;         // blobs with fewer voxels keep their parameters
  float outlier_weight;    // π₀
};
PIROUETTE_CHECK_SIZE(EmParams, 48)
PIROUETTE_CHECK_OFFSET(EmParams, shape_floor, 32)

PIROUETTE_SHARED_END

#endif  // PIROUETTE_PIPELINES_BLOB_EM_LAYOUT_H
