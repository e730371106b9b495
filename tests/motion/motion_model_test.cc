#include "motion/motion_model.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <set>

#include <gtest/gtest.h>

#include "body/body_model.h"
#include "body/choreography.h"
#include "body/skeleton_map.h"
#include "core/embedded_assets.h"
#include "core/error.h"
#include "core/random.h"
#include "core/text_lines.h"
#include "motion/features.h"
#include "motion/synthesis.h"
#include "support/mutate.h"
#include "support/test_seed.h"

namespace pirouette::motion {
namespace {

// Poses drifting through two alternating "motions" (slow swing / fast swing of every joint),
// so the clusters and the label sequence have structure to find.
std::vector<Eigen::VectorXd> syntheticTake(const body::BodyModel& model, Rng& rng, int frames) {
  std::vector<Eigen::VectorXd> poses;
  Eigen::VectorXd pose = model.restPose();
  for (int t = 0; t < frames; ++t) {
    const bool fast = (t / 40) % 2 == 1;
    for (std::size_t d = 0; d < model.dofs().size(); ++d) {
      const auto& dof = model.dofs()[d];
      const double centre = 0.5 * (dof.min + dof.max), half = 0.25 * (dof.max - dof.min);
      pose[body::kRootDofs + d] = centre + half * std::sin((fast ? 0.3 : 0.05) * t + d) + 0.01 * rng.normal();
    }
    poses.push_back(pose);
  }
  return poses;
}

MotionModel learnSynthetic() {
  const body::BodyModel& body = body::BodyModel::builtin();
  Rng rng(4);
  std::vector<Eigen::MatrixXd> takes;
  for (int i = 0; i < 3; ++i) takes.push_back(featuresFromPoses(body, syntheticTake(body, rng, 600)));
  LearnOptions options;
  options.max_clusters = 12;
  options.pca_dims = 6;
  return learnMotionModel(body, takes, options);
}

TEST(Features, AreAnglesAndTheirChangePerFrame) {
  const body::BodyModel& body = body::BodyModel::builtin();
  Eigen::VectorXd a = body.restPose(), b = body.restPose();
  a[body::kRootDofs] = 0.1;
  b[body::kRootDofs] = 0.25;
  b[0] = 5.0;  // root position is not a feature
  const Eigen::MatrixXd f = featuresFromPoses(body, {a, b});
  ASSERT_EQ(f.rows(), 1);
  ASSERT_EQ(f.cols(), 38);
  EXPECT_DOUBLE_EQ(f(0, 0), 0.25);
  EXPECT_DOUBLE_EQ(f(0, 19), 0.15);
  EXPECT_DOUBLE_EQ(anglesOf(f.row(0).transpose())[0], 0.25);
}

TEST(MotionModel, LearnsClustersWithSquareRootsAndAConsistentAutomaton) {
  const MotionModel model = learnSynthetic();
  EXPECT_GE(model.clusters.size(), 2u);
  for (const Cluster& c : model.clusters) {
    EXPECT_TRUE((c.sqrt_cov * c.sqrt_cov).isApprox(c.cov, 1e-8));
    EXPECT_GE(c.stay, 0.0);
    EXPECT_LT(c.stay, 1.0);
  }
  EXPECT_EQ(model.vlmm.alphabetSize(), static_cast<int>(model.clusters.size()));
  EXPECT_EQ(model.markov.maxMemory(), 1);
}

TEST(MotionModel, FileRoundTripKeepsEverything) {
  const MotionModel model = learnSynthetic();
  const auto path = std::filesystem::temp_directory_path() / ("pirouette_model_" + std::to_string(::getpid()) + ".motion");
  saveMotionModel(model, path);
  const MotionModel again = loadMotionModel(path);
  std::filesystem::remove(path);
  ASSERT_EQ(again.clusters.size(), model.clusters.size());
  for (std::size_t k = 0; k < model.clusters.size(); ++k) {
    EXPECT_TRUE(again.clusters[k].mean.isApprox(model.clusters[k].mean, 1e-8));
    EXPECT_TRUE(again.clusters[k].cov.isApprox(model.clusters[k].cov, 1e-8));
    EXPECT_NEAR(again.clusters[k].stay, model.clusters[k].stay, 1e-9);
  }
  EXPECT_EQ(again.vlmm.contexts(), model.vlmm.contexts());
  EXPECT_EQ(again.vlmm.tau(), model.vlmm.tau());
  EXPECT_EQ(again.dof_names, model.dof_names);
}

TEST(MotionModel, MalformedFilesGiveFileLineErrors) {
  const MotionModel model = learnSynthetic();
  const auto path = std::filesystem::temp_directory_path() / ("pirouette_bad_" + std::to_string(::getpid()) + ".motion");
  saveMotionModel(model, path);
  const std::string good = readTextFile(path);
  std::filesystem::remove(path);
  auto expectError = [](const std::string& text, const std::string& part) {
    try {
      parseMotionModel(text, "m.motion");
      ADD_FAILURE() << "no error, expected: " << part;
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).rfind("m.motion:", 0), 0u) << e.what();
      EXPECT_NE(std::string(e.what()).find(part), std::string::npos) << e.what();
    }
  };
  expectError("pirouette-motion 7\n", "version 7");
  expectError(good.substr(0, good.size() / 2), "");
  const auto mean = good.find("\nmean ");
  std::string bad_number = good;
  bad_number[mean + 6] = 'x';
  expectError(bad_number, "expected a number");
  const auto tau = good.find("\ntau ");
  const std::string bad_state = good.substr(0, tau + 5) + "999999" + good.substr(tau + 6);
  expectError(bad_state, "whole number");
  expectError(good + "extra 1\n", "unexpected lines");
}

