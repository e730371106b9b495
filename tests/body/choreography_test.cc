#include "body/choreography.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numbers>
#include <random>
#include <regex>
#include <set>

#include <gtest/gtest.h>

#include "body/bvh.h"
#include "body/kinematics.h"
#include "body/retarget.h"
#include "core/embedded_assets.h"
#include "core/error.h"
#include "support/mutate.h"
#include "support/run_cli.h"
#include "support/test_seed.h"

namespace pirouette::body {
namespace {

constexpr double kDegree = std::numbers::pi / 180.0;
// The dancer faces −Y at yaw 0, its left along +X (assets/body/default.body).
const Eigen::Vector3d kForward(0, -1, 0), kBack(0, 1, 0), kLeft(1, 0, 0), kRight(-1, 0, 0), kUp(0, 0, 1),
    kDown(0, 0, -1);

const BodyModel& model() { return BodyModel::builtin(); }

using Kinematics = std::vector<SegmentFrame>;

Eigen::Vector3d pointAt(const Kinematics& frames, std::string_view name) {
  return pointPosition(frames, model().point(name));
}

std::vector<Kinematics> kinematicsOf(const Take& take) {
  std::vector<Kinematics> all;
  for (const Eigen::VectorXd& pose : take.poses) all.push_back(forwardKinematics(model(), pose));
  return all;
}

// The lowest of a foot's two points (ankle and toes); side is "l" or "r".
double footHeight(const Kinematics& frames, const std::string& side) {
  return std::min(pointAt(frames, side + "_foot").z(), pointAt(frames, side + "_foot.end").z());
}

double lowestFoot(const Kinematics& frames) { return std::min(footHeight(frames, "l"), footHeight(frames, "r")); }

Eigen::Vector3d facing(const Eigen::VectorXd& pose) { return rootRotation(pose[3], 0, 0) * kForward; }

Take phraseTake(std::string_view name, std::uint64_t seed) {
  TakeOptions options;
  options.seed = seed;
  return makeTake(name, options);
}

Take trainingTake(std::uint64_t seed, double seconds, double fps = 30.0) {
  TakeOptions options;
  options.seed = seed;
  options.fps = fps;
  options.training_seconds = seconds;
  return makeTake("training", options);
}

// --- the phrase files -----------------------------------------------------------------------

TEST(ChoreoPhrases, EveryPhraseFileIsBuiltInAndParses) {
  std::set<std::string> files;
  for (const auto& entry : std::filesystem::directory_iterator(std::filesystem::path(PIROUETTE_SOURCE_DIR) / "assets" / "choreography")) {
    if (entry.path().extension() == ".phrase") files.insert(entry.path().stem().string());
  }
  std::set<std::string> builtin = {builtinTestPhrase().name};
  for (const Phrase& phrase : builtinPhrases()) {
    builtin.insert(phrase.name);
    EXPECT_FALSE(phrase.about.empty()) << phrase.name;
    EXPECT_GE(phrase.seconds(), 3.0) << phrase.name;
    EXPECT_LE(phrase.seconds(), 20.0) << phrase.name;
  }
  EXPECT_EQ(builtin, files) << "assets/choreography, the CMake asset list and kTrainingPhrases must agree";
  EXPECT_EQ(builtinPhrases().size(), 10u);
  EXPECT_GE(builtinTestPhrase().seconds(), 20.0);
  EXPECT_LE(builtinTestPhrase().seconds(), 30.0);
}

// The sign table of choreography.h, by forward kinematics from the rest pose (T-pose, facing −Y):
// setting the entry moves the point in the given direction by more than 3 cm.
TEST(ChoreoConventions, EverySignInTheHeaderHoldsInForwardKinematics) {
  struct Row {
    const char* entry;
    double degrees;
    const char* point;
    Eigen::Vector3d direction;
  };
  const std::vector<Row> rows = {
      {"abdomen.flex", 30, "head.end", kForward},          {"root.pitch", 20, "head.end", kForward},
      {"root.roll", 20, "head.end", kLeft},                {"l_upper_arm.elevate", 90, "l_forearm.end", kDown},
      {"l_upper_arm.elevate", -90, "l_forearm.end", kUp},  {"r_upper_arm.elevate", -90, "r_forearm.end", kDown},
      {"r_upper_arm.elevate", 90, "r_forearm.end", kUp},   {"l_upper_arm.swing", -45, "l_forearm.end", kForward},
      {"l_upper_arm.swing", 45, "l_forearm.end", kBack},   {"r_upper_arm.swing", 45, "r_forearm.end", kForward},
      {"r_upper_arm.swing", -45, "r_forearm.end", kBack},  {"l_forearm.flex", -90, "l_forearm.end", kForward},
      {"r_forearm.flex", 90, "r_forearm.end", kForward},   {"l_thigh.flex", -45, "l_shin", kForward},
      {"l_thigh.flex", 30, "l_shin", kBack},               {"r_thigh.flex", -45, "r_shin", kForward},
      {"r_thigh.flex", 30, "r_shin", kBack},               {"l_thigh.abduct", -30, "l_shin", kLeft},
      {"r_thigh.abduct", 30, "r_shin", kRight},            {"l_shin.flex", 60, "l_foot", kBack},
      {"r_shin.flex", 60, "r_foot", kBack},                {"l_shin.twist", 30, "l_foot.end", kLeft},
      {"r_shin.twist", -30, "r_foot.end", kRight},         {"l_foot.flex", 30, "l_foot.end", kDown},
      {"l_foot.flex", -30, "l_foot.end", kUp},             {"r_foot.flex", 30, "r_foot.end", kDown},
      {"r_foot.flex", -30, "r_foot.end", kUp},
  };
  const Kinematics rest = forwardKinematics(model(), Eigen::VectorXd::Zero(model().poseSize()));
  for (const Row& row : rows) {
    Eigen::VectorXd pose = Eigen::VectorXd::Zero(model().poseSize());
    pose[model().poseIndex(row.entry)] = row.degrees * kDegree;
    const Eigen::Vector3d moved = pointAt(forwardKinematics(model(), pose), row.point) - pointAt(rest, row.point);
    EXPECT_GT(moved.dot(row.direction), 0.03) << row.entry << " " << row.degrees << ": " << row.point << " moved by "
                                              << moved.transpose();
  }
}

TEST(ChoreoConventions, MirrorPoseIsTheBodyReflectedWithLeftAndRightSwapped) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const auto& segments = model().segments();
  for (int trial = 0; trial < 20; ++trial) {
    Eigen::VectorXd pose = model().restPose();
    pose.head<6>() << rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0.8, 1), rng.uniform(-3, 3),
        rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5);
    for (std::size_t d = 0; d < model().dofs().size(); ++d) {
      pose[kRootDofs + d] = rng.uniform(model().dofs()[d].min, model().dofs()[d].max);
    }
    const Kinematics original = forwardKinematics(model(), pose);
    const Kinematics mirrored = forwardKinematics(model(), mirrorPose(model(), pose));
    const Eigen::Vector3d reflect(-1, 1, 1);
    for (std::size_t s = 0; s < segments.size(); ++s) {
      std::string partner = segments[s].name;
      if (partner[1] == '_') partner[0] = partner[0] == 'l' ? 'r' : 'l';
      const int p = model().findSegment(partner);
      EXPECT_LT((mirrored[p].joint - reflect.cwiseProduct(original[s].joint)).norm(), 1e-12) << segments[s].name;
      EXPECT_LT((mirrored[p].end - reflect.cwiseProduct(original[s].end)).norm(), 1e-12) << segments[s].name;
    }
    EXPECT_LT((mirrorPose(model(), mirrorPose(model(), pose)) - pose).norm(), 1e-15);
  }
}

