// The blob_em pass's E-step and statistics shaders (blob_em_expect.comp, blob_em_accumulate.comp):
// their buffers, the blobs they start from, and the workgroup's tile and hypotheses. Each shader
// defines BLOB_EM_DENSITIES_ACCESS (how it uses binding 2) before including this.
#ifndef PIROUETTE_SHADERS_COMMON_BLOB_EM_PASS_GLSL
#define PIROUETTE_SHADERS_COMMON_BLOB_EM_PASS_GLSL

#include "pipelines/blob_em/blob_em_layout.h"
#include "shaders/common/blob_em.glsl"

#define VOXELS_HELD BLOB_EM_VOXELS_PER_INVOCATION
#define BLOBS_HELD BLOB_EM_BLOBS_PER_INVOCATION
#define BATCH_VOXELS (BLOB_EM_GROUP_SIZE * BLOB_EM_VOXELS_PER_INVOCATION)

layout(local_size_x = BLOB_EM_GROUP_SIZE) in;

layout(std430, binding = BLOB_EM_BINDING_VOXELS) readonly buffer Voxels { EmVoxel voxels[]; };
layout(std430, binding = BLOB_EM_BINDING_BLOBS) readonly buffer Blobs { EmBlob blobs[]; };
layout(std430, binding = BLOB_EM_BINDING_DENSITIES) BLOB_EM_DENSITIES_ACCESS buffer Densities { float densities[]; };
layout(std430, binding = BLOB_EM_BINDING_PARTIALS) writeonly buffer Partials { EmPartial partials[]; };
layout(push_constant) uniform Push { EmParams params; };

Evaluator previousBlob(uint hypothesis, uint blob) {
  return evaluatorOf(blobs[params.previous_offset + BLOB_EM_BLOB_INDEX(hypothesis, blob, params.blob_count)]);
}

uint densityIndex(uint voxel, uint hypothesis) { return voxel * params.hypothesis_count + hypothesis; }

// The workgroup's voxels [first, end) (its tile) and hypotheses [first_hypothesis,
// end_hypothesis) (see BLOB_EM_HYPOTHESES_PER_GROUP for why not all of them).
struct GroupWork {
  uint tile, first, end, first_hypothesis, end_hypothesis;
};

GroupWork groupWork() {
  GroupWork work;
  work.tile = gl_WorkGroupID.x;
  work.first = work.tile * BLOB_EM_TILE_VOXELS;
  work.end = min(work.first + BLOB_EM_TILE_VOXELS, params.voxel_count);
  work.first_hypothesis = gl_WorkGroupID.y * BLOB_EM_HYPOTHESES_PER_GROUP;
  work.end_hypothesis = min(work.first_hypothesis + BLOB_EM_HYPOTHESES_PER_GROUP, params.hypothesis_count);
  return work;
}

#endif
