#version 450
// D_KL(F‖G) of paper eq. 6 for every particle from its pose, one invocation per particle:
// forward kinematics of the body (binding 3) into segment frames held in registers, the model
// blobs (binding 4) placed in them, each blob's term against its observed blob. See
// pipelines/particle_kl/particle_kl_layout.h; pipelines/particle_kl/particle_kl_cpu.cc is the
// same in double.
#extension GL_GOOGLE_include_directive : require

#include "pipelines/particle_kl/particle_kl_layout.h"

layout(local_size_x = PARTICLE_KL_GROUP_SIZE) in;

layout(std430, binding = PARTICLE_KL_BINDING_POSES) readonly buffer Poses { float poses[]; };
layout(std430, binding = PARTICLE_KL_BINDING_OBSERVED) readonly buffer ObservedBlobs { ObservedBlob observed_blobs[]; };
layout(std430, binding = PARTICLE_KL_BINDING_OUT) writeonly buffer Divergences { float divergence[]; };
layout(std430, binding = PARTICLE_KL_BINDING_SEGMENTS) readonly buffer Segments { KinematicSegment segments[]; };
layout(std430, binding = PARTICLE_KL_BINDING_SEGMENT_BLOBS) readonly buffer SegmentBlobs { SegmentBlob segment_blobs[]; };
layout(push_constant) uniform Push { ParticleKlParams params; };

// The rotation by `angle` about the unit `axis` (Rodrigues: c I + s [a]× + (1 − c) a aᵀ), as
// Eigen::AngleAxis builds it. GLSL matrices are given column by column.
mat3 axisRotation(vec3 a, float angle) {
  const float c = cos(angle), s = sin(angle), t = 1.0 - c;
  return mat3(t * a.x * a.x + c, t * a.x * a.y + s * a.z, t * a.x * a.z - s * a.y,
              t * a.x * a.y - s * a.z, t * a.y * a.y + c, t * a.y * a.z + s * a.x,
              t * a.x * a.z + s * a.y, t * a.y * a.z - s * a.x, t * a.z * a.z + c);
}

float poseEntry(uint particle, uint entry) { return poses[PARTICLE_KL_POSE_INDEX(particle, entry, params.pose_size)]; }

// A lower-triangular factor packed as diagonal + (m10, m20, m21), as a mat3.
mat3 lowerMatrix(vec3 diag, vec3 low) {
  return mat3(diag.x, low.x, low.y, 0.0, diag.y, low.z, 0.0, 0.0, diag.z);
}

// α (D_KL(f‖g) + ln α − ln β) for f = N(μ, F Fᵀ) with ln|F Fᵀ| = log_det_f, g whitened by U:
// D_KL = ½ (ln|Σg| − ln|Σf| − 3 + ‖U F‖²_F + ‖U (μg − μ)‖²), sums of squares only.
float posedBlobTerm(float alpha, vec3 mean, mat3 factor, float log_det_f, ObservedBlob g) {
  if (alpha == 0.0) return 0.0;
  const mat3 whiten = lowerMatrix(g.whitening_diag.xyz, g.whitening_off.xyz);
  const mat3 scaled = whiten * factor;
  const float trace = dot(scaled[0], scaled[0]) + dot(scaled[1], scaled[1]) + dot(scaled[2], scaled[2]);
  const vec3 difference = whiten * (g.mean_log_weight.xyz - mean);
  const float kl = 0.5 * (g.whitening_diag.w - log_det_f - 3.0 + trace + dot(difference, difference));
  return alpha * (kl + log(alpha) - g.mean_log_weight.w);
}

void main() {
  const uint particle = gl_GlobalInvocationID.x;
  if (particle >= params.particle_count) return;
  mat3 rotation[PARTICLE_KL_MAX_SEGMENTS];
  vec3 joint[PARTICLE_KL_MAX_SEGMENTS];
  for (uint s = 0u; s < params.segment_count; ++s) {
    const KinematicSegment segment = segments[s];
    mat3 r;
    vec3 j;
    if (segment.links.x == PARTICLE_KL_ROOT) {
      r = axisRotation(vec3(0.0, 0.0, 1.0), poseEntry(particle, 3u)) * axisRotation(vec3(1.0, 0.0, 0.0), poseEntry(particle, 4u)) *
          axisRotation(vec3(0.0, 1.0, 0.0), poseEntry(particle, 5u));
      j = vec3(poseEntry(particle, 0u), poseEntry(particle, 1u), poseEntry(particle, 2u)) + segment.joint_offset.xyz;
    } else {
      r = rotation[segment.links.x];
      j = joint[segment.links.x] + r * segment.joint_offset.xyz;
    }
    if (segment.links.y > 0u) r = r * axisRotation(segment.axis0.xyz, poseEntry(particle, segment.links.z));
    if (segment.links.y > 1u) r = r * axisRotation(segment.axis1.xyz, poseEntry(particle, segment.links.w));
    rotation[s] = r;
    joint[s] = j;
  }
  float total = 0.0;
  for (uint b = 0u; b < params.blob_count; ++b) {
    const SegmentBlob f = segment_blobs[b];
    const uint s = f.segment.x;
    const vec3 mean = joint[s] + rotation[s] * f.mean_weight.xyz;
    const mat3 factor = rotation[s] * lowerMatrix(f.factor_diag.xyz, f.factor_off.xyz);
    total += posedBlobTerm(f.mean_weight.w, mean, factor, f.factor_diag.w, observed_blobs[b]);
  }
  divergence[particle] = total;
}
