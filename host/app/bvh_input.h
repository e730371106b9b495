#pragma once
// BVH input options shared by the commands that read motion capture (`bvh`, `render`): the
// file, its real frame rate, units and skeleton convention.
#include <optional>
#include <string>

#include <CLI/CLI.hpp>

#include "body/bvh.h"
#include "body/skeleton_map.h"

namespace pirouette::app {

struct BvhInputOptions {
  std::string file;
  std::optional<double> source_fps;  // overrides the header's Frame Time
  std::string units;                 // empty: detected
  std::string skeleton;              // built-in name or map file; empty: detected
};

void addInputOptions(CLI::App* command, BvhInputOptions& input, const std::string& file_option = "FILE");
body::BvhMotion readInput(const BvhInputOptions& input, int first_frame = 0);

struct ResolvedSkeleton {
  std::optional<body::SkeletonMap> owned;
  const body::SkeletonMap* map = nullptr;
};

ResolvedSkeleton resolveSkeleton(const BvhInputOptions& input, const body::BvhMotion& motion);

}  // namespace pirouette::app
