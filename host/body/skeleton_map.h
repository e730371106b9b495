#pragma once
// How the joints of a BVH skeleton convention correspond to the body model's points
// (assets/skeletons/*.skeleton), and the file's axes and units.
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "body/bvh.h"

namespace pirouette::body {

struct PointMapping {
  std::string model_point;  // "pelvis", "l_foot.end", …
  std::string bvh_joint;
  bool end_site = false;  // the joint's End Site rather than the joint
};

struct SkeletonMap {
  std::string name;
  std::vector<std::string> detect;  // joints that identify the convention
  Eigen::Matrix3d axes = Eigen::Matrix3d::Identity();  // world = axes · file
  std::vector<PointMapping> points;

  static SkeletonMap parse(std::string_view text, const std::string& source_name);
  static SkeletonMap load(const std::filesystem::path& path);
  // The conventions built in (assets/skeletons/).
  static const std::vector<SkeletonMap>& builtins();
  // The built-in convention whose detect joints all exist in `motion`; throws Error naming
  // the conventions tried when none fits.
  static const SkeletonMap& detectFor(const BvhMotion& motion);
  static const SkeletonMap& named(std::string_view name);
};

// Metres per file unit: a name ("m", "cm", "mm", "inch", "ft", "cmu") or a number.
double parseUnits(std::string_view text);
// The unit among those names that makes the rest skeleton's height (span along world Z of
// every joint and End Site) closest to 1.6 m — what an adult's ankle-to-eye span is.
double detectUnits(const BvhMotion& motion, const SkeletonMap& map);
std::string unitName(double metres_per_unit);

}  // namespace pirouette::body
