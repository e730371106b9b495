#version 450
// Blob EM's E-step, one workgroup per tile of voxels and group of hypotheses: ln p of each voxel
// by log-sum-exp into binding 2 (for the statistics, blob_em_accumulate.comp, and for L). See
// pipelines/blob_em/blob_em_layout.h for the buffers and why the work is laid out as it is;
// pipelines/blob_em/blob_em_cpu.cc is the same algorithm in double.
//
// Each invocation holds BLOB_EM_VOXELS_PER_INVOCATION voxels of a batch and runs over the blobs.
// Selections in the loops are mix(), not ?:, which glslang turns into branches (lavapipe runs both
// sides under a mask).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require

#define BLOB_EM_DENSITIES_ACCESS writeonly
#include "shaders/common/blob_em_pass.glsl"

// ln p(x, c) of the invocation's voxels under one hypothesis, by an online log-sum-exp (the
// largest term so far and the sum scaled to it: one exponential per term), written to binding 2
// for voxels before `end`.
void expectation(uint hypothesis, vec3 x[VOXELS_HELD], vec3 c[VOXELS_HELD], uint first, uint end) {
  const bool outlier = params.use_outlier != 0u;
  float top[VOXELS_HELD], sum[VOXELS_HELD];
  [[unroll]] for (uint k = 0u; k < VOXELS_HELD; ++k) {
    top[k] = outlier ? params.outlier_log_term : -3.0e38;
    sum[k] = outlier ? 1.0 : 0.0;
  }
  for (uint j = 0u; j < params.blob_count; ++j) {
    const Evaluator blob = previousBlob(hypothesis, j);
    [[unroll]] for (uint k = 0u; k < VOXELS_HELD; ++k) {
      const float term = logTerm(blob, x[k], c[k]);
      const float scale = exp(-abs(term - top[k]));
      sum[k] = mix(sum[k] + scale, sum[k] * scale + 1.0, term > top[k]);
      top[k] = max(top[k], term);
    }
  }
  [[unroll]] for (uint k = 0u; k < VOXELS_HELD; ++k) {
    const uint v = first + gl_LocalInvocationID.x + k * BLOB_EM_GROUP_SIZE;
    if (v < end) densities[densityIndex(v, hypothesis)] = top[k] + log(sum[k]);
  }
}

// One batch of the tile: its voxels loaded once, then the E-step for the workgroup's hypotheses.
void expectBatch(uint first, uint end, uint first_hypothesis, uint end_hypothesis) {
  vec3 x[VOXELS_HELD], c[VOXELS_HELD];
  [[unroll]] for (uint k = 0u; k < VOXELS_HELD; ++k) {
    const uint v = min(first + gl_LocalInvocationID.x + k * BLOB_EM_GROUP_SIZE, end - 1u);
    x[k] = voxels[v].position.xyz;
    c[k] = voxels[v].colour.xyz;
  }
  for (uint h = first_hypothesis; h < end_hypothesis; ++h) expectation(h, x, c, first, end);
}

void main() {
  const GroupWork work = groupWork();
  for (uint batch = work.first; batch < work.end; batch += BATCH_VOXELS)
    expectBatch(batch, min(batch + BATCH_VOXELS, work.end), work.first_hypothesis, work.end_hypothesis);
}
