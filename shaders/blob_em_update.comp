#version 450
// Blob EM's M-step: one workgroup per hypothesis, one invocation per blob. Each sums its partial
// statistics over the tiles (in tile order), then updates its blob as
// pipelines/blob_em/blob_em.h says: floors on both covariances, blobs with fewer than min_count
// voxels kept as they were, the others sharing the weight the kept ones leave. The blob is
// written back with the whitened form the next E-step reads (Cholesky in float).
#extension GL_GOOGLE_include_directive : require

#include "pipelines/blob_em/blob_em_layout.h"
#include "shaders/common/blob_em.glsl"

layout(local_size_x = BLOB_EM_GROUP_SIZE) in;

layout(std430, binding = BLOB_EM_BINDING_BLOBS) buffer Blobs { EmBlob blobs[]; };
layout(std430, binding = BLOB_EM_BINDING_PARTIALS) readonly buffer Partials { EmPartial partials[]; };
layout(push_constant) uniform Push { EmParams params; };

shared float s_count[BLOB_EM_MAX_BLOBS];         // N_j of the blobs updated, 0 for those kept
shared float s_kept_weight[BLOB_EM_MAX_BLOBS];  // π_j of the blobs kept, 0 for those updated

const float kLogTwoPi = 1.8378770664093453;

// Lower-triangular 3×3: diag = (m00, m11, m22), low = (m10, m20, m21).
struct Lower3 {
  vec3 diag;
  vec3 low;
};

// U = L⁻¹ for the SPD matrix with diagonal d and upper part u = (a01, a02, a12), A = L Lᵀ;
// log_det = ln|A|.
Lower3 whitening(vec3 d, vec3 u, out float log_det) {
  const float l00 = sqrt(d.x);
  const float l10 = u.x / l00, l20 = u.y / l00;
  const float l11 = sqrt(d.y - l10 * l10);
  const float l21 = (u.z - l20 * l10) / l11;
  const float l22 = sqrt(d.z - l20 * l20 - l21 * l21);
  log_det = 2.0 * log(l00 * l11 * l22);
  const vec3 inv = 1.0 / vec3(l00, l11, l22);
  const float u10 = -l10 * inv.x * inv.y;
  const float u21 = -l21 * inv.y * inv.z;
  const float u20 = -(l20 * inv.x + l21 * u10) * inv.z;
  return Lower3(inv, vec3(u10, u20, u21));
}

EmPartial sumPartials(uint hypothesis, uint blob) {
  EmPartial sum = zeroPartial();
  for (uint tile = 0u; tile < params.tile_count; ++tile) {
    const EmPartial p = partials[BLOB_EM_PARTIAL_INDEX(tile, hypothesis, blob, params.hypothesis_count, params.blob_count)];
    sum.shape_sum += p.shape_sum;
    sum.shape_sq += p.shape_sq;
    sum.colour_sum += p.colour_sum;
    sum.colour_sq += p.colour_sq;
    sum.cross_x_rg += p.cross_x_rg;
    sum.cross_y_rb += p.cross_y_rb;
    sum.cross_z_gb += p.cross_z_gb;
  }
  return sum;
}

// The M-step of one blob with enough voxels: the statistics are centred at its previous means.
EmBlob maximise(EmBlob previous, EmPartial s, float weight) {
  const float inv = 1.0 / s.shape_sum.w;
  const vec3 dx = s.shape_sum.xyz * inv, dc = s.colour_sum.xyz * inv;
  const vec3 shape_diag = s.shape_sq.xyz * inv - dx * dx + params.shape_floor;
  const vec3 shape_off = vec3(s.shape_sq.w, s.colour_sum.w, s.colour_sq.w) * inv - dx.xxy * dx.yzz;
  const vec3 colour_diag = s.colour_sq.xyz * inv - dc * dc + params.colour_floor;
  const vec3 colour_off = vec3(s.cross_x_rg.w, s.cross_y_rb.w, s.cross_z_gb.w) * inv - dc.xxy * dc.yzz;
  float log_det_shape, log_det_colour;
  const Lower3 shape_u = whitening(shape_diag, shape_off, log_det_shape);
  const Lower3 colour_u = whitening(colour_diag, colour_off, log_det_colour);
  const float log_coef = log(weight) - 0.5 * (log_det_shape + log_det_colour) - 3.0 * kLogTwoPi;
  return EmBlob(vec4(previous.mean_log_coef.xyz + dx, log_coef), vec4(shape_u.diag, weight), vec4(shape_u.low, s.shape_sum.w),
                vec4(previous.colour_mean.xyz + dc, 0.0), vec4(colour_u.diag, 0.0), vec4(colour_u.low, 0.0),
                vec4(shape_diag, 0.0), vec4(shape_off, 0.0), vec4(colour_diag, 0.0), vec4(colour_off, 0.0),
                vec4(s.cross_x_rg.xyz * inv - dx.x * dc, 0.0), vec4(s.cross_y_rb.xyz * inv - dx.y * dc, 0.0),
                vec4(s.cross_z_gb.xyz * inv - dx.z * dc, 0.0));
}

void main() {
  const uint hypothesis = gl_WorkGroupID.x, blob = gl_LocalInvocationID.x;
  const bool has_blob = blob < params.blob_count;
  const uint index = BLOB_EM_BLOB_INDEX(hypothesis, min(blob, params.blob_count - 1u), params.blob_count);
  const EmBlob previous = blobs[params.previous_offset + index];
  const EmPartial s = has_blob ? sumPartials(hypothesis, blob) : zeroPartial();
  const float count = s.shape_sum.w;
  const bool updated = has_blob && count >= params.min_count;
  s_count[blob] = updated ? count : 0.0;
  s_kept_weight[blob] = has_blob && !updated ? previous.shape_whiten_diag.w : 0.0;
  barrier();
  if (!has_blob) return;
  float updated_count = 0.0, kept_weight = 0.0;
  for (uint j = 0u; j < params.blob_count; ++j) {
    updated_count += s_count[j];
    kept_weight += s_kept_weight[j];
  }
  // The weight left to share is > 0 whenever the initial weights summed to 1 − π₀; the floor only
  // keeps float rounding from taking the log of 0 when nearly all of it is kept.
  EmBlob next = previous;
  if (updated) next = maximise(previous, s, max((1.0 - params.outlier_weight - kept_weight) * count / updated_count, 1e-30));
  next.shape_whiten_off.w = count;
  blobs[params.hypothesis_count * params.blob_count + index] = next;
}
