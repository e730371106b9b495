#pragma once
// A coarser picture of a frame's hull for blob EM: the kept voxels of each block of k × k × k
// grid cells become one weighted voxel at their centroid, with their mean colour and weight =
// how many they are (pipelines/blob_em/blob_em.h fits a voxel of weight w as w copies of it).
//
// Why: blob EM costs voxels × blobs × hypotheses × iterations, and with 2 cm voxels it was the
// tracker's slowest stage (30 ms of ~90 per frame on lavapipe). A body's blobs are 4–15 cm
// across, so 2 × 2 × 2 blocks keep their means (a centroid is exact) and cost their covariances
// only the spread inside a block, which the fit's floor puts back: a full block of side b = k s
// has the spread of a voxel of side b, b²/12 per axis. The hull keeps its fine voxels, and with
// them the body's outline to within one fine voxel, where a hull carved at 4 cm would not.
// Measured, the fits still lose some accuracy (block colours are averages; blocks straddle
// limbs): tracking/blob_observer.h (Detail) has the figures, and why it is not the default.
#include <vector>

#include <Eigen/Core>

#include "tracking/voxels.h"

namespace pirouette::tracking {

struct VoxelSummary {
  std::vector<Eigen::Vector3f> positions;  // centroids, m
  std::vector<Eigen::Vector3f> colours;    // mean colours, RGB in [0, 1]
  std::vector<float> weights;              // fine voxels merged, ≥ 1
  double block_size = 0;                   // b = k s (m): the side the fit's floor must assume
  std::size_t size() const { return positions.size(); }
};

// Blocks of `block` × `block` × `block` voxels of side `voxel` (m), on the voxels' own grid;
// `block` = 1 gives the voxels themselves, weight 1 each. The blocks come in order of
// their grid coordinates (z, then y, then x), so consecutive ones are neighbours in space.
// Throws Error for a block < 1 or a voxel size that is not > 0.
VoxelSummary summariseVoxels(const Voxels& voxels, double voxel, int block);

}  // namespace pirouette::tracking
