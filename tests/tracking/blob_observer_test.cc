// The blob observer's pruned fits: every start for prune_after iterations, then the chosen one
// alone (a frame's fit) or the best search_keep (a search), must end where fitting every start
// to the end would, with the same choice.
#include "tracking/blob_observer.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <gtest/gtest.h>

#include "body/body_model.h"
#include "body/kinematics.h"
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
  // Every iteration on every voxel here (see the coarse tests below).
  for (ObserverOptions* options : {&whole_options, &pruned_options}) options->starts_stride = options->coarse_stride = 1;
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

// A recovery (a search on a frame lost while tracking) ranks its starts for pruning on every
// search_starts_stride-th of the search's voxels, then fits the kept ones on the search's own:
// the same start chosen as by the search, the chosen fit on the search's voxels, its blobs
// within 8 cm of the search's (see above), and not the search's fit to the bit (its first
// iterations saw other voxels).
TEST(BlobObserver, ARecoveryRanksItsStartsOnFewerVoxelsAndChoosesAsTheSearchDoes) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const Scene scene = randomScene(rng, 8000);
  const std::vector<Eigen::VectorXd> starts = threeStarts(scene, 1.5, 0.02, 0.8);
  ObserverOptions options;
  options.search_stride = 2;
  options.search_starts_stride = 4;
  options.search_keep = 2;  // of three starts: the ranking decides
  blob_em::BlobFitterCpu search_fitter, recovery_fitter;
  BlobObserver search(scene.body, scene.appearance, search_fitter, options), recovery(scene.body, scene.appearance, recovery_fitter, options);
  ASSERT_EQ(search.load(scene.voxels), Presence::kBody);
  ASSERT_EQ(recovery.load(scene.voxels), Presence::kBody);
  std::vector<double> search_scores, recovery_scores;
  const BlobFit expected = search.fit(starts, &search_scores, Detail::kSearch);
  const BlobFit actual = recovery.fit(starts, &recovery_scores, Detail::kRecovery);
  EXPECT_EQ(expected.hypothesis, 1);
  EXPECT_EQ(actual.hypothesis, expected.hypothesis);
  EXPECT_EQ(recovery_fitter.voxelCount(), 4000u) << "the kept starts end on the search's voxels";
  EXPECT_NE(actual.log_likelihood, expected.log_likelihood) << "the ranking iterations fitted the same voxels";
  EXPECT_NEAR(actual.log_likelihood, expected.log_likelihood, 0.05);
  ASSERT_EQ(actual.blobs.size(), expected.blobs.size());
  for (std::size_t j = 0; j < expected.blobs.size(); ++j)
    EXPECT_LT((actual.blobs[j].shape.mean - expected.blobs[j].shape.mean).norm(), 0.08) << "blob " << j;
  // One start pruned in each, not always the same: the two wrong ones can rank either way on
  // fewer voxels (in ~6 % of seeds).
  const auto pruned = [](const std::vector<double>& scores) { return std::count(scores.begin(), scores.end(), -INFINITY); };
  EXPECT_EQ(pruned(search_scores), 1);
  EXPECT_EQ(pruned(recovery_scores), 1);
  EXPECT_TRUE(std::isfinite(recovery_scores[actual.hypothesis]));
}

// The levels of a frame's fit, as ObserverOptions documents them: the starts' iterations on every
// starts_stride-th voxel when they are pruned, the chosen start's before coarse_iterations on
// every coarse_stride-th, never the last iteration.
TEST(BlobObserver, AFrameFitsLevelsAreTheDocumentedOnes) {
  const auto levels = [](const ObserverOptions& options, std::uint32_t iterations, bool pruned) {
    std::vector<std::array<std::uint32_t, 3>> out;
    for (const StrideLevel& l : frameFitLevels(options, iterations, pruned)) out.push_back({l.end, l.stride, l.starts ? 1u : 0u});
    return out;
  };
  using Levels = std::vector<std::array<std::uint32_t, 3>>;
  ObserverOptions options;  // prune after 1, starts every 8th, then every 4th before iteration 4
  EXPECT_EQ(levels(options, 5, true), (Levels{{1, 8, 1}, {4, 4, 0}, {5, 1, 0}}));
  EXPECT_EQ(levels(options, 5, false), (Levels{{4, 4, 0}, {5, 1, 0}}));
  EXPECT_EQ(levels(options, 3, false), (Levels{{2, 4, 0}, {3, 1, 0}})) << "the last iteration on every voxel";
  EXPECT_EQ(levels(options, 1, false), (Levels{{1, 1, 0}}));
  ObserverOptions plain_starts = options;
  plain_starts.starts_stride = 1;
  EXPECT_EQ(levels(plain_starts, 5, true), (Levels{{1, 1, 1}, {4, 4, 0}, {5, 1, 0}})) << "the starts on every voxel";
  ObserverOptions late = options;
  late.prune_after = 4;
  EXPECT_EQ(levels(late, 5, true), (Levels{{4, 8, 1}, {5, 1, 0}})) << "no coarse level inside the starts' one";
  ObserverOptions no_coarse = options;
  no_coarse.coarse_stride = 1;
  EXPECT_EQ(levels(no_coarse, 5, false), (Levels{{5, 1, 0}}));
}

