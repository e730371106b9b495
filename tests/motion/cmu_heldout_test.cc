// The behaviour model on real motion capture (skipped without ../shared/data): learned from the
// twelve CMU takes of train/ at the tracking rate, it must predict the cluster sequences of the
// three unseen takes of heldout/ better with variable-length memory than a first-order chain
// over the same clusters does (paper §3.2: the point of the VLMM), and the tracker must follow
// an unseen take filmed in the studio with it.
#include <filesystem>
#include <regex>

#include <gtest/gtest.h>

#include "support/run_cli.h"
#include "support/shared_data.h"

namespace pirouette {
namespace {

namespace fs = std::filesystem;
using testing::runCli;

std::string bvhFilesIn(const fs::path& folder) {
  std::vector<std::string> files;
  for (const auto& entry : fs::directory_iterator(folder)) {
    if (entry.path().extension() == ".bvh") files.push_back(entry.path().string());
  }
  std::sort(files.begin(), files.end());
  std::string joined;
  for (const auto& file : files) joined += " " + file;
  return joined;
}

double valueOf(const std::string& text, const std::string& key) {
  std::smatch match;
  if (!std::regex_search(text, match, std::regex(key + "=([0-9.]+)"))) return NAN;
  return std::stod(match[1]);
}

// A scratch folder, removed with everything in it.
struct ScratchDir {
  fs::path path = fs::temp_directory_path() / ("pirouette_cmu_" + std::to_string(::getpid()));
  ScratchDir() { fs::create_directories(path); }
  ~ScratchDir() { fs::remove_all(path); }
};

// `learn` on train/ (about a minute here); the summary line's checks are the caller's.
testing::CliResult learnFromTrain(const fs::path& mocap, const fs::path& model) {
  return runCli("learn -o " + model.string() + bvhFilesIn(mocap / "train") + " --fps-table " + (mocap / "manifest.csv").string());
}

TEST(CmuHeldout, TheVlmmPredictsUnseenTakesBetterThanAFirstOrderChain) {
  const fs::path mocap = testing::sharedDataDir() / "mocap";
  PIROUETTE_REQUIRE_SHARED_DATA(mocap / "heldout");
  const ScratchDir scratch;
  const fs::path model = scratch.path / "cmu.motion";
  const std::string table = " --fps-table " + (mocap / "manifest.csv").string();
  const auto learned = learnFromTrain(mocap, model);
  ASSERT_EQ(learned.exit_code, 0) << learned.err;
  EXPECT_GT(valueOf(learned.out, "clusters"), 5) << learned.out;
  const auto scored = runCli("learn --eval " + model.string() + bvhFilesIn(mocap / "heldout") + table);
  ASSERT_EQ(scored.exit_code, 0) << scored.err;
  const double vlmm = valueOf(scored.out, "heldout_logloss vlmm"), markov = valueOf(scored.out, "markov");
  ASSERT_TRUE(std::isfinite(vlmm) && std::isfinite(markov)) << scored.out;
  EXPECT_LT(vlmm, markov) << scored.out;
}

// The first two seconds of held-out take 60_12 rendered with the paper's four cameras, tracked
// with the model from train/ and no ground truth. The bound is today's figure with a margin
// (measured on lavapipe: 100 mm average max-joint error, 55 mm mean, over these 60 frames; the
// paper's 13 mm is far off): it guards against regressions such as the search's 10 cm sag that
// the articulated-EM refinement removed (426 mm over 150 frames before it).
TEST(CmuHeldout, TheTrackerFollowsAnUnseenTake) {
  const fs::path mocap = testing::sharedDataDir() / "mocap";
  PIROUETTE_REQUIRE_SHARED_DATA(mocap / "heldout" / "60_12.bvh");
  const ScratchDir scratch;
  const fs::path model = scratch.path / "cmu.motion", seq = scratch.path / "seq", out = scratch.path / "track";
  ASSERT_EQ(learnFromTrain(mocap, model).exit_code, 0);
  const auto rendered = runCli("render --motion " + (mocap / "heldout" / "60_12.bvh").string() + " -o " + seq.string() + " --frames 0:60");
  ASSERT_EQ(rendered.exit_code, 0) << rendered.err;
  const auto tracked = runCli("track " + seq.string() + " --model " + model.string() + " -o " + out.string());
  ASSERT_EQ(tracked.exit_code, 0) << tracked.err;
  const auto scored = runCli("eval " + out.string() + " " + seq.string());
  ASSERT_EQ(scored.exit_code, 0) << scored.err;
  EXPECT_LT(valueOf(scored.out, "max_joint_mm_avg"), 160) << scored.out;
  EXPECT_LT(valueOf(scored.out, "mean_joint_mm_avg"), 80) << scored.out;
  EXPECT_LE(valueOf(scored.out, "lost_frames"), 6) << scored.out;
}

}  // namespace
}  // namespace pirouette
