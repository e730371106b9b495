#include "pipelines/carve/observe.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"

namespace pirouette::carve {

ForegroundSource parseForegroundSource(const std::string& text) {
  if (text == "auto") return ForegroundSource::kAuto;
  if (text == "silhouettes") return ForegroundSource::kSilhouettes;
  if (text == "background") return ForegroundSource::kBackground;
  throw Error(fmt::format("foreground source '{}': expected auto, silhouettes or background", text));
}

namespace {

constexpr int kMedianFrames = 31;  // frames sampled for a temporal-median background

std::vector<vision::BackgroundModel> learnBackgrounds(const io::Sequence& sequence, std::string& how) {
  std::vector<vision::BackgroundModel> models;
  const int cameras = static_cast<int>(sequence.cameras().size());
  if (sequence.backgroundFrameCount() > 0) {
    how = fmt::format("background model from {} empty-scene frames per camera", sequence.backgroundFrameCount());
    for (int c = 0; c < cameras; ++c) {
      std::vector<cv::Mat> frames;
      for (int b = 0; b < sequence.backgroundFrameCount(); ++b) frames.push_back(sequence.background(c, b));
      models.push_back(vision::BackgroundModel::learn(frames));
    }
    return models;
  }
  const int count = std::min(kMedianFrames, sequence.frameCount());
  how = fmt::format("background model from the temporal median of {} frames (no empty-scene frames)", count);
  for (int c = 0; c < cameras; ++c) {
    std::vector<cv::Mat> frames;
    for (int i = 0; i < count; ++i) frames.push_back(sequence.image(c, static_cast<int>(std::llround(double(i) * (sequence.frameCount() - 1) / std::max(count - 1, 1)))));
    models.push_back(vision::BackgroundModel::temporalMedian(frames));
  }
  return models;
}

}  // namespace

vision::CaptureVolume carvedVolume(const std::vector<vision::Camera>& cameras, const std::optional<vision::CaptureVolume>& given) {
  if (given) return *given;
  const vision::CaptureVolume volume = vision::jointlySeenVolume(cameras);
  spdlog::info("no capture volume given: carving [{:.2f} {:.2f} {:.2f}]..[{:.2f} {:.2f} {:.2f}] m, what every camera sees",
               volume.min.x(), volume.min.y(), volume.min.z(), volume.max.x(), volume.max.y(), volume.max.z());
  return volume;
}

Observation observe(const io::Sequence& sequence, double voxel, ForegroundSource source) {
  Observation observation;
  observation.volume = carvedVolume(sequence.cameras(), sequence.captureVolume());
  observation.grid = CarveGrid::fit(observation.volume, voxel);
  if (source == ForegroundSource::kAuto)
    source = sequence.layout() == "parsec" && sequence.hasMasks() ? ForegroundSource::kSilhouettes : ForegroundSource::kBackground;
  if (source == ForegroundSource::kSilhouettes) {
    if (!sequence.hasMasks()) throw Error(fmt::format("{}: has no silhouettes", sequence.folder().string()));
    observation.silhouettes = true;
    observation.foreground = "given silhouettes";
  } else {
    observation.backgrounds = learnBackgrounds(sequence, observation.foreground);
  }
  return observation;
}

bool isDark(const cv::Mat& image, const vision::BackgroundModel& background) {
  if (image.rows != background.height() || image.cols != background.width() || image.type() != CV_8UC3) return false;
  constexpr int kStride = 4;
  const float darkest = background.thresholds().darkest_shadow;
  int dark = 0, seen = 0;
  for (int y = 0; y < image.rows; y += kStride) {
    const cv::Vec3b* row = image.ptr<cv::Vec3b>(y);
    for (int x = 0; x < image.cols; x += kStride, ++seen) {
      const vision::BackgroundPixel& pixel = background.pixels()[static_cast<std::size_t>(y) * image.cols + x];
      const float seen_sum = float(row[x][0]) + row[x][1] + row[x][2];
      const float expected = pixel.mean[0] + pixel.mean[1] + pixel.mean[2];
      dark += seen_sum < darkest * expected;
    }
  }
  return 2 * dark > seen;
}

HullCarver::HullCarver(VoxelCarver& carver, const std::vector<vision::Camera>& cameras, const Observation& observation)
    : carver_(carver), cameras_(cameras), observation_(observation) {
  carver_.configure(cameras, observation.grid, observation.silhouettes ? nullptr : &observation.backgrounds);
}

HullCarver::FrameImages HullCarver::load(const io::Sequence& sequence, int frame) const {
  FrameImages loaded{&sequence, frame, {}, {}};
  for (std::size_t c = 0; c < sequence.cameras().size(); ++c) {
    loaded.images.push_back(sequence.image(static_cast<int>(c), frame));
    if (observation_.silhouettes) loaded.masks.push_back(sequence.mask(static_cast<int>(c), frame));
  }
  return loaded;
}

// The frame's images: read ahead when they were, else now. A read ahead that failed is read
// again here, so its error comes from the frame that has it, when it is asked for.
HullCarver::FrameImages HullCarver::take(const io::Sequence& sequence, int frame) {
  if (ahead_.valid()) {
    try {
      FrameImages ahead = ahead_.get();
      if (ahead.sequence == &sequence && ahead.frame == frame) return ahead;
    } catch (const std::exception&) {
    }
  }
  return load(sequence, frame);
}

CarveResult HullCarver::carveFrame(const io::Sequence& sequence, int frame) {
  if (frame < 0 || frame >= sequence.frameCount())
    throw Error(fmt::format("frame {}: the sequence has frames 0..{}", frame, sequence.frameCount() - 1));
  FrameImages current = take(sequence, frame);
  if (frame == last_frame_ + 1 && frame + 1 < sequence.frameCount())
    ahead_ = std::async(std::launch::async, [this, &sequence, frame] { return load(sequence, frame + 1); });
  last_frame_ = frame;
  return carve(current.images, current.masks);
}

CarveResult HullCarver::carve(const std::vector<cv::Mat>& images, const std::vector<cv::Mat>& masks) {
  CarveResult result;
  bool done = false;
  if (box_) {
    const CarveGrid& grid = observation_.grid;
    CarveGrid box = grid;
    box.first = *box_;
    box.coarse = (grid.coarse - *box_).cwiseMin(Eigen::Vector3i(followCells(), followCells(), grid.coarse.z()));
    result = carveOn(box, images, masks);
    done = !result.voxels.empty();
  }
  if (!done) {
    result = carveOn(observation_.grid, images, masks);
    ++whole_volume_carves_;
  }
  if (observation_.follow > 0) followInto(result);
  for (std::size_t c = 0; c < images.size() && !observation_.silhouettes; ++c) {
    if (isDark(images[c], observation_.backgrounds[c])) result.dark_cameras.push_back(cameras_[c].name);
  }
  return result;
}

// The box's width in coarse cells: the follow width rounded up, at most the grid's.
int HullCarver::followCells() const {
  return std::min(static_cast<int>(std::ceil(observation_.follow / observation_.grid.coarseSize() - 1e-9)),
                  std::max(observation_.grid.coarse.x(), observation_.grid.coarse.y()));
}

// Carves on `grid` (the whole grid or a box of it) and returns the voxels as cells of the whole grid.
CarveResult HullCarver::carveOn(const CarveGrid& grid, const std::vector<cv::Mat>& images, const std::vector<cv::Mat>& masks) {
  carver_.setGrid(grid);
  CarveResult result = carver_.carve(images, masks);
  const Eigen::Vector3i offset = grid.first * (1 << grid.levels);
  if (!offset.isZero()) {
    const std::uint32_t shift = static_cast<std::uint32_t>(offset.x()) | (static_cast<std::uint32_t>(offset.y()) << CARVE_AXIS_BITS) |
                                (static_cast<std::uint32_t>(offset.z()) << (2 * CARVE_AXIS_BITS));
    for (Voxel& voxel : result.voxels) voxel.cell += shift;  // no carry: the box lies in the grid
  }
  return result;
}

// Centres the next frame's box on the median voxel (x and y) of this hull; none after an empty hull.
void HullCarver::followInto(const CarveResult& hull) {
  if (hull.voxels.empty()) {
    box_.reset();
    return;
  }
  std::vector<int> xs, ys;
  for (const Voxel& voxel : hull.voxels) {
    xs.push_back(static_cast<int>(voxel.cell & CARVE_AXIS_MASK));
    ys.push_back(static_cast<int>((voxel.cell >> CARVE_AXIS_BITS) & CARVE_AXIS_MASK));
  }
  const auto median = [](std::vector<int>& v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  const CarveGrid& grid = observation_.grid;
  const int n = followCells();
  const double finer = 1 << grid.levels, half = 0.5 * n;
  const auto first = [&](int median_voxel, int coarse) {
    return std::clamp(static_cast<int>(std::lround((median_voxel + 0.5) / finer - half)), 0, std::max(coarse - n, 0));
  };
  box_ = Eigen::Vector3i(first(median(xs), grid.coarse.x()), first(median(ys), grid.coarse.y()), 0);
}

cv::Mat hullSilhouette(const CarveGrid& grid, std::span<const Voxel> voxels, const vision::Camera& camera) {
  cv::Mat mask = cv::Mat::zeros(camera.height, camera.width, CV_8UC1);
  const double half = 0.5 * grid.voxel;
  std::vector<cv::Point2f> corners, outline;
  for (const Voxel& voxel : voxels) {
    const Eigen::Vector3d centre = grid.centre(voxel.cell);
    corners.clear();
    for (int corner = 0; corner < 8; ++corner) {
      const Eigen::Vector3d p = centre + half * Eigen::Vector3d((corner & 1) ? 1 : -1, (corner & 2) ? 1 : -1, (corner & 4) ? 1 : -1);
      if (const auto pixel = camera.project(p)) corners.emplace_back(float(pixel->x()), float(pixel->y()));
    }
    if (corners.size() < 8) continue;
    cv::convexHull(corners, outline);
    const cv::Rect box = cv::boundingRect(outline) & cv::Rect(0, 0, camera.width, camera.height);
    for (int y = box.y; y < box.y + box.height; ++y)
      for (int x = box.x; x < box.x + box.width; ++x)
        if (cv::pointPolygonTest(outline, cv::Point2f(float(x), float(y)), false) >= 0) mask.at<std::uint8_t>(y, x) = 255;
  }
  return mask;
}

}  // namespace pirouette::carve
