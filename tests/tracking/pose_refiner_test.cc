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
  // The maximum found, not a point short of it: the truth's likelihood or better, to 0.005
  // nats per voxel (about 1 run in 30 ends ~0.002 below, in a shallow neighbouring optimum;
  // the start is 0.45 below).
  EXPECT_GT(refiner.logLikelihood(refined), refiner.logLikelihood(truth) - 5e-3);
  EXPECT_LT((refined.head<3>() - truth.head<3>()).norm(), 0.01) << refined.head<4>().transpose();
  EXPECT_NEAR(std::remainder(refined[3] - truth[3], 2 * M_PI), 0.0, 0.06);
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

TEST(PoseRefiner, NeedsVoxels) {
  const body::BodyModel& body = body::BodyModel::builtin();
  const vision::AppearanceModel appearance = vision::AppearanceModel::fromLayout(body);
  EXPECT_THROW(PoseRefiner(body, appearance, Voxels{}, {}), Error);
}

}  // namespace
}  // namespace pirouette::tracking