TEST(TextParsersFuzz, MutatedModelsMapsAndMotionFilesNeverCrash) {
  // Every mutant parses or throws pirouette::Error: nothing else, no crash (also run under
  // the asan preset).
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  const auto path = std::filesystem::temp_directory_path() / ("pirouette_fuzz_" + std::to_string(::getpid()) + ".motion");
  saveMotionModel(learnSynthetic(), path);
  const std::string motion = readTextFile(path);
  std::filesystem::remove(path);
  const std::string body = std::string(embeddedAsset("body/default.body"));
  const std::string skeleton = std::string(embeddedAsset("skeletons/cmu-daz.skeleton"));
  const std::vector<std::string> tokens = {"\n", " ", "#", "-", "nan", "1e400", "-1", "0", "999999999", "segment",
                                           "dof", "point", "cluster", "state", "gamma", "tau", "mean", "cov"};
  int rejected = 0;
  for (int i = 0; i < 1500; ++i) {
    try {
      switch (i % 3) {
        case 0: body::BodyModel::parse(testing::mutate(body, tokens, rng), "mutant.body"); break;
        case 1: body::SkeletonMap::parse(testing::mutate(skeleton, tokens, rng), "mutant.skeleton"); break;
        case 2: parseMotionModel(testing::mutate(motion, tokens, rng), "mutant.motion"); break;
      }
    } catch (const Error&) {
      ++rejected;
    }
  }
  EXPECT_GT(rejected, 0);
}

TEST(Synthesis, TraversesClustersWithinTheBoundsDeterministically) {
  const MotionModel model = learnSynthetic();
  const body::BodyModel& body = body::BodyModel::builtin();
  SynthesisOptions options;
  options.frames = 2000;
  options.seed = 5;
  const Synthesized a = synthesize(model, body, options), b = synthesize(model, body, options);
  ASSERT_EQ(a.features.size(), 2000u);
  EXPECT_EQ(a.clusters, b.clusters);
  const Eigen::VectorXd lower = body.lowerBounds().tail(19), upper = body.upperBounds().tail(19);
  for (const Eigen::VectorXd& x : a.features) {
    ASSERT_TRUE(x.allFinite());
    EXPECT_TRUE((x.head(19).array() >= lower.array()).all() && (x.head(19).array() <= upper.array()).all());
  }
  std::set<int> visited(a.clusters.begin(), a.clusters.end());
  EXPECT_GE(visited.size(), 2u);
  // The generated poses stand on the floor at rest height and keep the angles.
  const auto poses = posesFromFeatures(body, a.features);
  EXPECT_GT(poses[0][2], 0.8);
  EXPECT_TRUE(poses[7].tail(19).isApprox(a.features[7].head(19)));
}

