// Buffers of the particle_kl pass, shared by shaders/particle_kl.comp and the host classes.
//
// Binding 0: model blobs F, blob-major: blob b of particle p at PARTICLE_KL_MODEL_INDEX, so
//            neighbouring invocations read neighbouring blobs (coalesced on GPUs; 1.6× faster
//            than particle-major on lavapipe, measured with `pirouette bench kl`).
// Binding 1: observed blobs G (one mixture per frame), already whitened: the host factors
//            each Σg once (host/core/gaussian.h explains why), so no particle ever does.
// Binding 2: out, D_KL(F‖G) of paper eq. 6 per particle.
//
// The posed batch (shaders/particle_pose_kl.comp, the tracker's path) does forward kinematics
// on the device: binding 0 holds every particle's pose instead (PARTICLE_KL_POSE_INDEX,
// particle-major), binding 3 the body's segments (parents before children) and binding 4 the
// model blobs in their segments' frames; each invocation builds its particle's segment frames
// in registers and places the blobs there. The host then writes 25 floats a particle, not
// 17 blobs, and does no forward kinematics.
#ifndef PIROUETTE_PIPELINES_PARTICLE_KL_LAYOUT_H
#define PIROUETTE_PIPELINES_PARTICLE_KL_LAYOUT_H  // include guard, not #pragma once: GLSL includes this too
#include "pipelines/shared_layout.h"

#define PARTICLE_KL_GROUP_SIZE 64
#define PARTICLE_KL_BINDING_MODEL 0
#define PARTICLE_KL_BINDING_OBSERVED 1
#define PARTICLE_KL_BINDING_OUT 2
#define PARTICLE_KL_MODEL_INDEX(particle, blob, particle_count) ((blob) * (particle_count) + (particle))
#define PARTICLE_KL_BINDING_POSES 0
#define PARTICLE_KL_BINDING_SEGMENTS 3
#define PARTICLE_KL_BINDING_SEGMENT_BLOBS 4
#define PARTICLE_KL_POSE_INDEX(particle, entry, pose_size) ((particle) * (pose_size) + (entry))
#define PARTICLE_KL_MAX_SEGMENTS 32  // segment frames one invocation holds
#define PARTICLE_KL_ROOT 0xffffffffu // KinematicSegment::links.x of the root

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

// One segment of the body (body/kinematics.cc is the same forward kinematics in double): its
// frame is the parent's (or, at the root, R = Rz(yaw)·Rx(pitch)·Ry(roll) of pose entries 3–5)
// times a rotation about each DOF's axis by its pose entry; its joint is the parent's joint plus
// the parent's rotation times joint_offset (at the root: pose entries 0–2 plus joint_offset).
struct KinematicSegment {
  uvec4 links;        // x = parent (PARTICLE_KL_ROOT), y = DOFs (0–2), z, w = their pose entries
  vec4 joint_offset;  // xyz, parent frame (m); w unused
  vec4 axis0;         // xyz = the first DOF's axis, unit; w unused
  vec4 axis1;         // the second's
};
PIROUETTE_CHECK_SIZE(KinematicSegment, 64)
PIROUETTE_CHECK_OFFSET(KinematicSegment, joint_offset, 16)
PIROUETTE_CHECK_OFFSET(KinematicSegment, axis1, 48)

// One model blob in its segment's frame: μ_local, α and the Cholesky factor of Σ_local. In the
// world Σ = R Σ_local Rᵀ, whose factor is R·L (not triangular, but D_KL only needs ‖U_g R L‖²
// and ln|Σ| = ln|Σ_local|), so no particle factors a covariance.
struct SegmentBlob {
  vec4 mean_weight;  // xyz = μ_local (m, from the joint), w = α
  vec4 factor_diag;  // L00, L11, L22 (Σ_local = L Lᵀ), w = ln|Σ_local|
  vec4 factor_off;   // L10, L20, L21, w unused
  uvec4 segment;     // x = the segment, yzw unused
};
PIROUETTE_CHECK_SIZE(SegmentBlob, 64)
PIROUETTE_CHECK_OFFSET(SegmentBlob, segment, 48)

struct ParticleKlParams {
  uint particle_count;
  uint blob_count;
  uint segment_count;  // posed batch only
  uint pose_size;      // posed batch only
};
PIROUETTE_CHECK_SIZE(ParticleKlParams, 16)

PIROUETTE_SHARED_END

#endif  // PIROUETTE_PIPELINES_PARTICLE_KL_LAYOUT_H
