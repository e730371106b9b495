#include "tracking/pose_refiner.h"

#include <gtest/gtest.h>

#include "body/kinematics.h"
#include "core/error.h"
#include "core/gaussian.h"
#include "core/sampling.h"
#include "support/body_voxels.h"
#include "support/test_seed.h"

namespace pirouette::tracking {
namespace {

TEST(PoseRefiner, ArticulatedEmFindsThePoseThatMadeTheVoxels) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  Eigen::VectorXd truth = body.restPose();
  truth.head<4>() << rng.uniform(-1, 1), rng.uniform(-1, 1), 0.95, rng.uniform(-M_PI, M_PI);
  // Arms out, a knee bent: a pose whose heading the blobs tell (with the arms down the body is
  // nearly a cylinder, and the likelihood's best heading strays by 0.1 rad on 20 000 draws).
  truth[body::kRootDofs + 12] = 0.5;
  const Voxels voxels = testing::drawBodyVoxels(body, appearance, truth, 20000, 0.05, rng);
  // The search's typical error: the pelvis 10 cm low, the heading 10° off, a knee bent.
  Eigen::VectorXd start = truth;
  start.head<4>() += Eigen::Vector4d(0.04, -0.04, -0.10, 0.17);
  start[body::kRootDofs + 12] += 0.4;
  RefineOptions options;
  options.rounds = 40;
  options.max_voxels = 20000;  // all of them: the test is of the optimum, not of the subsample
  const PoseRefiner refiner(body, appearance, voxels, options);
  double reported = NAN;
  const Eigen::VectorXd refined = refiner.refine(start, &reported);
  EXPECT_EQ(reported, refiner.logLikelihood(refined));
  EXPECT_GT(refiner.logLikelihood(refined), refiner.logLikelihood(start));
  // The maximum found, not a point short of it: the truth's likelihood or better, to 0.008
  // nats per voxel (the start is 0.45 below; the worst of 260 seeds 0.0052), the truth taken
  // with the forearm twists the refinement ended at. A forearm's twist moves no joint, only its
  // blobs' elliptical sections (the measured layout's forearms are 4.2 × 2.9 cm across), and a
  // section turned by π is nearly the same: in about half the runs a twist ends far from the
  // truth (0.2–2.1 rad, often at its ±120° bound, the edge of that second basin), ~0.005–0.013
  // nats per voxel below it (60 seeds; the hand-set layout's round forearms had no such basin).
  Eigen::VectorXd truth_with_twists = truth;
  for (const char* twist : {"l_forearm.twist", "r_forearm.twist"}) truth_with_twists[body.poseIndex(twist)] = refined[body.poseIndex(twist)];
  EXPECT_GT(refiner.logLikelihood(refined), refiner.logLikelihood(truth_with_twists) - 8e-3);
  // The root within 15 mm (the worst of 260 seeds: 11.6), its heading within 0.09 rad (0.06 failed
  // 2 seeds of 300, at 0.061 and 0.069: the arms-out body's heading is told to a few degrees).
  // Known: about one seed in a thousand (PIROUETTE_TEST_SEED=16468970733345191441) ends in a
  // basin 0.21 rad off with L below the truth's, and fails here and above: the climb's limit.
  // Left failing rather than hidden.
  EXPECT_LT((refined.head<3>() - truth.head<3>()).norm(), 0.015) << refined.head<4>().transpose();
  EXPECT_NEAR(std::remainder(refined[3] - truth[3], 2 * M_PI), 0.0, 0.09);
  // Every joint where the truth has it, to the draws' own noise.
  const auto got = body::forwardKinematics(body, refined), want = body::forwardKinematics(body, truth);
  for (std::size_t s = 0; s < body.segments().size(); ++s) {
    EXPECT_LT((got[s].joint - want[s].joint).norm(), 0.02) << body.segments()[s].name;
    EXPECT_LT((got[s].end - want[s].end).norm(), 0.03) << body.segments()[s].name << " end";
  }
}

TEST(PoseRefiner, AtTheTruthItStaysPut) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  Eigen::VectorXd truth = body.restPose();
  truth.head<3>() << 0, 0, 0.95;
  const Voxels voxels = testing::drawBodyVoxels(body, appearance, truth, 20000, 0.05, rng);
  RefineOptions options;
  options.max_voxels = 20000;
  const PoseRefiner refiner(body, appearance, voxels, options);
  EXPECT_LT((refiner.refine(truth).head<3>() - truth.head<3>()).norm(), 0.01);
}

