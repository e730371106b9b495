#include "pipelines/particle_kl/random_batch.h"

namespace pirouette::particle_kl {

std::vector<Blob> randomBodyMixture(Rng& rng, uint32_t blobs) {
  std::vector<Blob> mixture(blobs);
  double total = 0.0;
  for (Blob& blob : mixture) {
    blob.shape.mean = {rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.0, 1.8)};
    blob.shape.cov = randomCovariance(rng, 0.02, 0.12);
    blob.weight = rng.uniform(0.5, 1.5);
    total += blob.weight;
  }
  for (Blob& blob : mixture) blob.weight /= total;
  return mixture;
}

std::vector<double> fillPerturbedBatch(ParticleKl& pass, Rng& rng, double spread) {
  const uint32_t particles = pass.particleCount();
  const uint32_t blobs = pass.blobCount();
  const std::vector<Blob> observed = randomBodyMixture(rng, blobs);
  for (uint32_t b = 0; b < blobs; ++b) pass.observedBlobs()[b] = packObservedBlob(observed[b]);

  std::vector<double> noise(particles);
  for (uint32_t p = 0; p < particles; ++p) {
    noise[p] = particles > 1 ? spread * p / (particles - 1) : 0.0;
    for (uint32_t b = 0; b < blobs; ++b) {
      Blob blob = observed[b];
      blob.shape.mean += Eigen::Vector3d(rng.normal(), rng.normal(), rng.normal()) * noise[p];
      pass.modelBlob(p, b) = packModelBlob(blob);
    }
  }
  return noise;
}

}  // namespace pirouette::particle_kl
