#include "pipelines/particle_kl/particle_kl_cpu.h"

#include <cmath>

#include "core/error.h"
#include "core/parallel.h"

namespace pirouette::particle_kl {
namespace {

WhitenedGaussian3 unpackObserved(const ObservedBlob& packed) {
  WhitenedGaussian3 g;
  g.mean = {packed.mean_log_weight.x, packed.mean_log_weight.y, packed.mean_log_weight.z};
  const auto& d = packed.whitening_diag;
  const auto& o = packed.whitening_off;
  g.whitening << d.x, 0, 0, o.x, d.y, 0, o.y, o.z, d.z;
  g.log_det_cov = d.w;
  return g;
}

}  // namespace

double referenceDivergence(std::span<const ModelBlob> model, uint32_t particle, uint32_t particle_count,
                           std::span<const ObservedBlob> observed) {
  double total = 0.0;
  for (uint32_t b = 0; b < observed.size(); ++b) {
    const Blob f = unpackModelBlob(model[PARTICLE_KL_MODEL_INDEX(std::size_t{particle}, b, particle_count)]);
    if (f.weight == 0.0) continue;
    const double log_beta = observed[b].mean_log_weight.w;
    total += f.weight * (klDivergence(f.shape, unpackObserved(observed[b])) + std::log(f.weight) - log_beta);
  }
  return total;
}

void ParticleKlCpu::resize(uint32_t particles, uint32_t blobs) {
  particles_ = particles;
  blobs_ = blobs;
  model_.resize(std::size_t{particles} * blobs);
  observed_.resize(blobs);
  divergence_.resize(particles);
}

std::span<const float> ParticleKlCpu::run() {
  const Stopwatch watch;
  parallelFor(particles_, [&](std::size_t begin, std::size_t end) {
    for (std::size_t p = begin; p < end; ++p) {
      divergence_[p] = static_cast<float>(referenceDivergence(model_, static_cast<uint32_t>(p), particles_, observed_));
    }
  });
  timings_ = {{"particle_kl", watch.seconds() * 1e3}};
  return divergence_;
}

}  // namespace pirouette::particle_kl
