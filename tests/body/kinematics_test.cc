#include "body/kinematics.h"

#include <set>

#include <gtest/gtest.h>

#include "body/body_model.h"
#include "core/error.h"
#include "core/random.h"
#include "support/test_seed.h"

namespace pirouette::body {
namespace {

Eigen::VectorXd randomPose(const BodyModel& model, Rng& rng) {
  Eigen::VectorXd pose = model.restPose();
  pose.head<3>() = Eigen::Vector3d(rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(0.5, 1.2));
  pose[3] = rng.uniform(-M_PI, M_PI);
  pose[4] = rng.uniform(-0.5, 0.5);
  pose[5] = rng.uniform(-0.5, 0.5);
  for (std::size_t d = 0; d < model.dofs().size(); ++d) {
    pose[kRootDofs + d] = rng.uniform(model.dofs()[d].min, model.dofs()[d].max);
  }
  return pose;
}

std::vector<ModelPoint> allPoints(const BodyModel& model) {
  std::vector<ModelPoint> points;
  for (std::size_t s = 0; s < model.segments().size(); ++s) {
    points.push_back({static_cast<int>(s), false});
    points.push_back({static_cast<int>(s), true});
    points.push_back({static_cast<int>(s), false, Eigen::Vector3d(0.03, -0.05, 0.11)});  // off the bone, as a blob centre
  }
  return points;
}

TEST(BodyModel, BuiltinIsThePapersModel) {
  const BodyModel& model = BodyModel::builtin();
  EXPECT_EQ(model.segments().size(), 14u);
  EXPECT_EQ(model.poseSize(), 25);
  for (const Segment& segment : model.segments()) EXPECT_LE(segment.dofs.size(), 2u) << segment.name;
  std::set<std::string> names;
  for (int i = 0; i < model.poseSize(); ++i) names.insert(model.poseName(i));
  EXPECT_EQ(names.size(), 25u);
  EXPECT_EQ(model.poseIndex("root.yaw"), 3);
  EXPECT_EQ(model.poseIndex("l_shin.flex"), model.poseIndex("l_shin.twist") + 1);
  EXPECT_FALSE(model.blobs().empty());
}

// A blob line has its offset along the bone and sizes, and may add its offset across the bone
// and its weight (every line or none).
TEST(BodyModel, BlobLinesMayPlaceTheBlobOffTheBoneAndWeighIt) {
  const std::string header = "pirouette-body 1\nsegment pelvis - 0 0 0 0 0 0.1\nsegment leg pelvis 0 0 0 0 0 -0.4\n";
  const BodyModel plain = BodyModel::parse(header + "blob leg 0.5 0.1 0.05 0.04\n", "m.body");
  ASSERT_EQ(plain.blobs().size(), 1u);
  EXPECT_EQ(plain.blobs()[0].across, Eigen::Vector2d::Zero());
  EXPECT_EQ(plain.blobs()[0].weight, 0.0);  // not given: the appearance weighs it by its volume
  const BodyModel placed =
      BodyModel::parse(header + "blob pelvis 0 0.1 0.1 0.1 0 0 0.7\nblob leg 0.25 0.1 0.05 0.04 0.01 -0.02 0.3\n", "m.body");
  ASSERT_EQ(placed.blobs().size(), 2u);
  EXPECT_EQ(placed.blobs()[1].segment, 1);
  EXPECT_EQ(placed.blobs()[1].offset, 0.25);
  EXPECT_EQ(placed.blobs()[1].sigma, Eigen::Vector3d(0.1, 0.05, 0.04));
  EXPECT_EQ(placed.blobs()[1].across, Eigen::Vector2d(0.01, -0.02));
  EXPECT_EQ(placed.blobs()[1].weight, 0.3);
}

// The studio scales its subject's parts along with the bones and their girth with size()
// (io/studio.h), so a subject scaled by s everywhere is the default body scaled by s: its layout
// must be the file's with every length × s and every weight × s³.
TEST(BodyModel, TheLayoutFollowsTheSubjectsProportions) {
  const BodyModel& file = BodyModel::builtin();
  BodyModel scaled = file;
  constexpr double kScale = 1.2;
  for (std::size_t s = 0; s < file.segments().size(); ++s)
    scaled.setSegmentGeometry(static_cast<int>(s), file.segments()[s].joint_offset * kScale, file.segments()[s].bone * kScale);
  EXPECT_NEAR(scaled.size(), file.size() * kScale, 1e-12);
  ASSERT_EQ(scaled.blobs().size(), file.blobs().size());
  for (std::size_t j = 0; j < file.blobs().size(); ++j) {
    const BlobLayout &was = file.blobs()[j], &now = scaled.blobs()[j];
    EXPECT_EQ(now.offset, was.offset);  // a fraction of the bone already
    EXPECT_TRUE(now.sigma.isApprox(was.sigma * kScale, 1e-12)) << j;
    EXPECT_TRUE(now.across.isApprox(was.across * kScale, 1e-12)) << j;
    EXPECT_NEAR(now.weight, was.weight * kScale * kScale * kScale, 1e-12) << j;
  }
  // One longer shin: its blob grows along the bone; across, every blob follows the size.
  BodyModel long_shin = file;
  const int shin = file.findSegment("l_shin");
  long_shin.setSegmentGeometry(shin, file.segments()[shin].joint_offset, file.segments()[shin].bone * 1.5);
  const double girth = long_shin.size() / file.size();
  EXPECT_GT(girth, 1.0);
  for (std::size_t j = 0; j < file.blobs().size(); ++j) {
    const BlobLayout &was = file.blobs()[j], &now = long_shin.blobs()[j];
    const double along = was.segment == shin ? 1.5 : 1.0;
    EXPECT_NEAR(now.sigma.x(), was.sigma.x() * along, 1e-12) << j;
    EXPECT_TRUE(now.sigma.tail<2>().isApprox(was.sigma.tail<2>() * girth, 1e-12)) << j;
  }
  // Back to the file's proportions: the file's layout, nothing accumulated.
  long_shin.setSegmentGeometry(shin, file.segments()[shin].joint_offset, file.segments()[shin].bone);
  for (std::size_t j = 0; j < file.blobs().size(); ++j) {
    EXPECT_EQ(long_shin.blobs()[j].sigma, file.blobs()[j].sigma);
    EXPECT_EQ(long_shin.blobs()[j].weight, file.blobs()[j].weight);
  }
}

TEST(BodyModel, MalformedFilesGiveFileLineErrors) {
  const std::string header = "pirouette-body 1\nsegment pelvis - 0 0 0 0 0 0.1\nsegment leg pelvis 0 0 0 0 0 -0.4\n";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"pirouette-body 2\n", "m.body:1: pirouette-body version 2"},
      {"something else\n", "m.body:1: not a pirouette-body file"},
      {header + "dof leg a x 0 10\ndof leg b y 0 10\ndof leg c z 0 10\n", "m.body:6: joint 'leg' already has 2 DOFs"},
      {header + "segment arm chest 0 0 0 0 0 0\n", "m.body:4: parent 'chest' is not defined above"},
      {header + "dof leg a w 0 10\n", "m.body:4: axis must be x, y or z"},
      {header + "dof leg a x 10 0\n", "m.body:4: the lower bound is above the upper bound"},
      {header + "dof leg a x zero 10\n", "m.body:4: expected a number, found 'zero'"},
      {header + "dof pelvis a x 0 10\n", "m.body:4: the root's 6 DOFs are fixed"},
      {header + "blob leg 0.5 0.1 0 0.1\n", "m.body:4: blob sizes must be > 0"},
      {header + "segment leg pelvis 0 0 0\n", "m.body:4: 'segment' takes 8 fields, found 5"},
      {header + "blob leg 0.5 0.1 0.1 0.1 0.01 0.02\n", "m.body:4: 'blob' takes 5 or 8 fields, found 7"},
      {header + "blob leg 0.5 0.1 0.1 0.1 0.01 0.02 0\n", "m.body:4: a blob's weight must be > 0"},
      {header + "blob leg 0.5 0.1 0.1 0.1 0.01 0.02 1\nblob leg 0.2 0.1 0.1 0.1\n",
       "m.body:5: every blob line gives its offset across the bone and weight, or none does"},
  };
  for (const auto& [text, expected] : cases) {
    try {
      BodyModel::parse(text, "m.body");
      ADD_FAILURE() << "no error for: " << expected;
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).rfind(expected, 0), 0u) << e.what();
    }
  }
}