// The layout cannot tell a lean from where the torso's volume lies, so with it the refinement
// keeps the start's lean; a learned appearance refines it with the rest.
TEST(PoseRefiner, TheLayoutLeavesTheLeanAndALearnedAppearanceRefinesIt) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel layout = vision::AppearanceModel::fromLayout(body);
  Eigen::VectorXd truth = body.restPose();
  truth.head<4>() << 0.1, -0.2, 0.95, 0.4;
  truth[body::kRootDofs + 12] = 0.5;  // a knee bent, as above (the rest pose has the arms out)
  const Voxels voxels = testing::drawBodyVoxels(body, layout, truth, 20000, 0.05, rng);
  const int pitch = body.poseIndex("root.pitch"), roll = body.poseIndex("root.roll"), spine = body.poseIndex("abdomen.flex");
  const std::vector<int> lean = leanEntries(body);
  ASSERT_EQ(lean, (std::vector<int>{pitch, roll, spine}));
  Eigen::VectorXd start = truth;
  start[pitch] += 0.3;  // pitched forward,
  start[roll] -= 0.2;   // rolled,
  start[spine] += 0.4;  // the spine bent
  start[0] += 0.03;     // and moved
  RefineOptions options;
  options.rounds = 40;
  options.max_voxels = 20000;
  const PoseRefiner with_layout(body, layout, voxels, options);
  const Eigen::VectorXd kept = with_layout.refine(start);
  for (const int index : lean) EXPECT_EQ(kept[index], start[index]) << body.poseName(index);
  // The rest is refined: measured, L rises by 1.2–1.45 nats per voxel in 60 runs.
  EXPECT_GT(with_layout.logLikelihood(kept), with_layout.logLikelihood(start) + 0.5);
  // The same blobs, learned (one step at the true pose, the fits being the blobs placed there).
  vision::AppearanceModel learned = layout;
  learned.learn(body, {body::forwardKinematics(body, truth)}, {layout.place(body::forwardKinematics(body, truth))});
  ASSERT_TRUE(learned.learned());
  const Eigen::VectorXd refined = PoseRefiner(body, learned, voxels, options).refine(start);
  // Every entry nearer the truth, and the torso above the spine (pitch + flex, one axis here)
  // where it should be. Even at the generating blobs the pelvis' own tilt is weakly told: over
  // 60 runs the optimum of these draws had it up to 0.17 rad off, the spine bent back by as much,
  // while pitch + flex stayed within 0.035 of the truth and the roll within 0.02.
  for (const int index : lean)
    EXPECT_LT(std::abs(refined[index] - truth[index]), std::abs(start[index] - truth[index])) << body.poseName(index);
  EXPECT_NEAR(refined[pitch] + refined[spine], truth[pitch] + truth[spine], 0.1);
  EXPECT_NEAR(refined[roll], truth[roll], 0.1);
}

TEST(PoseRefiner, TheLimbsAreTheArmsAndTheLegsWithTheirBlobs) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  const std::vector<Limb> found = limbs(body, appearance);
  const auto entriesOf = [&](std::initializer_list<const char*> names) {
    std::vector<int> out;
    for (const char* name : names) out.push_back(body.poseIndex(name));
    return out;
  };
  ASSERT_EQ(found.size(), 4u);
  EXPECT_EQ(found[0].entries, entriesOf({"l_upper_arm.elevate", "l_upper_arm.swing", "l_forearm.twist", "l_forearm.flex"}));
  EXPECT_EQ(found[1].entries, entriesOf({"r_upper_arm.elevate", "r_upper_arm.swing", "r_forearm.twist", "r_forearm.flex"}));
  EXPECT_EQ(found[2].entries, entriesOf({"l_thigh.flex", "l_thigh.abduct", "l_shin.twist", "l_shin.flex", "l_foot.flex"}));
  EXPECT_EQ(found[3].entries, entriesOf({"r_thigh.flex", "r_thigh.abduct", "r_shin.twist", "r_shin.flex", "r_foot.flex"}));
  // Every blob off the spine is on exactly one limb, and the limb is its segment's.
  std::vector<int> owner(appearance.size(), -1);
  for (std::size_t l = 0; l < found.size(); ++l) {
    for (const int j : found[l].blobs) {
      EXPECT_EQ(owner[j], -1);
      owner[j] = static_cast<int>(l);
    }
  }
  for (std::size_t j = 0; j < appearance.size(); ++j) {
    const std::string& segment = body.segments()[appearance.blobs()[j].segment].name;
    const bool on_spine = segment == "pelvis" || segment == "abdomen" || segment == "chest" || segment == "head";
    EXPECT_EQ(owner[j] == -1, on_spine) << segment;
  }
}

