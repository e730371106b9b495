#pragma once
// Camera rigs of the studio (assets/rigs/*.rig): cameras on a circle around the capture area,
// fitted to each take so the whole area stays in every image (the format is documented in
// assets/rigs/paper4.rig).
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "vision/camera.h"
#include "vision/capture_volume.h"

namespace pirouette::io {

struct RigCamera {
  std::string name;
  double azimuth = 0.0;  // rad, about the area's centre (0 = +X)
  double height = 0.0;   // m
};

struct Rig {
  std::string name;
  int width = 320, height = 240;
  double horizontal_fov = 1.0;  // rad
  double k1 = 0.0, k2 = 0.0;
  Eigen::Vector2d min_area{2.5, 2.5};  // m
  std::vector<RigCamera> cameras;

  static Rig parse(std::string_view text, const std::string& source_name);
  // A built-in rig by name ("paper4", "ring8") or a .rig file by path.
  static Rig load(const std::string& name_or_path);
  static std::vector<std::string> builtinNames();
};

using vision::CaptureVolume;

// The rig's first `count` cameras placed around `volume` (its footprint grown to the rig's
// minimum area), each at the smallest distance from the centre that keeps every corner of the
// volume inside its image with a 4 % margin. Throws Error when count is not in 1..cameras.
std::vector<vision::Camera> fitRig(const Rig& rig, const CaptureVolume& volume, int count);

}  // namespace pirouette::io