TEST(Kinematics, RestPoseChainsTheOffsets) {
  const BodyModel& model = BodyModel::builtin();
  const auto frames = forwardKinematics(model, Eigen::VectorXd::Zero(model.poseSize()));
  for (std::size_t s = 1; s < model.segments().size(); ++s) {
    const Segment& segment = model.segments()[s];
    EXPECT_TRUE(frames[s].joint.isApprox(frames[segment.parent].joint + segment.joint_offset)) << segment.name;
    EXPECT_TRUE(frames[s].end.isApprox(frames[s].joint + segment.bone)) << segment.name;
  }
}

TEST(Kinematics, RootYawTurnsTheBodyAboutZ) {
  const BodyModel& model = BodyModel::builtin();
  Eigen::VectorXd pose = Eigen::VectorXd::Zero(model.poseSize());
  pose[3] = M_PI / 2;
  const auto frames = forwardKinematics(model, pose);
  const int left_arm = model.findSegment("l_upper_arm");
  const Eigen::Vector3d rest_offset = model.segments()[left_arm].joint_offset + model.segments()[2].joint_offset +
                                      model.segments()[1].joint_offset;
  // A quarter turn left maps +X to +Y.
  EXPECT_TRUE(frames[left_arm].joint.isApprox(Eigen::Vector3d(-rest_offset.y(), rest_offset.x(), rest_offset.z()), 1e-12));
}