// The root placed as below, every joint angle drawn within its bounds.
Eigen::VectorXd randomJointPose(const body::BodyModel& body, Rng& rng) {
  const Eigen::VectorXd lower = body.lowerBounds(), upper = body.upperBounds();
  Eigen::VectorXd pose = body.restPose();
  pose.head<4>() << 0.1, -0.2, 0.95, 0.4;
  for (int e = body::kRootDofs; e < pose.size(); ++e) pose[e] = rng.uniform(lower[e], upper[e]);
  return pose;
}

// By brute force: each limb in turn takes the candidate's angles (or keeps its own) where the
// whole pose's `score` is highest.
template <typename Score>
Eigen::VectorXd limbsByBruteForce(const body::BodyModel& body, const vision::AppearanceModel& appearance, Eigen::VectorXd pose,
                                  const std::vector<Eigen::VectorXd>& candidates, Score score) {
  for (const Limb& limb : limbs(body, appearance)) {
    Eigen::VectorXd best = pose;
    for (const Eigen::VectorXd& candidate : candidates) {
      Eigen::VectorXd trial = pose;
      for (const int e : limb.entries) trial[e] = candidate[e];
      if (score(trial) > score(best)) best = trial;
    }
    pose = best;
  }
  return pose;
}

// A limb's choice made from its own blobs' terms on every k-th voxel is the one the whole
// likelihood makes on those voxels.
TEST(PoseRefiner, ALimbSearchChoosesWhatTheWholeLikelihoodChooses) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  const auto randomPose = [&] { return randomJointPose(body, rng); };
  // Every voxel four times in a row: the search, on every 4th, sees each once; searched on the
  // first quarter (a stride not applied) it would see a quarter of the body.
  constexpr int kUnique = 1000, kRepeats = 4;
  const Voxels unique = testing::drawBodyVoxels(body, appearance, randomPose(), kUnique, 0.05, rng);
  Voxels repeated;
  for (std::size_t i = 0; i < unique.size(); ++i) {
    for (int r = 0; r < kRepeats; ++r) repeated.positions.push_back(unique.positions[i]), repeated.colours.push_back(unique.colours[i]);
  }
  RefineOptions options;
  options.max_voxels = kUnique * kRepeats;
  options.limb_voxels = kUnique;
  const PoseRefiner searcher(body, appearance, repeated, options);
  options.max_voxels = kUnique;
  const PoseRefiner whole(body, appearance, unique, options);  // the same voxels once each, the same outlier box
  std::vector<Eigen::VectorXd> candidates;
  for (int c = 0; c < 40; ++c) candidates.push_back(randomPose());
  const Eigen::VectorXd start = randomPose();
  const Eigen::VectorXd expected =
      limbsByBruteForce(body, appearance, start, candidates, [&](const Eigen::VectorXd& q) { return whole.logLikelihood(q); });
  ASSERT_NE(expected, start);  // some limb moved, or the test would show nothing
  EXPECT_EQ(searcher.searchLimbs(start, candidates), expected);
  EXPECT_EQ(searcher.searchLimbs(start, {}), start);
}

