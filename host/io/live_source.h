#pragma once
// Live input for `pirouette track --live`: the calibration the sources are matched with, one
// source per camera (a camera device, a video file or an image folder, all read through
// OpenCV), and the capture threads that feed a FrameSync.
#include <atomic>
#include <chrono>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/core/mat.hpp>
#include <opencv2/videoio.hpp>

#include "io/frame_sync.h"
#include "io/sequence.h"
#include "vision/camera.h"
#include "vision/capture_volume.h"

namespace pirouette::io {

// What a run needs of a studio besides its frames: the cameras, the capture volume when one is
// known, the folder (meta.json's subject proportions) and the frame rate.
struct Calibration {
  std::filesystem::path folder;
  std::vector<vision::Camera> cameras;
  std::optional<vision::CaptureVolume> volume;
  double fps = kDefaultSequenceFps;
};

Calibration calibrationOf(const Sequence& sequence);
// A folder io::Sequence opens (any of its layouts), or a bare EasyMocap calibration: intri.yml
// and extri.yml with neither images/ nor videos/ (then no capture volume: what every camera sees).
Calibration openCalibration(const std::filesystem::path& folder);

// One camera's frames. `spec` is a device (/dev/videoN or a camera index), a video file or an
// image folder (its image files in name order). Opening reads the first frame, so a source that
// opens has a frame size.
class LiveSource {
 public:
  explicit LiveSource(std::string spec);

  // The next frame as CV_8UC3 BGR; false at the end (or on a frame that cannot be read: then
  // endReason() says which).
  bool read(cv::Mat& frame);

  bool isDevice() const { return device_; }
  cv::Size size() const { return size_; }
  double fps() const { return fps_; }  // the video's; 0 for devices and image folders
  const std::string& endReason() const { return end_reason_; }

 private:
  bool readNext(cv::Mat& frame);

  std::string spec_;
  bool device_ = false;
  cv::VideoCapture capture_;                // devices and videos
  std::vector<std::filesystem::path> files_;  // image folders
  std::size_t next_file_ = 0;
  std::optional<cv::Mat> first_;  // read at opening, handed out by the first read()
  cv::Size size_;
  double fps_ = 0;
  int frames_read_ = 0;
  std::string end_reason_;
};

// Opens every source and checks them against the calibration: one source per camera, in the
// calibration's camera order, each with the camera's image size (a camera calibrated without
// one takes its source's). Throws Error otherwise.
std::vector<std::unique_ptr<LiveSource>> openSources(const std::vector<std::string>& specs, Calibration& calibration);

// The next `count` frames of every source (the empty scene, before tracking starts). Throws
// Error when a source ends before.
std::vector<std::vector<cv::Mat>> readFrames(std::vector<std::unique_ptr<LiveSource>>& sources, int count);

struct CaptureOptions {
  bool realtime = true;  // files at their frame rate (devices are always real time)
  double fps = 0;        // the rate for files that say none (image folders); 0: kDefaultSequenceFps
};

// One thread per source, reading into `sync` until a source ends, the sync closes or stop().
// Sources are matched by index, devices by timestamp (FrameSync::Match).
class LiveCapture {
 public:
  LiveCapture(std::vector<std::unique_ptr<LiveSource>>& sources, FrameSync& sync, const CaptureOptions& options);
  ~LiveCapture();  // stops and joins
  LiveCapture(const LiveCapture&) = delete;
  LiveCapture& operator=(const LiveCapture&) = delete;

  void stop();

 private:
  void grab(int source, double fps, std::chrono::steady_clock::time_point start);

  std::vector<std::unique_ptr<LiveSource>>& sources_;
  FrameSync& sync_;
  std::atomic<bool> stop_{false};
  std::vector<std::thread> threads_;
};

}  // namespace pirouette::io
