#include "tracking/voxel_summary.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>

#include <fmt/format.h>

#include "core/error.h"

namespace pirouette::tracking {
namespace {

// 21 bits per axis, biased so that ±10⁶ blocks fit.
constexpr std::int64_t kBias = 1 << 20;

// The block of a voxel centre on the grid through `origin` (another voxel's centre): its offset
// in voxels is an integer n up to rounding, and n + ½ is never near a block's face.
std::uint64_t blockKey(const Eigen::Vector3f& position, const Eigen::Vector3f& origin, double voxel, int block) {
  std::uint64_t key = 0;
  for (int axis = 2; axis >= 0; --axis) {
    const double offset = (static_cast<double>(position[axis]) - origin[axis]) / voxel + 0.5;
    const auto cell = static_cast<std::int64_t>(std::floor(offset / block)) + kBias;
    key = (key << 21) | static_cast<std::uint64_t>(std::clamp<std::int64_t>(cell, 0, (1 << 21) - 1));
  }
  return key;
}

}  // namespace

VoxelSummary summariseVoxels(const Voxels& voxels, double voxel, int block) {
  if (block < 1) throw Error(fmt::format("voxel summary: a block of {} voxels (at least 1)", block));
  if (!(voxel > 0.0 && std::isfinite(voxel))) throw Error("voxel summary: the voxel size must be > 0");
  VoxelSummary summary;
  summary.block_size = voxel * block;
  if (block == 1) {
    summary.positions = voxels.positions;
    summary.colours = voxels.colours;
    summary.weights.assign(voxels.size(), 1.0f);
    return summary;
  }
  std::vector<std::pair<std::uint64_t, std::uint32_t>> keyed(voxels.size());
  for (std::size_t i = 0; i < voxels.size(); ++i) keyed[i] = {blockKey(voxels.positions[i], voxels.positions[0], voxel, block), static_cast<std::uint32_t>(i)};
  std::sort(keyed.begin(), keyed.end());
  for (std::size_t first = 0; first < keyed.size();) {
    std::size_t end = first;
    Eigen::Vector3d position = Eigen::Vector3d::Zero(), colour = Eigen::Vector3d::Zero();
    for (; end < keyed.size() && keyed[end].first == keyed[first].first; ++end) {
      position += voxels.positions[keyed[end].second].cast<double>();
      colour += voxels.colours[keyed[end].second].cast<double>();
    }
    const auto count = static_cast<double>(end - first);
    summary.positions.push_back((position / count).cast<float>());
    summary.colours.push_back((colour / count).cast<float>());
    summary.weights.push_back(static_cast<float>(count));
    first = end;
  }
  return summary;
}

}  // namespace pirouette::tracking
