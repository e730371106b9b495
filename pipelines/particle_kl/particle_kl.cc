#include "pipelines/particle_kl/particle_kl.h"

#include <algorithm>
#include <cmath>

#include "core/error.h"
#include "pipelines/particle_kl/particle_kl_cpu.h"
#include "pipelines/particle_kl/particle_kl_vulkan.h"

namespace pirouette::particle_kl {
namespace {

vec4 vec4Of(const Eigen::Vector3d& v, double w) {
  return {static_cast<float>(v.x()), static_cast<float>(v.y()), static_cast<float>(v.z()), static_cast<float>(w)};
}
vec4 diagonalOf(const Eigen::Matrix3d& m, double w) { return vec4Of(m.diagonal(), w); }
vec4 upperOf(const Eigen::Matrix3d& m) { return vec4Of(Eigen::Vector3d(m(0, 1), m(0, 2), m(1, 2)), 0.0); }
vec4 lowerOf(const Eigen::Matrix3d& m) { return vec4Of(Eigen::Vector3d(m(1, 0), m(2, 0), m(2, 1)), 0.0); }

}  // namespace

ModelBlob packModelBlob(const Blob& blob) {
  if (!(blob.weight >= 0.0)) throw Error("model blob weight must be ≥ 0");
  if (!isSymmetricPositiveDefinite(blob.shape.cov)) throw Error("model blob covariance is not SPD");
  return {vec4Of(blob.shape.mean, blob.weight), diagonalOf(blob.shape.cov, 0.0), upperOf(blob.shape.cov)};
}

ObservedBlob packObservedBlob(const Blob& blob) {
  if (!(blob.weight > 0.0)) throw Error("observed blob weight must be > 0");
  const WhitenedGaussian3 g = whiten(blob.shape);
  return {vec4Of(g.mean, std::log(blob.weight)), diagonalOf(g.whitening, g.log_det_cov), lowerOf(g.whitening)};
}

Blob unpackModelBlob(const ModelBlob& packed) {
  Blob blob;
  blob.shape.mean = {packed.mean_weight.x, packed.mean_weight.y, packed.mean_weight.z};
  const auto& d = packed.cov_diag;
  const auto& o = packed.cov_off;
  blob.shape.cov << d.x, o.x, o.y, o.x, d.y, o.z, o.y, o.z, d.z;
  blob.weight = packed.mean_weight.w;
  return blob;
}

void copyInputs(ParticleKl& from, ParticleKl& to) {
  to.resize(from.particleCount(), from.blobCount());
  std::copy(from.modelBlobs().begin(), from.modelBlobs().end(), to.modelBlobs().begin());
  std::copy(from.observedBlobs().begin(), from.observedBlobs().end(), to.observedBlobs().begin());
}

double maxRelativeDifference(std::span<const float> expected, std::span<const float> actual) {
  if (expected.size() != actual.size()) throw Error("maxRelativeDifference: sizes differ");
  double worst = 0.0;
  for (std::size_t i = 0; i < expected.size(); ++i) {
    const double e = expected[i];
    worst = std::max(worst, std::abs(double{actual[i]} - e) / std::max(1.0, std::abs(e)));
  }
  return worst;
}

std::unique_ptr<ParticleKl> createParticleKl(const gpu::Backend& backend) {
  if (backend.isVulkan()) return std::make_unique<ParticleKlVulkan>(backend.context());
  return std::make_unique<ParticleKlCpu>();
}

}  // namespace pirouette::particle_kl
