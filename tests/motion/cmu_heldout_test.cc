// The behaviour model on real motion capture (skipped without ../shared/data): learned from the
// twelve CMU takes of train/ at the tracking rate, it must predict the cluster sequences of the
// three unseen takes of heldout/ better with variable-length memory than a first-order chain
// over the same clusters does (paper §3.2: the point of the VLMM).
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

TEST(CmuHeldout, TheVlmmPredictsUnseenTakesBetterThanAFirstOrderChain) {
  const fs::path mocap = testing::sharedDataDir() / "mocap";
  PIROUETTE_REQUIRE_SHARED_DATA(mocap / "heldout");
  const fs::path model = fs::temp_directory_path() / ("pirouette_cmu_" + std::to_string(::getpid()) + ".motion");
  const std::string table = " --fps-table " + (mocap / "manifest.csv").string();
  const auto learned = runCli("learn -o " + model.string() + bvhFilesIn(mocap / "train") + table);
  ASSERT_EQ(learned.exit_code, 0) << learned.err;
  EXPECT_GT(valueOf(learned.out, "clusters"), 5) << learned.out;
  const auto scored = runCli("learn --eval " + model.string() + bvhFilesIn(mocap / "heldout") + table);
  fs::remove(model);
  ASSERT_EQ(scored.exit_code, 0) << scored.err;
  const double vlmm = valueOf(scored.out, "heldout_logloss vlmm"), markov = valueOf(scored.out, "markov");
  ASSERT_TRUE(std::isfinite(vlmm) && std::isfinite(markov)) << scored.out;
  EXPECT_LT(vlmm, markov) << scored.out;
}

}  // namespace
}  // namespace pirouette
