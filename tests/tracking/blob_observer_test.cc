// The blob observer's pruned fits: every start for prune_after iterations, then the chosen one
// alone (a frame's fit) or the best search_keep (a search), must end where fitting every start
// to the end would, with the same choice.
#include "tracking/blob_observer.h"

#include <cmath>

#include <gtest/gtest.h>

#include "body/body_model.h"
#include "pipelines/blob_em/blob_em_cpu.h"
#include "support/body_voxels.h"
#include "support/test_seed.h"

namespace pirouette::tracking {
namespace {

// The built-in body standing at a random place and heading, its voxels drawn from the layout's
// blobs.
struct Scene {
  const body::BodyModel& body = body::BodyModel::builtin();
  vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  Eigen::VectorXd truth;
  Voxels voxels;
};

Scene randomScene(Rng& rng, int voxel_count) {
  Scene scene;
  scene.truth = scene.body.restPose();
  scene.truth.head<4>() << rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), 0.95, rng.uniform(-M_PI, M_PI);
  scene.voxels = testing::drawBodyVoxels(scene.body, scene.appearance, scene.truth, voxel_count, 0.05, rng);
  return scene;
}

// Three starts: the truth turned by `turn`, nudged by `nudge`, and with a thigh bent by `bend`
// and moved 5–10 cm.
std::vector<Eigen::VectorXd> threeStarts(const Scene& scene, double turn, double nudge, double bend) {
  Eigen::VectorXd turned = scene.truth, near = scene.truth, bent = scene.truth;
  turned[3] += turn;
  near.head<3>() += Eigen::Vector3d(nudge, -0.01, 0.01);
  bent[body::kRootDofs + 12] += bend;
  bent.head<3>() += Eigen::Vector3d(bend / 8, 0.0, -0.05);
  return {turned, near, bent};
}

TEST(BlobObserver, APrunedFitEndsWhereTheWholeFitOfTheChosenStartEnds) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const Scene scene = randomScene(rng, 6000);
  const body::BodyModel& body = scene.body;
  const vision::AppearanceModel& appearance = scene.appearance;
  const Voxels& voxels = scene.voxels;
  // The start nearest the truth second, so the chosen start is not the first.
  const std::vector<Eigen::VectorXd> starts = threeStarts(scene, 0.5, 0.01, 0.6);

  ObserverOptions whole_options, pruned_options;
  whole_options.prune_after = 0;
  whole_options.search_keep = 0;
  pruned_options.prune_after = 1;
  pruned_options.search_keep = 2;
  blob_em::BlobFitterCpu whole_fitter, pruned_fitter;
  BlobObserver whole(body, appearance, whole_fitter, whole_options), pruned(body, appearance, pruned_fitter, pruned_options);
  ASSERT_EQ(whole.load(voxels), Presence::kBody);
  ASSERT_EQ(pruned.load(voxels), Presence::kBody);
  const auto expectSameFit = [](const BlobFit& expected, const BlobFit& actual) {
    EXPECT_EQ(actual.hypothesis, expected.hypothesis);
    // The seam between the runs rounds the blobs to float once more: differences stay at
    // float rounding.
    EXPECT_NEAR(actual.log_likelihood, expected.log_likelihood, 1e-5 * std::abs(expected.log_likelihood));
    EXPECT_NEAR(actual.gain, expected.gain, 1e-5);
    EXPECT_NEAR(actual.divergence, expected.divergence, 1e-4);
    ASSERT_EQ(actual.blobs.size(), expected.blobs.size());
    for (std::size_t j = 0; j < expected.blobs.size(); ++j) {
      EXPECT_LT((actual.blobs[j].shape.mean - expected.blobs[j].shape.mean).norm(), 1e-5) << "blob " << j;
      EXPECT_NEAR(actual.blobs[j].weight, expected.blobs[j].weight, 1e-6) << "blob " << j;
    }
  };
  const BlobFit expected = whole.fit(starts);
  EXPECT_EQ(expected.hypothesis, 1);
  {
    SCOPED_TRACE("a frame's fit");
    expectSameFit(expected, pruned.fit(starts));
  }
  // A search keeps the best two, after one or two iterations of every start (its own
  // search_prune_after; the frame's fit stays at prune_after): their scores as the whole fit's,
  // the third's −∞.
  std::vector<double> expected_scores;
  const BlobFit searched = whole.fit(starts, &expected_scores, Detail::kFull);
  for (const int search_prune_after : {1, 2}) {
    SCOPED_TRACE(::testing::Message() << "a search pruned after " << search_prune_after);
    ObserverOptions search_options = pruned_options;
    search_options.prune_after = 0;  // so only search_prune_after can prune the search
    search_options.search_prune_after = search_prune_after;
    blob_em::BlobFitterCpu search_fitter;
    BlobObserver search(body, appearance, search_fitter, search_options);
    ASSERT_EQ(search.load(voxels), Presence::kBody);
    std::vector<double> actual_scores;
    expectSameFit(searched, search.fit(starts, &actual_scores, Detail::kFull));
    ASSERT_EQ(actual_scores.size(), 3u);
    int dropped = 0;
    for (std::size_t h = 0; h < 3; ++h) {
      if (std::isinf(actual_scores[h]) && actual_scores[h] < 0) {
        ++dropped;
        continue;
      }
      EXPECT_NEAR(actual_scores[h], expected_scores[h], 1e-4) << "start " << h;
    }
    EXPECT_EQ(dropped, 1);
  }
}