// --- what the phrases do, by forward kinematics, at a fresh variation each run -----------------

TEST(ChoreoTake, PlieLowersThePelvisWithTheKneesBentForwardAndBothFeetOnTheFloor) {
  PIROUETTE_FRESH_SEED(seed);
  const Take take = phraseTake("plie", seed);
  const auto frames = kinematicsOf(take);
  std::size_t deepest = 0;
  for (std::size_t f = 0; f < frames.size(); ++f) {
    EXPECT_NEAR(lowestFoot(frames[f]), 0.0, 1e-9) << "frame " << f;  // a plié never leaves the floor
    if (pointAt(frames[f], "pelvis").z() < pointAt(frames[deepest], "pelvis").z()) deepest = f;
  }
  const Kinematics& low = frames[deepest];
  // The grand plié goes ~0.38 m down as written, and the smallest amplitude takes 0.8 of it.
  EXPECT_GT(pointAt(frames.front(), "pelvis").z() - pointAt(low, "pelvis").z(), 0.2);
  const Eigen::Vector3d forward = facing(take.poses[deepest]);
  for (const std::string side : {"l", "r"}) {
    EXPECT_GT(take.poses[deepest][model().poseIndex(side + "_shin.flex")], 80 * kDegree) << side;
    EXPECT_GT((pointAt(low, side + "_shin") - pointAt(low, side + "_foot")).dot(forward), 0.15) << side << ": knee over the toes";
    EXPECT_LT(footHeight(low, side), 1e-9) << side;
  }
}

