#include "app/bvh_input.h"

namespace pirouette::app {

void addInputOptions(CLI::App* command, BvhInputOptions& input, const std::string& file_option) {
  command->add_option(file_option, input.file, "BVH file")->required()->check(CLI::ExistingFile);
  command->add_option("--source-fps", input.source_fps,
                      "The take's real frame rate, when the header's Frame Time is wrong (CMU salsa: 60)")
      ->check(CLI::PositiveNumber);
  command->add_option("--units", input.units, "File units: m, cm, mm, inch, ft, cmu or metres per unit (default: detected)");
  command->add_option("--skeleton", input.skeleton,
                      "Skeleton convention: cmu-daz, cmu-motionbuilder or a .skeleton file (default: detected)");
}

body::BvhMotion readInput(const BvhInputOptions& input, int first_frame) {
  body::BvhReadOptions options;
  if (input.source_fps) options.frame_time = 1.0 / *input.source_fps;
  options.first_frame = first_frame;
  return body::readBvh(input.file, options);
}

ResolvedSkeleton resolveSkeleton(const BvhInputOptions& input, const body::BvhMotion& motion) {
  ResolvedSkeleton resolved;
  if (input.skeleton.empty()) {
    resolved.map = &body::SkeletonMap::detectFor(motion);
  } else if (input.skeleton.find('/') != std::string::npos || input.skeleton.ends_with(".skeleton")) {
    resolved.owned = body::SkeletonMap::load(input.skeleton);
    resolved.map = &*resolved.owned;
  } else {
    resolved.map = &body::SkeletonMap::named(input.skeleton);
  }
  return resolved;
}

}  // namespace pirouette::app
