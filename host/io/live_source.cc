#include "io/live_source.h"

#include <algorithm>
#include <cctype>

#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"

namespace pirouette::io {
namespace fs = std::filesystem;
namespace {

bool isCameraIndex(const std::string& spec) {
  return !spec.empty() && std::all_of(spec.begin(), spec.end(), [](unsigned char c) { return std::isdigit(c); });
}

std::vector<fs::path> imagesInNameOrder(const fs::path& folder) {
  std::vector<fs::path> files;
  for (const auto& entry : fs::directory_iterator(folder))
    if (entry.is_regular_file() && cv::haveImageReader(entry.path().string())) files.push_back(entry.path());
  std::sort(files.begin(), files.end());
  return files;
}

std::string cameraNames(const std::vector<vision::Camera>& cameras) {
  std::string names;
  for (const vision::Camera& camera : cameras) names += (names.empty() ? "" : ", ") + camera.name;
  return names;
}

}  // namespace

Calibration calibrationOf(const Sequence& sequence) {
  return {sequence.folder(), sequence.cameras(), sequence.captureVolume(), sequence.fps()};
}

Calibration openCalibration(const fs::path& folder) {
  if (!fs::is_directory(folder)) throw Error(fmt::format("calibration {}: not a folder", folder.string()));
  const bool bare = fs::exists(folder / "intri.yml") && !fs::exists(folder / "images") && !fs::exists(folder / "videos");
  if (!bare) return calibrationOf(Sequence::open(folder));
  spdlog::info("{}: a calibration without frames or capture volume: carving what every camera sees", folder.string());
  return {folder, vision::readCalibration(folder), std::nullopt, kDefaultSequenceFps};
}

// --- LiveSource --------------------------------------------------------------------------------

LiveSource::LiveSource(std::string spec) : spec_(std::move(spec)) {
  device_ = isCameraIndex(spec_) || spec_.starts_with("/dev/");
  if (device_) {
    if (isCameraIndex(spec_) ? !capture_.open(std::stoi(spec_)) : !capture_.open(spec_))
      throw Error(fmt::format("source '{}': cannot open the camera device", spec_));
  } else if (fs::is_directory(spec_)) {
    files_ = imagesInNameOrder(spec_);
    if (files_.empty()) throw Error(fmt::format("source '{}': the folder has no images", spec_));
  } else if (fs::is_regular_file(spec_)) {
    if (!capture_.open(spec_, cv::CAP_FFMPEG))
      throw Error(fmt::format("source '{}': cannot open the video (not a video FFmpeg decodes)", spec_));
    fps_ = capture_.get(cv::CAP_PROP_FPS);
  } else {
    throw Error(fmt::format("source '{}': no such camera device, video file or image folder", spec_));
  }
  cv::Mat first;
  if (!readNext(first)) throw Error(fmt::format("source '{}': no frame to read ({})", spec_, end_reason_));
  size_ = first.size();
  first_ = std::move(first);
}

bool LiveSource::read(cv::Mat& frame) {
  if (first_) {
    frame = std::move(*first_);
    first_.reset();
  } else if (!readNext(frame)) {
    return false;
  }
  ++frames_read_;
  return true;
}

bool LiveSource::readNext(cv::Mat& frame) {
  if (!files_.empty()) {
    if (next_file_ == files_.size()) {
      end_reason_ = fmt::format("source '{}' ended after {} frames", spec_, frames_read_);
      return false;
    }
    frame = cv::imread(files_[next_file_].string(), cv::IMREAD_COLOR);
    if (frame.empty()) {
      end_reason_ = fmt::format("source '{}': cannot read {} (corrupt or not an image); it ends there", spec_, files_[next_file_].string());
      return false;
    }
    ++next_file_;
    return true;
  }
  if (!capture_.read(frame) || frame.empty()) {
    end_reason_ = fmt::format("source '{}' ended after {} frames", spec_, frames_read_);
    return false;
  }
  if (frame.channels() == 1) cv::cvtColor(frame, frame, cv::COLOR_GRAY2BGR);
  return true;
}

std::vector<std::unique_ptr<LiveSource>> openSources(const std::vector<std::string>& specs, Calibration& calibration) {
  if (specs.size() != calibration.cameras.size())
    throw Error(fmt::format("{} source(s) but the calibration {} has {} cameras ({}): give one source per camera, in that order",
                            specs.size(), calibration.folder.string(), calibration.cameras.size(), cameraNames(calibration.cameras)));
  std::vector<std::unique_ptr<LiveSource>> sources;
  for (std::size_t c = 0; c < specs.size(); ++c) {
    sources.push_back(std::make_unique<LiveSource>(specs[c]));
    vision::Camera& camera = calibration.cameras[c];
    const cv::Size size = sources.back()->size();
    if (camera.width == 0 || camera.height == 0) {  // a calibration that states no size takes the frames'
      camera.width = size.width;
      camera.height = size.height;
    } else if (size != cv::Size(camera.width, camera.height)) {
      throw Error(fmt::format("source '{}': frames are {}x{} but camera '{}' (source {} of {}) is calibrated for {}x{}", specs[c],
                              size.width, size.height, camera.name, c + 1, specs.size(), camera.width, camera.height));
    }
  }
  return sources;
}

std::vector<std::vector<cv::Mat>> readFrames(std::vector<std::unique_ptr<LiveSource>>& sources, int count) {
  std::vector<std::vector<cv::Mat>> frames(sources.size());
  for (int k = 0; k < count; ++k) {
    for (std::size_t s = 0; s < sources.size(); ++s) {
      cv::Mat frame;
      if (!sources[s]->read(frame))
        throw Error(fmt::format("{} during the background capture ({} empty-scene frames wanted)", sources[s]->endReason(), count));
      frames[s].push_back(std::move(frame));
    }
  }
  return frames;
}

// --- LiveCapture -------------------------------------------------------------------------------

LiveCapture::LiveCapture(std::vector<std::unique_ptr<LiveSource>>& sources, FrameSync& sync, const CaptureOptions& options)
    : sources_(sources), sync_(sync) {
  const auto start = LiveClock::now();  // one clock for every file, so their frames keep in step
  for (std::size_t s = 0; s < sources_.size(); ++s) {
    const LiveSource& source = *sources_[s];
    double fps = 0;  // devices pace themselves; files unpaced unless real time
    if (!source.isDevice() && options.realtime) fps = options.fps > 0 ? options.fps : source.fps() > 0 ? source.fps() : kDefaultSequenceFps;
    threads_.emplace_back(&LiveCapture::grab, this, static_cast<int>(s), fps, start);
  }
}

LiveCapture::~LiveCapture() { stop(); }

void LiveCapture::stop() {
  stop_ = true;
  sync_.close();  // wakes a thread waiting for room in the queue
  for (std::thread& thread : threads_)
    if (thread.joinable()) thread.join();
}

void LiveCapture::grab(int s, double fps, LiveClock::time_point start) {
  LiveSource& source = *sources_[s];
  for (long index = 0; !stop_; ++index) {
    if (fps > 0) std::this_thread::sleep_until(start + std::chrono::duration_cast<LiveClock::duration>(std::chrono::duration<double>(index / fps)));
    cv::Mat frame;
    if (!source.read(frame)) {
      sync_.end(s, index, source.endReason());
      return;
    }
    if (!sync_.push(s, index, std::move(frame), LiveClock::now())) return;
  }
}

}  // namespace pirouette::io