// An arm down where the voxels have it out, and a leg straight where they have it bent: from
// the behaviour model's poses the search takes back the limbs articulated EM cannot reach.
TEST(PoseRefiner, ALimbSearchTakesBackAnArmAndALegFromTheCandidates) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  Eigen::VectorXd truth = body.restPose();  // the arms out
  truth.head<4>() << 0.1, -0.2, 0.95, 0.4;
  truth[body.poseIndex("r_thigh.flex")] = -0.8, truth[body.poseIndex("r_shin.flex")] = 1.2;
  const Voxels voxels = testing::drawBodyVoxels(body, appearance, truth, 20000, 0.05, rng);
  RefineOptions options;
  options.max_voxels = 20000;
  const PoseRefiner refiner(body, appearance, voxels, options);
  Eigen::VectorXd start = truth;
  start[body.poseIndex("l_upper_arm.elevate")] = body.lowerBounds()[body.poseIndex("l_upper_arm.elevate")];
  start[body.poseIndex("r_thigh.flex")] = start[body.poseIndex("r_shin.flex")] = 0;
  // The truth's arm in one candidate and its leg in another, each among wrong limbs.
  Eigen::VectorXd with_arm = body.restPose(), with_leg = body.restPose();
  with_arm[body.poseIndex("r_thigh.flex")] = 0.5;
  for (const char* name : {"r_thigh.flex", "r_shin.flex"}) with_leg[body.poseIndex(name)] = truth[body.poseIndex(name)];
  with_leg[body.poseIndex("l_upper_arm.elevate")] = 0.3;
  const Eigen::VectorXd searched = refiner.searchLimbs(start, {with_leg, with_arm});
  for (int e = 0; e < truth.size(); ++e) EXPECT_DOUBLE_EQ(searched[e], truth[e]) << body.poseName(e);
}

// Four cameras 3 m from the subject, 1.5 m up, as the studio's.
std::vector<Eigen::Vector3f> studioCameras(const Eigen::VectorXd& pose) {
  std::vector<Eigen::Vector3f> centres;
  for (int c = 0; c < 4; ++c) {
    const double angle = M_PI / 4 + c * M_PI / 2;
    centres.push_back(Eigen::Vector3f(static_cast<float>(pose[0] + 3 * std::cos(angle)), static_cast<float>(pose[1] + 3 * std::sin(angle)), 1.5f));
  }
  return centres;
}

// The share of the rays no blob meets, against a march along every ray: a ray is met when some
// point of it, 1 mm apart from the camera to twice the voxel's distance, lies within the shell.
TEST(PoseRefiner, TheSilhouettesRaysMissedAreThoseThatPassNoBlob) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  Eigen::VectorXd truth = body.restPose();
  truth.head<4>() << 0.1, -0.2, 0.95, rng.uniform(-M_PI, M_PI);
  constexpr int kVoxels = 200;
  Voxels voxels = testing::drawBodyVoxels(body, appearance, truth, kVoxels, 0.05, rng);
  voxels.camera_centres = studioCameras(truth);
  RefineOptions options;
  options.max_voxels = options.limb_voxels = kVoxels;  // every voxel's rays
  options.silhouette_weight = 1;
  const PoseRefiner refiner(body, appearance, voxels, options);
  // The left arm down and the right leg forward: the rays through where they were are missed.
  Eigen::VectorXd moved = truth;
  moved[body.poseIndex("l_upper_arm.elevate")] = body.lowerBounds()[body.poseIndex("l_upper_arm.elevate")];
  moved[body.poseIndex("r_thigh.flex")] = -1.0;
  const auto marched = [&](const Eigen::VectorXd& pose) {
    const std::vector<ColourBlob> blobs = appearance.place(body::forwardKinematics(body, pose));
    std::vector<WhitenedGaussian3> whitened;
    for (const ColourBlob& b : blobs) whitened.push_back(whiten(b.shape));
    const double shell = options.silhouette_sigma * options.silhouette_sigma;
    int missed = 0, rays = 0;
    for (const Eigen::Vector3f& x : voxels.positions) {
      for (const Eigen::Vector3f& c : voxels.camera_centres) {
        const Eigen::Vector3d from = c.cast<double>(), along = (x - c).cast<double>();
        const int steps = static_cast<int>(2 * along.norm() / 1e-3);
        bool met = false;
        for (int s = 0; s <= steps && !met; ++s) {
          const Eigen::Vector3d point = from + (2.0 * s / steps) * along;
          for (const WhitenedGaussian3& w : whitened) met = met || (w.whitening * (point - w.mean)).squaredNorm() <= shell;
        }
        missed += !met, ++rays;
      }
    }
    return static_cast<double>(missed) / rays;
  };
  const double at_truth = refiner.silhouetteMiss(truth), at_moved = refiner.silhouetteMiss(moved);
  // A ray grazing a shell may be met between two of the march's points: the march misses at most
  // a few more.
  EXPECT_NEAR(at_truth, marched(truth), 0.01);
  EXPECT_NEAR(at_moved, marched(moved), 0.01);
  EXPECT_LE(at_truth, marched(truth));
  EXPECT_GT(at_moved, at_truth + 0.01);  // the moved limbs' rays (measured: 0.019–0.158 more, 200 runs)
  EXPECT_DOUBLE_EQ(refiner.score(moved), refiner.logLikelihood(moved) - at_moved);
}