// A search on every k-th voxel (weight k) stands for one on every voxel: the same start chosen,
// the same starts left out as explaining the voxels too poorly, the chosen fit's blobs within
// 8 cm (a hand's blob has ~50 voxels, a quarter of them place its mean ~1.5 cm per axis apart
// from all of them, and five EM iterations have not converged: measured up to 5 cm). Its L/N
// is not the whole search's: fitted to a quarter of the voxels, the mixture explains them ~0.1
// nats better (in-sample optimism, ~parameters / 2 voxels), the same for every start, so the
// ranking keeps; the tracker fits the lead again on every voxel. A frame's fit still reads
// every voxel.
TEST(BlobObserver, ASearchOnEveryKthVoxelChoosesAsTheWholeSearchDoes) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const Scene scene = randomScene(rng, 8000);
  const body::BodyModel& body = scene.body;
  const vision::AppearanceModel& appearance = scene.appearance;
  const Voxels& voxels = scene.voxels;
  const std::vector<Eigen::VectorXd> starts = threeStarts(scene, 1.5, 0.02, 0.8);
  const Eigen::VectorXd& near = starts[1];
  ObserverOptions whole_options, strided_options;
  whole_options.search_stride = 1;
  strided_options.search_stride = 4;
  blob_em::BlobFitterCpu whole_fitter, strided_fitter;
  BlobObserver whole(body, appearance, whole_fitter, whole_options), strided(body, appearance, strided_fitter, strided_options);
  ASSERT_EQ(whole.load(voxels), Presence::kBody);
  ASSERT_EQ(strided.load(voxels), Presence::kBody);
  std::vector<double> expected_scores, actual_scores;
  const BlobFit expected = whole.fit(starts, &expected_scores, Detail::kSearch);
  const BlobFit actual = strided.fit(starts, &actual_scores, Detail::kSearch);
  EXPECT_EQ(strided_fitter.voxelCount(), 2000u) << "the search fitted every 4th voxel";
  EXPECT_EQ(whole_fitter.voxelCount(), 8000u);
  EXPECT_EQ(expected.hypothesis, 1);
  EXPECT_EQ(actual.hypothesis, expected.hypothesis);
  ASSERT_EQ(actual_scores.size(), expected_scores.size());
  for (std::size_t h = 0; h < starts.size(); ++h)
    EXPECT_EQ(std::isfinite(actual_scores[h]), std::isfinite(expected_scores[h])) << "start " << h;
  ASSERT_EQ(actual.blobs.size(), expected.blobs.size());
  for (std::size_t j = 0; j < expected.blobs.size(); ++j)
    EXPECT_LT((actual.blobs[j].shape.mean - expected.blobs[j].shape.mean).norm(), 0.08) << "blob " << j;
  // A frame's fit is not the search's: it reads every voxel, as the whole observer's does.
  const BlobFit frame_expected = whole.fit({near}), frame_actual = strided.fit({near});
  EXPECT_DOUBLE_EQ(frame_actual.log_likelihood, frame_expected.log_likelihood);
  EXPECT_EQ(strided_fitter.voxelCount(), 8000u);
}

}  // namespace
}  // namespace pirouette::tracking