TEST(ChoreoTake, PortDeBrasRaisesBothHandsAboveTheHead) {
  PIROUETTE_FRESH_SEED(seed);
  double best = -INFINITY;
  for (const Kinematics& frames : kinematicsOf(phraseTake("port_de_bras", seed))) {
    const double head = pointAt(frames, "head.end").z();
    best = std::max(best, std::min(pointAt(frames, "l_forearm.end").z(), pointAt(frames, "r_forearm.end").z()) - head);
  }
  EXPECT_GT(best, 0.15);
}

TEST(ChoreoTake, PirouetteTurnsOnceOnOneLegWithTheOtherInRetire) {
  PIROUETTE_FRESH_SEED(seed);
  const Take take = phraseTake("pirouette", seed);
  const double start_yaw = take.poses.front()[3];
  EXPECT_NEAR(std::abs(take.poses.back()[3] - start_yaw), 2 * std::numbers::pi, 1e-9);
  const auto frames = kinematicsOf(take);
  int mid_turn = 0;
  for (std::size_t f = 0; f < frames.size(); ++f) {
    const double turned = std::abs(take.poses[f][3] - start_yaw);
    if (turned < std::numbers::pi / 2 || turned > 1.5 * std::numbers::pi) continue;
    ++mid_turn;
    const double left = footHeight(frames[f], "l"), right = footHeight(frames[f], "r");
    const std::string standing = left < right ? "l" : "r";
    EXPECT_LT(std::min(left, right), 1e-9) << "frame " << f;
    EXPECT_GT(std::max(left, right), 0.2) << "frame " << f << ": the other foot drawn up in retiré";
    EXPECT_GT(pointAt(frames[f], standing + "_foot").z(), 0.1) << "frame " << f << ": on demi-pointe";
  }
  EXPECT_GT(mid_turn, 5);
}

TEST(ChoreoTake, JumpLiftsBothFeetOffTheFloorAndLands) {
  PIROUETTE_FRESH_SEED(seed);
  const auto frames = kinematicsOf(phraseTake("jump", seed));
  double highest = 0.0;
  for (const Kinematics& f : frames) highest = std::max(highest, lowestFoot(f));
  EXPECT_GT(highest, 0.15);
  EXPECT_NEAR(lowestFoot(frames.front()), 0.0, 1e-9);
  EXPECT_NEAR(lowestFoot(frames.back()), 0.0, 1e-9);
}

TEST(ChoreoTake, WalkTravelsForwardOnAlternateFeet) {
  PIROUETTE_FRESH_SEED(seed);
  const Take take = phraseTake("walk", seed);
  const Eigen::Vector3d forward = facing(take.poses.front());
  EXPECT_GT((take.poses.back().head<3>() - take.poses.front().head<3>()).dot(forward), 1.5);
  const auto frames = kinematicsOf(take);
  int leading = 0, changes = 0;  // +1: the left foot in front
  for (const Kinematics& f : frames) {
    const double ahead = (pointAt(f, "l_foot") - pointAt(f, "r_foot")).dot(forward);
    if (std::abs(ahead) < 0.25) continue;
    const int now = ahead > 0 ? 1 : -1;
    changes += leading != 0 && now != leading;
    leading = now;
  }
  EXPECT_GE(changes, 3);  // four steps
}

// --- the generator --------------------------------------------------------------------------

TEST(ChoreoTake, TrainingDancesEveryPhraseVariedForTheDurationAsked) {
  PIROUETTE_FRESH_SEED(seed);
  const Take take = trainingTake(seed, kDefaultTrainingSeconds);
  EXPECT_EQ(take.poses.size(), 7200u);
  std::set<std::string> danced;
  std::set<bool> sides;
  for (const PhraseInTake& phrase : take.phrases) {
    danced.insert(phrase.name);
    sides.insert(phrase.mirrored);
    EXPECT_GE(phrase.tempo, 0.8);
    EXPECT_LE(phrase.tempo, 1.25);
    EXPECT_GE(phrase.amplitude, 0.8);
    EXPECT_LE(phrase.amplitude, 1.1);
    EXPECT_LT(phrase.start, take.seconds());
  }
  EXPECT_EQ(danced.size(), builtinPhrases().size());
  EXPECT_EQ(danced.count("test"), 0u);
  EXPECT_EQ(sides.size(), 2u);
}

