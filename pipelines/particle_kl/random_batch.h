#pragma once
// A synthetic particle_kl batch with a known answer: particle p is the observed mixture with
// its blob means moved by Gaussian noise of standard deviation spread·p/(P−1), so particle 0
// has D_KL = 0 and the divergence grows with p. The demo and the benchmark use it.
#include <vector>

#include "core/random.h"
#include "pipelines/particle_kl/particle_kl.h"

namespace pirouette::particle_kl {

// Fills pass.modelBlobs() and pass.observedBlobs() (sizes as resized). Returns the noise
// standard deviation of each particle (m).
std::vector<double> fillPerturbedBatch(ParticleKl& pass, Rng& rng, double spread = 0.10);

// The posed batch's counterpart, for the built-in body and its blob layout: the observed
// mixture is the layout's blobs at the rest pose, particle p the rest pose with every entry moved
// by Gaussian noise of spread·p/(P−1) (rad, m). Resizes the pass to `particles` × the layout's
// blobs and sets the body; returns it (for copyInputs).
PosedBody fillPerturbedPoses(ParticleKl& pass, Rng& rng, uint32_t particles, double spread = 0.10);

// A body-sized mixture of `blobs` blobs: means in a 0.6 × 0.4 × 1.8 m box, standard
// deviations 2–12 cm, weights summing to 1.
std::vector<Blob> randomBodyMixture(Rng& rng, uint32_t blobs);

}  // namespace pirouette::particle_kl
