// Buffers of the particle_kl pass, shared by shaders/particle_kl.comp and the host classes.
//
// Binding 0: model blobs F, blob-major: blob b of particle p at PARTICLE_KL_MODEL_INDEX, so
//            neighbouring invocations read neighbouring blobs (coalesced on GPUs; 1.6× faster
//            than particle-major on lavapipe, measured with `pirouette bench kl`).
// Binding 1: observed blobs G (one mixture per frame), already whitened: the host factors
//            each Σg once (host/core/gaussian.h explains why), so no particle ever does.
// Binding 2: out, D_KL(F‖G) of paper eq. 6 per particle.
// When forward kinematics moves onto the device, binding 0 becomes poses + the appearance
// model and the blobs are produced in registers; the KL code (shaders/common/kl.glsl) keeps
// taking a ModelBlob value, so it stays as it is.
#ifndef PIROUETTE_PIPELINES_PARTICLE_KL_LAYOUT_H
#define PIROUETTE_PIPELINES_PARTICLE_KL_LAYOUT_H  // include guard, not #pragma once: GLSL includes this too
#include "pipelines/shared_layout.h"

#define PARTICLE_KL_GROUP_SIZE 64
#define PARTICLE_KL_BINDING_MODEL 0
#define PARTICLE_KL_BINDING_OBSERVED 1
#define PARTICLE_KL_BINDING_OUT 2
#define PARTICLE_KL_MODEL_INDEX(particle, blob, particle_count) ((blob) * (particle_count) + (particle))

PIROUETTE_SHARED_BEGIN(particle_kl)

// One model blob f_i: N(μ, Σ) with mixture weight α.
struct ModelBlob {
  vec4 mean_weight;  // xyz = μ (m), w = α
  vec4 cov_diag;     // Σxx, Σyy, Σzz, unused
  vec4 cov_off;      // Σxy, Σxz, Σyz, unused
};
PIROUETTE_CHECK_SIZE(ModelBlob, 48)
PIROUETTE_CHECK_OFFSET(ModelBlob, cov_diag, 16)
PIROUETTE_CHECK_OFFSET(ModelBlob, cov_off, 32)

// One observed blob g_j, whitened: U = L⁻¹ (lower-triangular) where Σ = L Lᵀ.
struct ObservedBlob {
  vec4 mean_log_weight;  // xyz = μ (m), w = ln β
  vec4 whitening_diag;   // U00, U11, U22, w = ln|Σ|
  vec4 whitening_off;    // U10, U20, U21, unused
};
PIROUETTE_CHECK_SIZE(ObservedBlob, 48)
PIROUETTE_CHECK_OFFSET(ObservedBlob, whitening_diag, 16)
PIROUETTE_CHECK_OFFSET(ObservedBlob, whitening_off, 32)

struct ParticleKlParams {
  uint particle_count;
  uint blob_count;
  uint reserved0;
  uint reserved1;
};
PIROUETTE_CHECK_SIZE(ParticleKlParams, 16)

PIROUETTE_SHARED_END

#endif  // PIROUETTE_PIPELINES_PARTICLE_KL_LAYOUT_H