TEST(Kinematics, BonesKeepTheirLengths) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const BodyModel& model = BodyModel::builtin();
  for (int trial = 0; trial < 50; ++trial) {
    const auto frames = forwardKinematics(model, randomPose(model, rng));
    for (std::size_t s = 1; s < model.segments().size(); ++s) {
      const Segment& segment = model.segments()[s];
      EXPECT_NEAR((frames[s].joint - frames[segment.parent].joint).norm(), segment.joint_offset.norm(), 1e-12);
      EXPECT_NEAR((frames[s].end - frames[s].joint).norm(), segment.bone.norm(), 1e-12);
      EXPECT_TRUE((frames[s].rotation * frames[s].rotation.transpose()).isIdentity(1e-12));
    }
  }
}

TEST(Kinematics, AnalyticJacobianMatchesCentralDifferences) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const BodyModel& model = BodyModel::builtin();
  const auto points = allPoints(model);
  for (int trial = 0; trial < 20; ++trial) {
    const Eigen::VectorXd pose = randomPose(model, rng);
    const Eigen::MatrixXd analytic = pointJacobian(model, pose, points);
    Eigen::MatrixXd numeric(analytic.rows(), analytic.cols());
    const double h = 1e-6;
    for (int k = 0; k < model.poseSize(); ++k) {
      Eigen::VectorXd plus = pose, minus = pose;
      plus[k] += h;
      minus[k] -= h;
      const auto fp = forwardKinematics(model, plus), fm = forwardKinematics(model, minus);
      for (std::size_t i = 0; i < points.size(); ++i) {
        numeric.block<3, 1>(3 * i, k) = (pointPosition(fp, points[i]) - pointPosition(fm, points[i])) / (2 * h);
      }
    }
    // Central differences are accurate to O(h²)·|p'''| + rounding/h ≈ 1e-9 here.
    EXPECT_LT((analytic - numeric).cwiseAbs().maxCoeff(), 1e-7) << "trial " << trial;
  }
}

TEST(Kinematics, RejectsAPoseOfTheWrongSize) {
  EXPECT_THROW(forwardKinematics(BodyModel::builtin(), Eigen::VectorXd::Zero(24)), Error);
}

}  // namespace
}  // namespace pirouette::body
