#version 450
// Blob EM's statistics, one workgroup per tile of voxels and group of hypotheses, after the E-step
// (blob_em_expect.comp) has written ln p: the tile's partial sums of the M-step's statistics. See
// pipelines/blob_em/blob_em_layout.h for the buffers and why the work is laid out as it is;
// pipelines/blob_em/blob_em_cpu.cc is the same algorithm in double.
//
// Each invocation gathers BLOB_EM_BLOBS_PER_INVOCATION blobs' statistics and runs over the tile's
// voxels in order. No atomics: every sum comes out in one order, the same every run. Selections
// in the loops are mix(), not ?:, which glslang turns into branches (lavapipe runs both sides
// under a mask).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#extension GL_KHR_shader_subgroup_basic : require

#define BLOB_EM_DENSITIES_ACCESS readonly
#include "shaders/common/blob_em_pass.glsl"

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
  const GroupWork work = groupWork();
  // Whole subgroups without a blob skip the statistics.
  const uint first_blob = gl_LocalInvocationID.x * BLOBS_HELD;
  if (gl_SubgroupID * gl_SubgroupSize * BLOBS_HELD >= params.blob_count) return;
  for (uint h = work.first_hypothesis; h < work.end_hypothesis; ++h) {
    EmPartial s[BLOBS_HELD];
    accumulate(h, first_blob, work.first, work.end, s);
    [[unroll]] for (uint w = 0u; w < BLOBS_HELD; ++w) {
      const uint blob = first_blob + w;
      if (blob < params.blob_count)
        partials[BLOB_EM_PARTIAL_INDEX(work.tile, h, blob, params.hypothesis_count, params.blob_count)] = s[w];
    }
  }
}