// A frame's fit on every k-th voxel first (ObserverOptions: the starts' first iteration on every
// 8th, the chosen start's next three on every 4th, the last on every voxel) against the fit on
// every voxel, both against the blobs the voxels were drawn from: the same start chosen, and
// blob means nearly as close to the truth. Measured over 30 seeds: the means 0.87 cm from the
// truth on every voxel, 1.21 cm on the coarse schedule (at worst 0.70 cm more; the worst blob
// 2.4 against 4.6 cm: a blob of ~40 voxels moves ~σ/√40 ≈ 0.8 cm with the sample it is fitted
// to, and one iteration on every voxel does not take all of that back), L/N at most 0.015 lower,
// D_KL(F‖G) at most 0.11 higher. Over 1000 seeds: |ΔL/N| at most 0.018, |ΔD_KL| 0.11 at the 99th
// percentile and 0.16 at most (one CI run's seed, PIROUETTE_TEST_SEED=9817525781827010296: 0.25),
// the worst blob 5.6 cm at the 99th percentile and 7.2 at most (7.4 in a run of 600), the mean
// error 1.8 cm at most and at most 0.9 cm more than on every voxel: the bounds below leave room
// for that tail (0.2 and 7 cm failed about one run in 200; these, one run in 2500).
TEST(BlobObserver, AFrameFitOnCoarseVoxelsFirstLandsNearTheTruthAsTheFitOnEveryVoxelDoes) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const Scene scene = randomScene(rng, 8000);
  const std::vector<Eigen::VectorXd> starts = threeStarts(scene, 0.5, 0.01, 0.6);
  ObserverOptions whole_options, coarse_options;
  whole_options.starts_stride = 1;
  whole_options.coarse_stride = 1;
  ASSERT_GT(coarse_options.starts_stride, 1);
  ASSERT_GT(coarse_options.coarse_stride, 1);
  blob_em::BlobFitterCpu whole_fitter, coarse_fitter;
  BlobObserver whole(scene.body, scene.appearance, whole_fitter, whole_options);
  BlobObserver coarse(scene.body, scene.appearance, coarse_fitter, coarse_options);
  ASSERT_EQ(whole.load(scene.voxels), Presence::kBody);
  ASSERT_EQ(coarse.load(scene.voxels), Presence::kBody);
  const BlobFit expected = whole.fit(starts);
  const BlobFit actual = coarse.fit(starts);
  EXPECT_EQ(coarse_fitter.voxelCount(), 8000u) << "the last iteration fitted every voxel";
  EXPECT_EQ(expected.hypothesis, 1);
  EXPECT_EQ(actual.hypothesis, expected.hypothesis);
  EXPECT_NEAR(actual.log_likelihood, expected.log_likelihood, 0.03);
  EXPECT_NEAR(actual.divergence, expected.divergence, 0.3);
  const std::vector<ColourBlob> truth = scene.appearance.place(body::forwardKinematics(scene.body, scene.truth));
  ASSERT_EQ(actual.blobs.size(), truth.size());
  ASSERT_EQ(expected.blobs.size(), truth.size());
  double whole_error = 0, coarse_error = 0;
  for (std::size_t j = 0; j < truth.size(); ++j) {
    const double error = (actual.blobs[j].shape.mean - truth[j].shape.mean).norm();
    EXPECT_LT(error, 0.09) << "blob " << j;
    coarse_error += error / static_cast<double>(truth.size());
    whole_error += (expected.blobs[j].shape.mean - truth[j].shape.mean).norm() / static_cast<double>(truth.size());
  }
  EXPECT_LT(coarse_error, 0.025);
  EXPECT_LT(coarse_error, whole_error + 0.012);
}