TEST(ChoreoTake, PosesStayInBoundsOnTheFloorInsideTheAreaWithoutJumps) {
  PIROUETTE_FRESH_SEED(seed);
  const Take take = trainingTake(seed, kDefaultTrainingSeconds);
  const Eigen::VectorXd lower = model().lowerBounds(), upper = model().upperBounds();
  int airborne = 0;
  for (std::size_t f = 0; f < take.poses.size(); ++f) {
    const Eigen::VectorXd& pose = take.poses[f];
    ASSERT_TRUE(((pose - lower).array() >= -1e-12).all() && ((upper - pose).array() >= -1e-12).all()) << "frame " << f;
    EXPECT_LE(pose.head<2>().cwiseAbs().maxCoeff(), 1.5 + 1e-9) << "frame " << f << ": outside the 3 m × 3 m area";
    const Kinematics frames = forwardKinematics(model(), pose);
    for (const SegmentFrame& segment : frames) EXPECT_GE(std::min(segment.joint.z(), segment.end.z()), -1e-9) << "frame " << f;
    airborne += lowestFoot(frames) > 1e-3;
    if (f == 0) continue;
    // At 30 fps at most 900°/s for a joint or the yaw, and 3 m/s for the root; the fastest
    // motions (the pirouette's spin and its snap into retiré at the quickest tempo) reach ~700°/s.
    const Eigen::VectorXd step = (pose - take.poses[f - 1]).cwiseAbs();
    EXPECT_LT(step.tail(model().poseSize() - kRootDofs).maxCoeff(), 30 * kDegree) << "frame " << f;
    EXPECT_LT(step[3], 30 * kDegree) << "frame " << f;
    EXPECT_LT(step.head<3>().maxCoeff(), 0.1) << "frame " << f;
  }
  // Only the jumps leave the floor: a few seconds of the four minutes.
  EXPECT_GT(airborne, 0);
  EXPECT_LT(airborne, take.poses.size() / 20);
}

// A C¹ curve's second differences shrink with the square of the frame time; a corner in the
// velocity (a C⁰ join) only linearly. Sampled 4× finer, the largest second difference of the
// joint angles and yaw must fall well beyond 4× (linear interpolation gives ~4.6×). At 120 and
// 480 fps it falls 14.8–15.5× (120 seeds); at 30 and 120 fps it was ~13×, but one seed in ~200
// gave 5×: a stretch of the spline shorter than a 30 fps frame looks like a corner from there.
TEST(ChoreoTake, JointAnglesAreContinuouslyDifferentiable) {
  PIROUETTE_FRESH_SEED(seed);
  auto largestSecondDifference = [](const Take& take) {
    double largest = 0.0;
    for (std::size_t f = 2; f < take.poses.size(); ++f) {
      const Eigen::VectorXd second = take.poses[f] - 2 * take.poses[f - 1] + take.poses[f - 2];
      largest = std::max({largest, std::abs(second[3]), second.tail(model().poseSize() - kRootDofs).cwiseAbs().maxCoeff()});
    }
    return largest;
  };
  const double coarse = largestSecondDifference(trainingTake(seed, 60, 120));
  const double fine = largestSecondDifference(trainingTake(seed, 60, 480));
  EXPECT_GT(coarse / fine, 8.0) << "coarse " << coarse << ", fine " << fine;
}

TEST(ChoreoTake, TheSeedDecidesTheTakeAndTheTestTakeIgnoresIt) {
  PIROUETTE_FRESH_SEED(seed);
  const Take once = trainingTake(seed, 60), again = trainingTake(seed, 60), other = trainingTake(seed + 1, 60);
  ASSERT_EQ(once.poses.size(), again.poses.size());
  for (std::size_t f = 0; f < once.poses.size(); ++f) ASSERT_EQ(once.poses[f], again.poses[f]) << "frame " << f;
  double difference = 0.0;
  for (std::size_t f = 0; f < once.poses.size(); ++f) difference = std::max(difference, (once.poses[f] - other.poses[f]).cwiseAbs().maxCoeff());
  EXPECT_GT(difference, 0.1);
  EXPECT_NE(phraseTake("plie", seed).poses, phraseTake("plie", seed + 1).poses);
  EXPECT_EQ(phraseTake("test", seed).poses, phraseTake("test", seed + 1).poses);
}

