#include "pipelines/particle_kl/random_batch.h"

#include "body/kinematics.h"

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

PosedBody fillPerturbedPoses(ParticleKl& pass, Rng& rng, uint32_t particles, double spread) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  const auto blobs = static_cast<uint32_t>(appearance.size());
  pass.resize(particles, blobs);
  const Eigen::VectorXd rest = body.restPose();
  std::vector<Blob> observed(blobs);
  appearance.placeShapes(body::forwardKinematics(body, rest), observed);
  for (uint32_t b = 0; b < blobs; ++b) pass.observedBlobs()[b] = packObservedBlob(observed[b]);
  PosedBody packed = packBody(body, appearance);
  pass.setBody(packed);
  for (uint32_t p = 0; p < particles; ++p) {
    const double noise = particles > 1 ? spread * p / (particles - 1) : 0.0;
    const std::span<float> pose = pass.pose(p);
    for (std::size_t i = 0; i < pose.size(); ++i) pose[i] = static_cast<float>(rest[static_cast<Eigen::Index>(i)] + rng.normal(0, noise));
  }
  return packed;
}

}  // namespace pirouette::particle_kl
