#include "body/point_fit.h"

#include <gtest/gtest.h>

#include "body/kinematics.h"
#include "core/error.h"
#include "core/random.h"
#include "support/test_seed.h"

namespace pirouette::body {
namespace {

std::vector<ModelPoint> jointsEndsAndOffsets(const BodyModel& model) {
  std::vector<ModelPoint> points;
  for (std::size_t s = 0; s < model.segments().size(); ++s) {
    points.push_back({static_cast<int>(s), false});
    points.push_back({static_cast<int>(s), true});
    points.push_back({static_cast<int>(s), false, Eigen::Vector3d(0.04, 0.02, -0.03)});
  }
  return points;
}

std::vector<Eigen::Vector3d> positions(const BodyModel& model, const Eigen::VectorXd& pose, const std::vector<ModelPoint>& points) {
  const auto frames = forwardKinematics(model, pose);
  std::vector<Eigen::Vector3d> out;
  for (const ModelPoint& p : points) out.push_back(pointPosition(frames, p));
  return out;
}

TEST(PointFit, FindsThePoseThatPutTheTargetsThere) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const BodyModel& model = BodyModel::builtin();
  const auto points = jointsEndsAndOffsets(model);
  for (int trial = 0; trial < 10; ++trial) {
    Eigen::VectorXd truth = model.restPose();
    truth.head<3>() = Eigen::Vector3d(rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.7, 1.0));
    truth[3] = rng.uniform(-M_PI, M_PI);
    for (std::size_t d = 0; d < model.dofs().size(); ++d) {
      const Dof& dof = model.dofs()[d];
      truth[kRootDofs + d] = rng.uniform(0.7 * dof.min + 0.3 * dof.max, 0.3 * dof.min + 0.7 * dof.max);
    }
    Eigen::VectorXd start = truth;
    start.head<3>() += Eigen::Vector3d(0.1, -0.1, 0.1);
    for (int i = 3; i < start.size(); ++i) start[i] += rng.uniform(-0.2, 0.2);
    const PointFitter fitter(model, points);
    const Eigen::VectorXd fitted = fitter.solve(start, positions(model, truth, points), 100);
    const auto got = positions(model, fitted, points), want = positions(model, truth, points);
    for (std::size_t i = 0; i < points.size(); ++i) EXPECT_LT((got[i] - want[i]).norm(), 1e-4) << "trial " << trial << " point " << i;
  }
}

TEST(PointFit, WeightsSetHowMuchEachTargetCounts) {
  const BodyModel& model = BodyModel::builtin();
  // The pelvis joint twice, pulled toward two places: the root goes to their weighted mean.
  const std::vector<ModelPoint> points = {{0, false}, {0, false}};
  const std::vector<Eigen::Vector3d> targets = {{0.5, 0, 1}, {0.5, 1, 1}};
  const PointFitter fitter(model, points);
  const std::vector<Eigen::Matrix3d> equal = {Eigen::Matrix3d::Identity(), 3 * Eigen::Matrix3d::Identity()};
  const Eigen::VectorXd q = fitter.solve(model.restPose(), targets, 50, equal);
  EXPECT_NEAR(q[1], 9.0 / 10.0, 1e-6);  // weights enter squared: 1 and 9
  const std::vector<Eigen::Matrix3d> only_first = {Eigen::Matrix3d::Identity(), Eigen::Matrix3d::Zero()};
  EXPECT_NEAR(fitter.solve(model.restPose(), targets, 50, only_first)[1], 0.0, 1e-6);
  // An anisotropic weight counts per direction: the second target only along y.
  Eigen::Matrix3d along_y = Eigen::Matrix3d::Zero();
  along_y(1, 1) = 1;
  const Eigen::VectorXd mixed = fitter.solve(model.restPose(), {{0.5, 0, 1}, {2, 1, 3}}, 50,
                                             std::vector<Eigen::Matrix3d>{Eigen::Matrix3d::Identity(), along_y});
  EXPECT_NEAR(mixed[0], 0.5, 1e-6);
  EXPECT_NEAR(mixed[1], 0.5, 1e-6);
  EXPECT_NEAR(mixed[2], 1.0, 1e-6);
  EXPECT_THROW(fitter.solve(model.restPose(), {targets[0]}, 5), Error);
}

// Held entries keep the start's values, even outside their bounds; the others still fit the
// targets as well as they can.
TEST(PointFit, HeldEntriesStayWhereTheStartHasThem) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const BodyModel& model = BodyModel::builtin();
  const auto points = jointsEndsAndOffsets(model);
  const int spine = model.poseIndex("abdomen.flex");
  const std::vector<int> held = {4, 5, spine};  // root pitch and roll, the spine's flex
  Eigen::VectorXd start = model.restPose();
  start.head<3>() << 0.2, -0.3, 0.9;
  for (const int index : held) start[index] = rng.uniform(-0.25, 0.25);
  const PointFitter fitter(model, points);
  // Targets from a pose that differs only where the fit is free: reached exactly.
  Eigen::VectorXd reachable = start;
  reachable.head<3>() += Eigen::Vector3d(0.05, 0.05, -0.05);
  reachable[3] += 0.3;
  reachable[kRootDofs + 5] += 0.3;
  const Eigen::VectorXd fitted = fitter.solve(start, positions(model, reachable, points), 100, {}, held);
  for (const int index : held) EXPECT_EQ(fitted[index], start[index]) << "entry " << index;
  const auto got = positions(model, fitted, points), want = positions(model, reachable, points);
  for (std::size_t i = 0; i < points.size(); ++i) EXPECT_LT((got[i] - want[i]).norm(), 1e-4) << "point " << i;
  // Targets from a pose leaning otherwise: held, the lean stays; free, the same fit finds it.
  Eigen::VectorXd leaning = reachable;
  for (const int index : held) leaning[index] += 0.2;
  const auto targets = positions(model, leaning, points);
  const Eigen::VectorXd kept = fitter.solve(start, targets, 100, {}, held);
  const Eigen::VectorXd free = fitter.solve(start, targets, 100);
  for (const int index : held) {
    EXPECT_EQ(kept[index], start[index]) << "entry " << index;
    EXPECT_NEAR(free[index], leaning[index], 1e-3) << "entry " << index;
  }
  // A held entry outside its bounds (the spine bent back past its -30°) stays there too.
  Eigen::VectorXd bent = start;
  bent[spine] = -1.0;
  EXPECT_EQ(fitter.solve(bent, targets, 20, {}, held)[spine], -1.0);
  EXPECT_GE(fitter.solve(bent, targets, 20)[spine], model.lowerBounds()[spine]);
  EXPECT_THROW(fitter.solve(start, targets, 5, {}, std::vector<int>{-1}), Error);
  EXPECT_THROW(fitter.solve(start, targets, 5, {}, std::vector<int>{static_cast<int>(start.size())}), Error);
}

}  // namespace
}  // namespace pirouette::body