// With the silhouettes, a limb's choice (its own blobs' terms, the rays the other blobs leave) is
// the one the whole score makes.
TEST(PoseRefiner, ALimbSearchWithTheSilhouettesChoosesWhatTheWholeScoreChooses) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  const auto randomPose = [&] { return randomJointPose(body, rng); };
  const Eigen::VectorXd truth = randomPose();
  Voxels voxels = testing::drawBodyVoxels(body, appearance, truth, 1000, 0.05, rng);
  voxels.camera_centres = studioCameras(truth);
  RefineOptions options;
  options.max_voxels = options.limb_voxels = 1000;
  options.silhouette_weight = 5;  // large enough that the rays decide some limbs
  const PoseRefiner refiner(body, appearance, voxels, options);
  std::vector<Eigen::VectorXd> candidates;
  for (int c = 0; c < 40; ++c) candidates.push_back(randomPose());
  const Eigen::VectorXd start = randomPose();
  const Eigen::VectorXd expected =
      limbsByBruteForce(body, appearance, start, candidates, [&](const Eigen::VectorXd& q) { return refiner.score(q); });
  ASSERT_NE(expected, start);
  EXPECT_EQ(refiner.searchLimbs(start, candidates), expected);
}

// The missed rays pull, and the voxels still have their say (a pulled step that does not gain
// gives way to the voxels' own): from an arm lowered or raised by 0.6 rad the refinement with
// the silhouettes' pulls finds it, and the score it reports is score() at the pose it returns.
TEST(PoseRefiner, WithTheSilhouettesPullingItStillFindsTheArm) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  Eigen::VectorXd truth = body.restPose();  // the arms out
  truth.head<4>() << 0.1, -0.2, 0.95, rng.uniform(-M_PI, M_PI);
  Voxels voxels = testing::drawBodyVoxels(body, appearance, truth, 20000, 0.05, rng);
  voxels.camera_centres = studioCameras(truth);
  const int elevate = body.poseIndex("l_upper_arm.elevate");
  Eigen::VectorXd start = truth;
  start[elevate] += rng.uniform() < 0.5 ? -0.6 : 0.6;
  RefineOptions options;
  options.max_voxels = 20000;
  options.rounds = 40;
  options.silhouette_weight = 2;
  options.silhouette_pull = 1;
  const PoseRefiner refiner(body, appearance, voxels, options);
  double reported = NAN;
  const Eigen::VectorXd refined = refiner.refine(start, &reported);
  EXPECT_DOUBLE_EQ(reported, refiner.score(refined));
  // Measured over 60 runs each, |refined − truth|: 0.012 rad on average (at most 0.063) with the
  // voxels alone, 0.024 (0.078) with the pulls: these voxels are Gaussian draws, and the rays
  // through their tails beyond 2σ, missed at the truth too, pull a little.
  EXPECT_NEAR(refined[elevate], truth[elevate], 0.12);
}

TEST(PoseRefiner, NeedsVoxels) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  EXPECT_THROW(PoseRefiner(body, appearance, Voxels{}, {}), Error);
}

}  // namespace
}  // namespace pirouette::tracking
