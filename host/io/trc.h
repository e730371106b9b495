#pragma once
// TRC, the marker-trajectory text format of OpenSim and most biomechanics tools (Pose2Sim's
// output too): a five-line tab-separated header (PathFileType, the rate/count/units line, the
// marker names over their X/Y/Z columns), a blank line, then one row per frame:
// Frame#, Time, X1, Y1, Z1, X2, … . Debian packages no C3D library, so TRC is the
// biomechanics export (OpenSim, Pose2Sim, Mokka and MATLAB/Python toolkits read it).
//
// What pirouette writes: metres ("Units m"); OpenSim's axes, Y up: TRC (X, Y, Z) = world
// (Y, Z, X) of DESIGN §3's Z-up world, so a lab's world X, Y, Z is TRC's Z, X, Y (the mapping
// Pose2Sim's TRC files use); Frame# = pirouette frame + 1 (TRC counts from 1);
// Time = frame / fps (s); 6 decimals (µm), the precision of joints3d.csv.
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "io/track_output.h"

namespace pirouette::io {

struct TrcFrame {
  int frame = 0;                        // pirouette's frame number (from 0)
  std::vector<Eigen::Vector3d> points;  // world (m, Z up), in the marker order
};

// The whole file. Throws Error when a frame does not have one point per marker, a point is
// not finite, frames do not increase or `fps` is not positive.
std::string formatTrc(const std::string& file_name, double fps, const std::vector<std::string>& markers,
                      const std::vector<TrcFrame>& frames);

// A joints table (joints3d.csv) as TRC frames, in its joint order; throws Error for a frame
// that lacks a joint.
std::vector<TrcFrame> trcFrames(const JointTable& joints);

// Writes `path` atomically.
void writeTrc(const std::filesystem::path& path, double fps, const std::vector<std::string>& markers,
              const std::vector<TrcFrame>& frames);

}  // namespace pirouette::io