// The generating process: a walk leaves cluster k with probability 1 − stay_k per frame, so its
// runs there last 1/(1 − stay_k) frames on average (geometric), whatever the densities say.
TEST(Synthesis, RunLengthsFollowTheStayProbabilities) {
  const MotionModel model = learnSynthetic();
  SynthesisOptions options;
  options.frames = 20000;
  options.seed = 11;
  const Synthesized walk = synthesize(model, body::BodyModel::builtin(), options);
  std::map<int, std::pair<double, int>> runs;  // cluster → (frames, runs)
  for (std::size_t t = 0; t < walk.clusters.size();) {
    std::size_t end = t;
    while (end < walk.clusters.size() && walk.clusters[end] == walk.clusters[t]) ++end;
    if (end < walk.clusters.size()) runs[walk.clusters[t]].first += double(end - t), ++runs[walk.clusters[t]].second;
    t = end;
  }
  int checked = 0;
  for (const auto& [k, run] : runs) {
    if (run.second < 100) continue;  // too few runs for a mean
    const double expected = 1.0 / (1.0 - model.clusters[k].stay);
    // The mean of n geometric run lengths has sd ≈ √stay·expected/√n: 5 sd of slack.
    const double sd = std::sqrt(model.clusters[k].stay) * expected / std::sqrt(double(run.second));
    EXPECT_NEAR(run.first / run.second, expected, 5 * sd) << "cluster " << k;
    ++checked;
  }
  EXPECT_GE(checked, 2);
}

TEST(MotionModel, AOneMinuteChoreographyTakeGivesSeveralUsedClusters) {
  // 1800 frames of 38-D features with the default pca:12 clusters (N = 90: ≥ 45 frames each).
  // This collapsed to one cluster while Figueiredo–Jain recomputed every weight from stale counts
  // (issue 4); fixed, 10–11 clusters on five seeds. A degenerate answer — one cluster holding
  // nearly everything, or clusters nothing is labelled with — fails too.
  PIROUETTE_FRESH_SEED(seed);
  body::TakeOptions take_options;
  take_options.seed = seed;
  take_options.training_seconds = 60.0;
  const body::Take take = body::makeTake("training", take_options);
  const body::BodyModel& body = body::BodyModel::builtin();
  const Eigen::MatrixXd features = featuresFromPoses(body, take.poses);
  LearnOptions options;
  options.seed = seed;
  const MotionModel model = learnMotionModel(body, {features}, options);
  ASSERT_GE(model.clusters.size(), 4u);
  std::vector<int> frames(model.clusters.size(), 0);
  const std::vector<int> labels = model.labels(features);
  for (const int l : labels) ++frames[l];
  const int largest = *std::max_element(frames.begin(), frames.end());
  EXPECT_LT(largest, static_cast<int>(labels.size()) / 2) << "one cluster holds most frames";
  const auto used = std::count_if(frames.begin(), frames.end(), [&](int f) { return f >= 0.02 * labels.size(); });
  EXPECT_GE(used, 4) << "clusters holding ≥ 2 % of the frames";
  EXPECT_GE(collapseRuns(labels).size(), 20u) << "the take moves between clusters";
  EXPECT_GT(model.vlmm.stateCount(), static_cast<int>(model.clusters.size()));
}

TEST(MotionModel, LogLossChargesStaysAndChanges) {
  const MotionModel model = learnSynthetic();
  // A label sequence that never changes costs −log₂ stay per frame after the first.
  const std::vector<int> still(50, 0);
  const double stay = model.clusters[0].stay;
  const double expected = (-std::log2(model.vlmm.probability(0, 0)) - 49 * std::log2(stay)) / 50;
  EXPECT_NEAR(model.logLoss(still), expected, 1e-12);
  // A sequence with changes: per-frame bits = first + stays + leaving + the changes' own bits.
  const std::vector<int> moving = {0, 0, 1, 1, 1, 0, 1};
  double bits = -std::log2(model.vlmm.probability(0, 0));
  for (std::size_t t = 1; t < moving.size(); ++t) {
    const double s = model.clusters[moving[t - 1]].stay;
    bits -= std::log2(moving[t] == moving[t - 1] ? s : 1.0 - s);
  }
  const auto [change_bits, changes] = model.changeBits(moving);
  EXPECT_EQ(changes, 3);
  EXPECT_NEAR(model.logLoss(moving) * moving.size(), bits + change_bits, 1e-9);
}

}  // namespace
}  // namespace pirouette::motion
