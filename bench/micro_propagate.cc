// Micro benchmark of the VLMM propagation the tracker runs on every particle of every frame (CPU):
//   build/pirouette_micro --benchmark_filter=Propagat
// on a model shaped like the one learned from the CMU takes (45 clusters, full covariances over
// the 38-D feature, a VLMM over a chain of labels), 1000 particles per iteration.
#include <benchmark/benchmark.h>
#include <Eigen/Cholesky>

#include "body/body_model.h"
#include "core/random.h"
#include "tracking/propagation.h"

namespace pirouette {
namespace {

motion::MotionModel cmuShapedModel(const body::BodyModel& body, int clusters, Rng& rng) {
  motion::MotionModel model;
  for (const auto& dof : body.dofs()) model.dof_names.push_back(body.segments()[dof.segment].name + "." + dof.name);
  const int d = model.dimension(), joints = d / 2;
  for (int k = 0; k < clusters; ++k) {
    motion::Cluster c;
    c.weight = 1.0 / clusters;
    c.stay = 0.9;
    c.mean = Eigen::VectorXd::Zero(d);
    for (int j = 0; j < joints; ++j)
      c.mean[j] = rng.uniform(body.dofs()[j].min, body.dofs()[j].max) * 0.5;
    Eigen::MatrixXd a(d, d);
    for (int i = 0; i < a.size(); ++i) a.data()[i] = rng.normal(0, 0.05);
    c.cov = a * a.transpose() + Eigen::MatrixXd::Identity(d, d) * 1e-3;
    c.sqrt_cov = Eigen::LLT<Eigen::MatrixXd>(c.cov).matrixL();
    model.clusters.push_back(c);
  }
  // Labels from a chain where each cluster leads to 30 others: the tracker weighs ~30 of the
  // CMU model's 45 clusters per particle (measured on 60_12 and 135_04).
  std::vector<int> labels = {0};
  for (int i = 0; i < 20000; ++i) {
    const int next = (labels.back() * 7 + 1 + static_cast<int>(rng.uniform(0, 30 - 1e-9))) % clusters;
    labels.push_back(next);
  }
  model.vlmm = motion::Vlmm::learn({labels}, clusters, {});
  return model;
}

void BM_Propagate(benchmark::State& state) {
  const body::BodyModel& body = body::BodyModel::builtin();
  Rng rng(1);
  const motion::MotionModel model = cmuShapedModel(body, 45, rng);
  const tracking::Propagator propagator(model, body, {});
  std::vector<tracking::Particle> particles;
  for (int p = 0; p < 1000; ++p) {
    const int k = p % 45;
    particles.push_back(propagator.sample(k, tracking::Global::Zero(), rng));
  }
  for (auto _ : state) {
    for (tracking::Particle& particle : particles) propagator.propagate(particle, rng);
    benchmark::DoNotOptimize(particles.data());
  }
}
BENCHMARK(BM_Propagate)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace pirouette
