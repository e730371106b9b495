// Micro benchmark of the pose refinement the tracker runs on every frame's estimate (CPU):
//   build/pirouette_micro --benchmark_filter=PoseRefiner
// on voxels drawn from the layout's blobs at a pose, starting 5 cm and a few degrees off.
#include <benchmark/benchmark.h>

#include "body/body_model.h"
#include "core/sampling.h"
#include "support/body_voxels.h"
#include "tracking/pose_refiner.h"
#include "vision/appearance.h"

namespace pirouette {
namespace {

void BM_PoseRefiner(benchmark::State& state) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  Rng rng(1);
  Eigen::VectorXd truth = body.restPose();
  truth.head<3>() = Eigen::Vector3d(0.1, -0.2, 0.98);
  const tracking::Voxels voxels = testing::drawBodyVoxels(body, appearance, truth, static_cast<int>(state.range(0)), 0.05, rng);
  Eigen::VectorXd start = truth;
  start.head<3>() += Eigen::Vector3d(0.05, 0.0, -0.03);
  start.tail(start.size() - 6) += Eigen::VectorXd::Constant(start.size() - 6, 0.05);
  for (auto _ : state) {
    const tracking::PoseRefiner refiner(body, appearance, voxels, {});
    benchmark::DoNotOptimize(refiner.refine(start).data());
  }
}
BENCHMARK(BM_PoseRefiner)->Arg(12000)->Unit(benchmark::kMillisecond);

}  // namespace
}  // namespace pirouette