TEST(ChoreoTake, UnknownNamesSayWhatTheTakesAre) {
  try {
    phraseTake("tango", 1);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("no take 'tango'"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("training"), std::string::npos) << e.what();
  }
}

TEST(ChoreoTake, BvhRoundTripsThroughRetargetingBelowAMillimetre) {
  const Take take = phraseTake("test", 1);
  const auto path = std::filesystem::temp_directory_path() / ("pirouette_choreo_" + std::to_string(::getpid()) + ".bvh");
  writeBvh(modelToBvh(model(), take.poses, take.fps), path);
  const BvhMotion bvh = readBvh(path);
  std::filesystem::remove(path);
  const Retargeted result = retarget(bvh, model());
  EXPECT_EQ(result.convention, "pirouette");
  ASSERT_EQ(result.poses.size(), take.poses.size());
  double worst_truth = 0.0, worst_fit = 0.0;
  for (std::size_t f = 0; f < take.poses.size(); ++f) {
    const Kinematics frames = forwardKinematics(model(), take.poses[f]);
    for (std::size_t i = 0; i < result.points.size(); ++i) {
      worst_truth = std::max(worst_truth, (result.truth[f][i] - pointPosition(frames, result.points[i])).norm());
      worst_fit = std::max(worst_fit, result.residuals[f][i]);
    }
  }
  EXPECT_LT(worst_truth, 1e-4);  // 6 decimals of cm in the file
  EXPECT_LT(worst_fit, 1e-3);
}

// --- malformed phrase files -----------------------------------------------------------------

TEST(ChoreoPhraseParse, MalformedFilesGiveFileLineErrors) {
  const std::string head = "pirouette-phrase 1\nabout A phrase\n";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"", "p.phrase:1: not a pirouette-phrase file"},
      {"pirouette-phrase 2\n", "p.phrase:1: pirouette-phrase version 2"},
      {"pirouette-phrase 1\nkey 0\nkey 1\n", "p.phrase:3: no 'about' line"},
      {head + "about Again\n", "p.phrase:3: 'about' given twice"},
      {head + "key 0\n", "p.phrase:3: a phrase needs at least two keys"},
      {head + "key 0.5\n", "p.phrase:3: the first key must be at time 0"},
      {head + "key\n", "p.phrase:3: 'key' needs a time"},
      {head + "key 0\nkey 1\nkey 1.01\n", "p.phrase:5: a key must come at least 0.05 s after the one before"},
      {head + "key 0\nkey 1e9\n", "p.phrase:4: a phrase lasts at most 600 s"},
      {head + "key 0\nkey 1 l_thigh.flex\n", "p.phrase:4: values come in NAME VALUE pairs"},
      {head + "key 0\nkey 1 l_thigh.bend 10\n", "p.phrase:4: unknown entry 'l_thigh.bend'"},
      {head + "key 0\nkey 1 root.x 1\n", "p.phrase:4: unknown entry 'root.x'"},
      {head + "key 0\nkey 1 l_shin.flex 170\n", "p.phrase:4: l_shin.flex 170 is outside [0, 155]"},
      {head + "key 0\nkey 1 lift -0.1\n", "p.phrase:4: lift -0.1 is outside [0, 1]"},
      {head + "key 0\nkey 1 lift high\n", "p.phrase:4: expected a number, found 'high'"},
      {head + "key 0\nkey 1 lift nan\n", "p.phrase:4: expected a number, found 'nan'"},
      {head + "key 0\nkey 1 turn 10\n  turn 20\n", "p.phrase:5: 'turn' given twice"},
      {head + "key 0 travel.forward 1\nkey 1\n", "p.phrase:3: the first key cannot set 'travel.forward'"},
      {head + "key 0\nstance l_shin.twist 10\n", "p.phrase:4: 'stance' must come before the first key"},
      {head + "stance lift 0.1\n", "p.phrase:3: a stance cannot set 'lift'"},
      {head + "stance l_shin.twist 10\nstance r_shin.twist -10\n", "p.phrase:4: 'stance' given twice"},
      {head + "l_thigh.flex 10\n", "p.phrase:3: expected about, stance or key, found 'l_thigh.flex'"},
  };
  for (const auto& [text, expected] : cases) {
    try {
      parsePhrase(text, "p.phrase", model());
      ADD_FAILURE() << "no error for: " << expected;
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).rfind(expected, 0), 0u) << e.what();
    }
  }
}

