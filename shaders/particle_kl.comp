#version 450
// D_KL(F‖G) of paper eq. 6 for every particle, one invocation per particle.
#extension GL_GOOGLE_include_directive : require

#include "pipelines/particle_kl/particle_kl_layout.h"
#include "shaders/common/kl.glsl"

layout(local_size_x = PARTICLE_KL_GROUP_SIZE) in;

layout(std430, binding = PARTICLE_KL_BINDING_MODEL) readonly buffer ModelBlobs { ModelBlob model_blobs[]; };
layout(std430, binding = PARTICLE_KL_BINDING_OBSERVED) readonly buffer ObservedBlobs { ObservedBlob observed_blobs[]; };
layout(std430, binding = PARTICLE_KL_BINDING_OUT) writeonly buffer Divergences { float divergence[]; };
layout(push_constant) uniform Push { ParticleKlParams params; };

void main() {
  const uint particle = gl_GlobalInvocationID.x;
  if (particle >= params.particle_count) return;
  float total = 0.0;
  for (uint b = 0; b < params.blob_count; ++b) {
    total += matchedBlobTerm(model_blobs[PARTICLE_KL_MODEL_INDEX(particle, b, params.particle_count)], observed_blobs[b]);
  }
  divergence[particle] = total;
}
