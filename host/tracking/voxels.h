#pragma once
// A frame's visual hull as the tracker takes it: the kept voxels' centres and colours.
#include <string>
#include <vector>

#include <Eigen/Core>

namespace pirouette::tracking {

struct Voxels {
  std::vector<Eigen::Vector3f> positions;  // voxel centres, m
  std::vector<Eigen::Vector3f> colours;    // RGB in [0, 1]
  std::vector<std::string> dark_cameras;   // cameras that saw nothing: the hull is not the body's
  // Where the cameras that carved the hull stand (m): a pose's own hull, ghosts included, is
  // what these cameras would carve around its blobs (RefineOptions::ghost_sigma). Empty: unknown.
  std::vector<Eigen::Vector3f> camera_centres;
  std::size_t size() const { return positions.size(); }
};

}  // namespace pirouette::tracking