// A blob with fewer voxels behind it than blob EM's min_count keeps its start; on coarse voxels it
// needs as many coarse voxels, not one coarse voxel of weight k. The scene's outermost blob (a
// hand's) loses every voxel within 25 cm but two at its mean, the first of them a coarse voxel:
// its covariance must stay the start's, as on every voxel. (Counted by weight, the coarse voxel
// alone moved the blob onto itself, σ ~6 mm, D_KL(F‖G) up by ~2.8 on a CMU frame.)
TEST(BlobObserver, ABlobWithTooFewCoarseVoxelsKeepsItsStart) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  Scene scene = randomScene(rng, 8000);
  const std::vector<ColourBlob> placed = scene.appearance.place(body::forwardKinematics(scene.body, scene.truth));
  std::size_t outer = 0;
  const auto reach = [&](std::size_t j) { return (placed[j].shape.mean - placed[0].shape.mean).norm(); };
  for (std::size_t j = 1; j < placed.size(); ++j)
    if (reach(j) > reach(outer)) outer = j;
  const Eigen::Vector3f centre = placed[outer].shape.mean.cast<float>();
  Voxels voxels;
  for (int copy = 0; copy < 2; ++copy) {
    voxels.positions.push_back(centre + Eigen::Vector3f(0.005f * static_cast<float>(copy), 0.0f, 0.0f));
    voxels.colours.push_back(placed[outer].colour_mean.cast<float>());
  }
  for (std::size_t i = 0; i < scene.voxels.size(); ++i) {
    if ((scene.voxels.positions[i] - centre).norm() < 0.25f) continue;
    voxels.positions.push_back(scene.voxels.positions[i]);
    voxels.colours.push_back(scene.voxels.colours[i]);
  }
  ObserverOptions whole_options, coarse_options;
  whole_options.coarse_stride = 1;
  coarse_options.em_iterations = 5;  // one start: iterations 0–3 on every 8th voxel, the last on every voxel
  coarse_options.coarse_stride = 8;
  coarse_options.coarse_iterations = 4;
  blob_em::BlobFitterCpu whole_fitter, coarse_fitter;
  BlobObserver whole(scene.body, scene.appearance, whole_fitter, whole_options);
  BlobObserver coarse(scene.body, scene.appearance, coarse_fitter, coarse_options);
  ASSERT_EQ(whole.load(voxels), Presence::kBody);
  ASSERT_EQ(coarse.load(voxels), Presence::kBody);
  const ColourBlob expected = whole.fit({scene.truth}).blobs[outer];
  const ColourBlob actual = coarse.fit({scene.truth}).blobs[outer];
  ASSERT_LT(expected.count, 3.0) << "the blob is starved on every voxel";
  EXPECT_LT((expected.shape.cov - placed[outer].shape.cov).norm(), 1e-6 * placed[outer].shape.cov.norm());
  EXPECT_LT((actual.shape.cov - placed[outer].shape.cov).norm(), 1e-6 * placed[outer].shape.cov.norm());
  EXPECT_LT((actual.shape.mean - placed[outer].shape.mean).norm(), 1e-6);
}

// The skeletal appearance (skeletalAppearance): learned from the same fits as the appearance, it
// has the appearance's blobs and colours on the layout's geometry. The learning pose is the truth
// turned by 0.2 rad, as a tracker's first poses are off: the learned geometry takes the error
// (its blobs move off the layout's), the skeletal one does not.
TEST(BlobObserver, TheSkeletalAppearanceHasTheLearnedColoursOnTheLayoutsGeometry) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const Scene scene = randomScene(rng, 6000);
  Eigen::VectorXd learning_pose = scene.truth;
  learning_pose[3] += 0.2;
  blob_em::BlobFitterCpu fitter;
  BlobObserver observer(scene.body, scene.appearance, fitter, ObserverOptions{});
  EXPECT_FALSE(observer.skeletalAppearance().learned());
  observer.learnAppearance({scene.voxels}, {learning_pose});
  const vision::AppearanceModel& learned = observer.appearance();
  const vision::AppearanceModel& skeletal = observer.skeletalAppearance();
  const vision::AppearanceModel& layout = scene.appearance;
  ASSERT_EQ(learned.size(), layout.size()) << "uniformly random colours split no blob";
  ASSERT_EQ(skeletal.size(), learned.size());
  EXPECT_TRUE(skeletal.learned());
  double moved = 0;  // m, the learned blobs' largest move off the layout's place on the bone
  for (std::size_t i = 0; i < layout.size(); ++i) {
    const vision::AppearanceBlob &s = skeletal.blobs()[i], &l = learned.blobs()[i], &b = layout.blobs()[i];
    EXPECT_EQ(s.segment, b.segment) << i;
    EXPECT_EQ(s.offset, b.offset) << i;
    EXPECT_EQ((s.across - b.across).norm(), 0.0) << i;
    EXPECT_EQ((s.sigma - b.sigma).norm(), 0.0) << i;
    EXPECT_NEAR(s.weight, b.weight, 1e-12) << i;
    EXPECT_LT((s.colour_mean - l.colour_mean).norm(), 1e-12) << i;
    EXPECT_LT((s.colour_cov - l.colour_cov).norm(), 1e-12) << i;
    const double length = scene.body.segments()[b.segment].bone.norm();
    moved = std::max(moved, std::abs(l.offset - b.offset) * length + (l.across - b.across).norm());
  }
  EXPECT_GT(moved, 0.05);  // measured 0.096–0.111
}

}  // namespace
}  // namespace pirouette::tracking