// Every mutant of every built-in phrase either parses — and then makes a take of finite poses
// inside the bounds — or throws pirouette::Error: nothing else, no crash, no hang.
TEST(ChoreoPhraseFuzz, MutatedPhrasesNeverCrash) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  Rng variation(seed);
  std::vector<std::string> corpus = {std::string(embeddedAsset("choreography/test.phrase"))};
  for (const Phrase& phrase : builtinPhrases()) corpus.emplace_back(embeddedAsset("choreography/" + phrase.name + ".phrase"));
  const std::vector<std::string> tokens = {"key ", "stance ", "about ", "turn ", "lift ", "travel.forward ", "travel.left ",
                                           "root.pitch ", "l_thigh.flex ", "r_forearm.twist ", "nan", "1e308", "-0",
                                           "599", "0.05", "\n", "#", " ", "\r\n"};
  const Eigen::VectorXd lower = model().lowerBounds(), upper = model().upperBounds();
  int parsed = 0, rejected = 0;
  for (int i = 0; i < 2000; ++i) {
    const std::string text = testing::mutate(corpus[rng() % corpus.size()], tokens, rng);
    try {
      const Phrase phrase = parsePhrase(text, "mutant.phrase", model());
      const Take take = generateTake(model(), std::span(&phrase, 1), 5.0, variation);
      for (const Eigen::VectorXd& pose : take.poses) {
        ASSERT_TRUE(pose.allFinite());
        ASSERT_TRUE(((pose - lower).array() >= -1e-12).all() && ((upper - pose).array() >= -1e-12).all());
      }
      ++parsed;
    } catch (const Error&) {
      ++rejected;
    }
  }
  EXPECT_GT(rejected, 0);
  EXPECT_GT(parsed, 0);
  RecordProperty("parsed", parsed);
}

// --- the command line -----------------------------------------------------------------------

TEST(ChoreoCli, ListsEveryTakeWithItsDuration) {
  const auto result = testing::runCli("choreo --list");
  ASSERT_EQ(result.exit_code, 0) << result.err;
  EXPECT_EQ(std::count(result.out.begin(), result.out.end(), '\n'), static_cast<long>(builtinPhrases().size() + 2));
  EXPECT_TRUE(std::regex_search(result.out, std::regex("\ntraining +240\\.0 s ")));
  EXPECT_TRUE(std::regex_search(result.out, std::regex("\ntest +2[0-9]\\.[0-9] s ")));
}

TEST(ChoreoCli, WritesTheTakeAndSaysWhatItWrote) {
  const auto path = std::filesystem::temp_directory_path() / ("pirouette_choreo_cli_" + std::to_string(::getpid()) + ".bvh");
  const auto result = testing::runCli("--seed 7 choreo training --duration 12 --fps 25 -o " + path.string());
  ASSERT_EQ(result.exit_code, 0) << result.err;
  EXPECT_TRUE(std::regex_search(result.out, std::regex("^take=training frames=300 seconds=12\\.00 phrases=[0-9]+ time_s=")))
      << result.out;
  const BvhMotion bvh = readBvh(path);
  std::filesystem::remove(path);
  EXPECT_EQ(bvh.frameCount(), 300);
  EXPECT_NEAR(bvh.frame_time, 1.0 / 25, 1e-6);
}

TEST(ChoreoCli, BadRequestsFailClearly) {
  const auto unknown = testing::runCli("choreo tango -o x.bvh");
  EXPECT_EQ(unknown.exit_code, 1);
  EXPECT_NE(unknown.err.find("no take 'tango'"), std::string::npos) << unknown.err;
  for (const char* args : {"choreo", "choreo plie", "choreo plie --duration 10 -o x.bvh", "choreo --list plie"}) {
    const auto usage = testing::runCli(args);
    EXPECT_EQ(usage.exit_code, 2) << "pirouette " << args << "\n" << usage.err;
  }
}

}  // namespace
}  // namespace pirouette::body
