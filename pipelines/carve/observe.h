#pragma once
// From a sequence to the carve pass's inputs: the capture volume (the sequence's, or what the
// cameras see together), and the foreground source — given silhouettes, a background model
// learned from empty-scene frames, or a temporal median when there are none.
#include <future>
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
  // > 0: carve only a box this wide (m, along x and y; the volume's full height) around where
  // the subject was last frame (HullCarver), not the whole volume.
  double follow = 0;
};

// The capture volume to carve: the one given (a sequence's meta.json, a calibration's), else the
// floor area every camera sees, up to 2.5 m (logged).
vision::CaptureVolume carvedVolume(const std::vector<vision::Camera>& cameras, const std::optional<vision::CaptureVolume>& given);

// auto: the sequence's silhouettes when it has them (PARSEC FG masks, rendered masks are not
// used: they are ground truth), else its background frames, else a temporal median.
Observation observe(const io::Sequence& sequence, double voxel, ForegroundSource source = ForegroundSource::kAuto);

// A sequence's (or a live rig's) hulls frame after frame: `carver` configured once for the
// cameras and the observation (both must outlive this), so the background statistics go to the
// device once. Voxels are always cells of the observation's grid.
//
// With Observation::follow, each frame carves a box of that width around the median of the
// last hull's voxels, the volume's full height, on the grid's coarse lattice: its voxels are
// exactly the whole volume's inside the box. What lies outside is not carved: another person,
// and the far ends of the hull's phantom wedges (with 4 cameras they reach ~0.8 m from the body;
// the tracker's blob fit treats them as outliers anyway). The first frame, and a frame whose box
// holds nothing (the subject left it, or the room is empty), carve the whole volume; after an
// empty hull the next frame does too. The box must be wider than the subject's reach plus a
// frame's travel: 2.4 m holds outstretched arms (1.7 m) moving 0.3 m per frame.
class HullCarver {
 public:
  HullCarver(VoxelCarver& carver, const std::vector<vision::Camera>& cameras, const Observation& observation);

  // One frame's images (CV_8UC3, one per camera) and, when the observation uses silhouettes,
  // masks. With a background model the result also names the cameras that are dark this frame
  // (isDark): their foreground is the whole image, so they carve nothing and the hull is not the
  // body's.
  CarveResult carve(const std::vector<cv::Mat>& images, const std::vector<cv::Mat>& masks = {});
  // Loads the frame, then carve(). Called on consecutive frames, it reads the next frame's
  // images on another thread while this one is carved and tracked (decoding four PNGs is as long
  // as the carve); `sequence` must then outlive this.
  CarveResult carveFrame(const io::Sequence& sequence, int frame);

  const VoxelCarver& carver() const { return carver_; }
  const CarveGrid& lastGrid() const { return carver_.grid(); }  // the box or the whole volume's grid
  int wholeVolumeCarves() const { return whole_volume_carves_; }  // frames carved over the whole volume

 private:
  struct FrameImages {
    const io::Sequence* sequence = nullptr;
    int frame = -1;
    std::vector<cv::Mat> images, masks;
  };
  FrameImages load(const io::Sequence& sequence, int frame) const;
  FrameImages take(const io::Sequence& sequence, int frame);

  CarveResult carveOn(const CarveGrid& grid, const std::vector<cv::Mat>& images, const std::vector<cv::Mat>& masks);
  int followCells() const;
  void followInto(const CarveResult& hull);

  VoxelCarver& carver_;
  const std::vector<vision::Camera>& cameras_;
  const Observation& observation_;
  std::future<FrameImages> ahead_;  // the frame after the last one carveFrame was asked for
  int last_frame_ = -2;
  std::optional<Eigen::Vector3i> box_;  // the box's first coarse cell in the grid, when following
  int whole_volume_carves_ = 0;
};

// Whether a camera sees most of its empty scene darker than any shadow could make it (a lens
// cap, a dead feed, the lights out): more than half of the pixels (every 4th row and column)
// below the background model's own darkest-shadow brightness ratio.
bool isDark(const cv::Mat& image, const vision::BackgroundModel& background);

// The hull's silhouette in a camera (255): the pixels whose centre lies inside some voxel's
// projected cube, i.e. whose ray meets the hull (pixel (x, y) has its centre at (x, y)).
cv::Mat hullSilhouette(const CarveGrid& grid, std::span<const Voxel> voxels, const vision::Camera& camera);

}  // namespace pirouette::carve
