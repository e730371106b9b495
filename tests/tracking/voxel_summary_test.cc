// The voxel summary against the voxels it came from: blocks found from the voxels' integer grid
// coordinates (known here, not recovered), and the moments a fit sees.
#include "tracking/voxel_summary.h"

#include <map>
#include <tuple>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/random.h"
#include "support/test_seed.h"

namespace pirouette::tracking {
namespace {

struct Grid {
  Eigen::Vector3d origin;  // centre of voxel (0, 0, 0), anywhere: the hull's grid need not sit on 0
  double voxel = 0.02;
  Eigen::Vector3f centre(int x, int y, int z) const {
    return (origin + voxel * Eigen::Vector3d(x, y, z)).cast<float>();
  }
};

// Weighted mean and covariance (plus the floor of a cube of side `side`) of points.
std::pair<Eigen::Vector3d, Eigen::Matrix3d> moments(const std::vector<Eigen::Vector3f>& points, const std::vector<float>& weights,
                                                    double side) {
  double n = 0;
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < points.size(); ++i) n += weights[i], mean += weights[i] * points[i].cast<double>();
  mean /= n;
  Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d d = points[i].cast<double>() - mean;
    cov += weights[i] * d * d.transpose();
  }
  return {mean, cov / n + Eigen::Matrix3d::Identity() * side * side / 12};
}

TEST(VoxelSummary, BlocksHoldTheVoxelsOfTheirCellsAtTheirCentroid) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const Grid grid{{rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0, 1)}, 0.02};
  Voxels voxels;
  std::vector<Eigen::Vector3i> cells;
  for (int x = 0; x < 20; ++x)
    for (int y = 0; y < 15; ++y)
      for (int z = 0; z < 12; ++z) {
        if (rng.uniform() < 0.4) continue;  // a ragged hull: partly filled blocks
        cells.emplace_back(x, y, z);
        voxels.positions.push_back(grid.centre(x, y, z));
        voxels.colours.push_back(Eigen::Vector3f(rng.uniform(), rng.uniform(), rng.uniform()));
      }
  // The blocks are 2 × 2 × 2 cells with a corner at the first voxel's (any voxel's would do).
  using Key = std::tuple<int, int, int>;
  const auto blockOf = [&](const Eigen::Vector3i& cell) {
    const Eigen::Vector3i d = cell - cells[0] + Eigen::Vector3i::Constant(40);  // ≥ 0 for plain division
    return Key{d.x() / 2, d.y() / 2, d.z() / 2};
  };
  std::map<Key, std::pair<int, Eigen::Vector3d>> expected;  // block → count, sum of centres
  for (std::size_t i = 0; i < cells.size(); ++i) {
    auto [at, fresh] = expected.try_emplace(blockOf(cells[i]), 0, Eigen::Vector3d::Zero());
    auto& block = at->second;
    block.first += 1;
    block.second += voxels.positions[i].cast<double>();
  }
  const VoxelSummary summary = summariseVoxels(voxels, grid.voxel, 2);
  ASSERT_EQ(summary.size(), expected.size());
  EXPECT_DOUBLE_EQ(summary.block_size, 0.04);
  // Each summary voxel is one of the expected blocks (found by its centroid's cell), with its
  // count, and the blocks come in order of (z, y, x).
  std::map<Key, int> seen;
  std::tuple<int, int, int> previous{-1, -1, -1};
  for (std::size_t i = 0; i < summary.size(); ++i) {
    const Eigen::Vector3d offset = (summary.positions[i].cast<double>() - grid.origin) / grid.voxel;
    // A centroid lies between its block's first and last cell centres (up to rounding).
    const Key key = blockOf((offset.array() + 0.25).floor().cast<int>().matrix());
    ASSERT_TRUE(expected.count(key)) << "a block no voxel is in";
    const auto& [count, sum] = expected.at(key);
    EXPECT_EQ(summary.weights[i], static_cast<float>(count));
    EXPECT_LT((summary.positions[i].cast<double>() - sum / count).norm(), 1e-5);
    EXPECT_EQ(++seen[key], 1) << "a block summarised twice";
    const std::tuple<int, int, int> order{std::get<2>(key), std::get<1>(key), std::get<0>(key)};
    EXPECT_LT(previous, order);
    previous = order;
  }
  // The mean colour of all the voxels is kept.
  const auto fine_colour = moments(voxels.colours, std::vector<float>(voxels.size(), 1.0f), 0);
  const auto coarse_colour = moments(summary.colours, summary.weights, 0);
  EXPECT_LT((fine_colour.first - coarse_colour.first).norm(), 1e-5);
}

// What the fit's floor claims: blocks all full, the summary with the floor of a voxel of side
// b has the voxels' mean and covariance with the floor of side s, exactly.
TEST(VoxelSummary, FullBlocksKeepTheMomentsWithTheBlockFloor) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  for (const int block : {2, 3}) {
    const Grid grid{{rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0, 1)}, 0.01 + rng.uniform(0, 0.03)};
    Voxels voxels;
    for (int x = 0; x < 4 * block; ++x)
      for (int y = 0; y < 2 * block; ++y)
        for (int z = 0; z < 5 * block; ++z) {
          voxels.positions.push_back(grid.centre(x, y, z));
          voxels.colours.push_back(Eigen::Vector3f::Constant(0.5f));
        }
    const VoxelSummary summary = summariseVoxels(voxels, grid.voxel, block);
    EXPECT_EQ(summary.size(), 4u * 2u * 5u);
    const auto fine = moments(voxels.positions, std::vector<float>(voxels.size(), 1.0f), grid.voxel);
    const auto coarse = moments(summary.positions, summary.weights, summary.block_size);
    EXPECT_LT((fine.first - coarse.first).norm(), 1e-5);
    // Float positions: ~1e-7 m of rounding; the floors differ by (b² − s²)/12 ≥ 2.5e-5 m².
    EXPECT_LT((fine.second - coarse.second).cwiseAbs().maxCoeff(), 1e-7) << "block " << block;
  }
}

TEST(VoxelSummary, BlocksOfOneAreTheVoxelsAndBadSizesAreClearErrors) {
  Voxels voxels;
  voxels.positions = {Eigen::Vector3f(0.1f, 0.2f, 0.3f), Eigen::Vector3f(0.12f, 0.2f, 0.3f)};
  voxels.colours = {Eigen::Vector3f(0.1f, 0.2f, 0.3f), Eigen::Vector3f(0.4f, 0.5f, 0.6f)};
  const VoxelSummary same = summariseVoxels(voxels, 0.02, 1);
  EXPECT_EQ(same.positions, voxels.positions);
  EXPECT_EQ(same.colours, voxels.colours);
  EXPECT_EQ(same.weights, std::vector<float>(2, 1.0f));
  EXPECT_TRUE(summariseVoxels(Voxels{}, 0.02, 2).positions.empty());
  EXPECT_THROW(summariseVoxels(voxels, 0.02, 0), Error);
  EXPECT_THROW(summariseVoxels(voxels, 0.0, 2), Error);
  EXPECT_THROW(summariseVoxels(voxels, NAN, 2), Error);
}

}  // namespace
}  // namespace pirouette::tracking
