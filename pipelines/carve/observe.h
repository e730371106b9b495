#pragma once
// From a sequence to the carve pass's inputs: the capture volume (the sequence's, or what the
// cameras see together), and the foreground source — given silhouettes, a background model
// learned from empty-scene frames, or a temporal median when there are none.
#include <optional>
#include <string>
#include <vector>

#include "io/sequence.h"
#include "pipelines/carve/carve.h"

namespace pirouette::carve {

enum class ForegroundSource { kAuto, kSilhouettes, kBackground };
ForegroundSource parseForegroundSource(const std::string& text);  // auto | silhouettes | background

struct Observation {
  vision::CaptureVolume volume;
  CarveGrid grid;
  bool silhouettes = false;
  std::string foreground;  // how the foreground is decided, in words
  std::vector<vision::BackgroundModel> backgrounds;  // one per camera unless silhouettes
};

// auto: the sequence's silhouettes when it has them (PARSEC FG masks, rendered masks are not
// used: they are ground truth), else its background frames, else a temporal median.
Observation observe(const io::Sequence& sequence, double voxel, ForegroundSource source = ForegroundSource::kAuto);

// Configures `carver` for the observation and carves one frame of the sequence. With a background
// model it also names the cameras that are dark this frame (isDark): their foreground is the whole
// image, so they carve nothing and the hull is not the body's.
CarveResult carveFrame(VoxelCarver& carver, const io::Sequence& sequence, const Observation& observation, int frame);

// Whether a camera sees most of its empty scene darker than any shadow could make it (a lens
// cap, a dead feed, the lights out): more than half of the pixels (every 4th row and column)
// below the background model's own darkest-shadow brightness ratio.
bool isDark(const cv::Mat& image, const vision::BackgroundModel& background);

// The hull's silhouette in a camera: every voxel's projected cube filled (255).
cv::Mat hullSilhouette(const CarveGrid& grid, std::span<const Voxel> voxels, const vision::Camera& camera);

}  // namespace pirouette::carve
