#version 450
// Blob EM, one workgroup per tile of voxels and group of hypotheses: the E-step (ln p of each voxel by
// log-sum-exp) and, in BLOB_EM_MODE_FIT, the tile's partial sums of the M-step's statistics. See
// pipelines/blob_em/blob_em_layout.h for the buffers and why the work is laid out as it is;
// pipelines/blob_em/blob_em_cpu.cc is the same algorithm in double.
//
// The E-step gives each invocation BLOB_EM_VOXELS_PER_INVOCATION voxels of a batch and runs over
// the blobs; the statistics give each invocation BLOB_EM_BLOBS_PER_INVOCATION blobs and run over
// the tile's voxels in order. No atomics: every sum comes out in one order, the same every run. Selections in the loops
// are mix(), not ?:, which glslang turns into branches (lavapipe runs both sides under a mask).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#extension GL_KHR_shader_subgroup_basic : require

#include "pipelines/blob_em/blob_em_layout.h"
#include "shaders/common/blob_em.glsl"

#define VOXELS_HELD BLOB_EM_VOXELS_PER_INVOCATION
#define BLOBS_HELD BLOB_EM_BLOBS_PER_INVOCATION
#define BATCH_VOXELS (BLOB_EM_GROUP_SIZE * BLOB_EM_VOXELS_PER_INVOCATION)

layout(local_size_x = BLOB_EM_GROUP_SIZE) in;

layout(std430, binding = BLOB_EM_BINDING_VOXELS) readonly buffer Voxels { EmVoxel voxels[]; };
layout(std430, binding = BLOB_EM_BINDING_BLOBS) readonly buffer Blobs { EmBlob blobs[]; };
layout(std430, binding = BLOB_EM_BINDING_DENSITIES) coherent buffer Densities { float densities[]; };
layout(std430, binding = BLOB_EM_BINDING_PARTIALS) writeonly buffer Partials { EmPartial partials[]; };
layout(push_constant) uniform Push { EmParams params; };

Evaluator previousBlob(uint hypothesis, uint blob) {
  return evaluatorOf(blobs[params.previous_offset + BLOB_EM_BLOB_INDEX(hypothesis, blob, params.blob_count)]);
}

uint densityIndex(uint voxel, uint hypothesis) { return voxel * params.hypothesis_count + hypothesis; }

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

// The statistics of blobs `first_blob` … + BLOBS_HELD − 1 (clamped to the last; the caller keeps
// the real ones) over the tile's voxels [first, end), centred at their previous means; r = π N N / p
// recomputed from ln p rather than stored, times the voxel's weight. Each voxel is read once for
// all the blobs held.
void accumulate(uint hypothesis, uint first_blob, uint first, uint end, out EmPartial s[BLOBS_HELD]) {
  Evaluator b[BLOBS_HELD];
  [[unroll]] for (uint w = 0u; w < BLOBS_HELD; ++w) {
    b[w] = previousBlob(hypothesis, min(first_blob + w, params.blob_count - 1u));
    s[w] = zeroPartial();
  }
  for (uint v = first; v < end; ++v) {
    const vec4 position = voxels[v].position;
    const vec3 x = position.xyz, c = voxels[v].colour.xyz;
    const float log_p = densities[densityIndex(v, hypothesis)];
    [[unroll]] for (uint w = 0u; w < BLOBS_HELD; ++w) {
      const float log_r = logTerm(b[w], x, c) - log_p;
      const float r = mix(0.0, position.w * exp(log_r), log_r > BLOB_EM_LOG_NEGLIGIBLE);
      const vec3 d = x - b[w].mean_log_coef.xyz, e = c - b[w].colour_mean;
      const vec3 rd = r * d, re = r * e;
      s[w].shape_sum += vec4(rd, r);
      s[w].shape_sq += vec4(rd * d, rd.x * d.y);
      s[w].colour_sum += vec4(re, rd.x * d.z);
      s[w].colour_sq += vec4(re * e, rd.y * d.z);
      s[w].cross_x_rg += vec4(rd.x * e, re.x * e.y);
      s[w].cross_y_rb += vec4(rd.y * e, re.x * e.z);
      s[w].cross_z_gb += vec4(rd.z * e, re.y * e.z);
    }
  }
}

void main() {
  const uint tile = gl_WorkGroupID.x;
  const uint first = tile * BLOB_EM_TILE_VOXELS;
  const uint end = min(first + BLOB_EM_TILE_VOXELS, params.voxel_count);
  // The workgroup's hypotheses (see BLOB_EM_HYPOTHESES_PER_GROUP for why not all of them).
  const uint first_hypothesis = gl_WorkGroupID.y * BLOB_EM_HYPOTHESES_PER_GROUP;
  const uint end_hypothesis = min(first_hypothesis + BLOB_EM_HYPOTHESES_PER_GROUP, params.hypothesis_count);
  for (uint batch = first; batch < end; batch += BATCH_VOXELS)
    expectBatch(batch, min(batch + BATCH_VOXELS, end), first_hypothesis, end_hypothesis);
  if (params.mode != BLOB_EM_MODE_FIT) return;
  memoryBarrierBuffer();
  barrier();
  // Whole subgroups without a blob skip the statistics.
  const uint first_blob = gl_LocalInvocationID.x * BLOBS_HELD;
  if (gl_SubgroupID * gl_SubgroupSize * BLOBS_HELD >= params.blob_count) return;
  for (uint h = first_hypothesis; h < end_hypothesis; ++h) {
    EmPartial s[BLOBS_HELD];
    accumulate(h, first_blob, first, end, s);
    [[unroll]] for (uint w = 0u; w < BLOBS_HELD; ++w) {
      const uint blob = first_blob + w;
      if (blob < params.blob_count) partials[BLOB_EM_PARTIAL_INDEX(tile, h, blob, params.hypothesis_count, params.blob_count)] = s[w];
    }
  }
}
