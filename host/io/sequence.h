#pragma once
// A multi-camera recording opened from its folder: calibrated cameras (DESIGN §3: metres,
// world Z up, OpenCV model, Xc = R·Xw + t) and their frames by index. Three layouts are read:
//
//   easymocap  the pirouette / EasyMocap folder of DESIGN §4: intri.yml + extri.yml,
//              images/<cam>/NNNNNN.png|jpg or videos/<cam>.mp4|avi|mkv|mov, and optional
//              background/<cam>/, groundtruth/masks/<cam>/, meta.json (fps, capture volume)
//   parsec     PARSEC bodytrack: CAMn/imageNNNN.bmp (grey), FGn/ (silhouettes), CALIB/CameraN.cal
//              (Bouguet toolbox, 25 numbers, translation in mm)
//   pose2sim   Pose2Sim: calibration/<one>.toml (Pose2Sim's OpenCV calibration, metres) and
//              videos/*.mp4|avi|mkv|mov sorted by name, paired with the calibration's cameras in
//              the file's order as Pose2Sim does; the cameras take the videos' names
//
// Image files are matched across cameras by the number at the end of their name: frame k is
// the file numbered first + k, `first` being the first number every camera has. A video may be
// up to 15 px narrower or shorter than its calibration (codec padding cropped off). What is
// optional and missing is said once (log), not failed on; bad input throws Error with one line
// that names the file (and `file:line:` where the problem has a line).
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core/mat.hpp>

#include "vision/camera.h"
#include "vision/capture_volume.h"

namespace pirouette::io {

namespace detail {
struct SequenceContents;
}

// The frame rate of a sequence that says none (PARSEC, image folders without meta.json).
inline constexpr double kDefaultSequenceFps = 30.0;

class Sequence {
 public:
  // Recognises the layout; throws Error naming the layouts looked for when none matches.
  static Sequence open(const std::filesystem::path& folder);

  Sequence(Sequence&&) noexcept;
  Sequence& operator=(Sequence&&) noexcept;
  ~Sequence();

  const std::filesystem::path& folder() const;
  const std::string& layout() const;  // "easymocap", "parsec" or "pose2sim"
  // Width and height are the frames' when the calibration has no image size.
  const std::vector<vision::Camera>& cameras() const;
  int frameCount() const;  // frames every camera has
  double fps() const;      // meta.json, else the videos', else kDefaultSequenceFps
  const std::optional<vision::CaptureVolume>& captureVolume() const;  // meta.json's
  bool hasMasks() const;             // given silhouettes for every camera and frame
  int backgroundFrameCount() const;  // empty-scene frames every camera has; 0 when none

  // Frames as CV_8UC3 BGR of the camera's size; masks CV_8UC1 with every nonzero input 255.
  // Safe to call from several threads (video decoding is serialised per camera). Throws Error
  // for unreadable files and frames whose size is not the camera's.
  cv::Mat image(int camera, int frame) const;
  cv::Mat mask(int camera, int frame) const;
  cv::Mat background(int camera, int index) const;

 private:
  explicit Sequence(std::unique_ptr<detail::SequenceContents> contents);
  std::unique_ptr<detail::SequenceContents> contents_;
};

// The calibration parsers, public for tests. A Bouguet .cal file (25 numbers, one per line:
// fc, cc, alpha_c, kc, Rc_ext row-major, Tc_ext in mm, omc_ext) as a camera without image size.
vision::Camera parseBouguetCalibration(std::string_view text, const std::string& source, std::string name);
// Pose2Sim's calibration TOML: one table per camera (matrix, distortions k1 k2 p1 p2, rotation
// as a Rodrigues vector, translation in metres, size [width, height]), in the file's order.
std::vector<vision::Camera> parsePose2SimCalibration(std::string_view text, const std::string& source);

}  // namespace pirouette::io
