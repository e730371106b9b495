#include "io/sequence.h"

#include <algorithm>
#include <array>
#include <charconv>
#include <cmath>
#include <functional>
#include <limits>
#include <map>
#include <mutex>
#include <set>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <spdlog/spdlog.h>
#include <toml++/toml.h>

#include "core/error.h"
#include "core/text_lines.h"

namespace pirouette::io {
namespace fs = std::filesystem;

namespace detail {

// The frames, masks or background plates of one camera.
class FrameSource {
 public:
  virtual ~FrameSource() = default;
  virtual int count() const = 0;
  // Throws Error when the frame cannot be read; never returns an empty image.
  virtual cv::Mat read(int index) const = 0;
  virtual std::string where(int index) const = 0;  // the file (and frame), for messages
  virtual bool isVideo() const { return false; }
  virtual double fps() const { return 0; }  // what a video says; 0 for image files
};

struct CameraStreams {
  std::unique_ptr<FrameSource> frames, masks, background;
};

struct SequenceContents {
  fs::path folder;
  std::string layout;
  std::vector<vision::Camera> cameras;
  std::vector<CameraStreams> streams;
  int frame_count = 0, background_count = 0;
  bool has_masks = false;
  std::optional<double> meta_fps;
  std::optional<int> meta_frames;
  double fps = kDefaultSequenceFps;
  std::optional<vision::CaptureVolume> volume;
};

}  // namespace detail

namespace {

using detail::CameraStreams;
using detail::FrameSource;
using detail::SequenceContents;
using NumberedFiles = std::map<long long, fs::path>;

constexpr std::array<std::string_view, 6> kImageExtensions{".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"};
constexpr std::array<std::string_view, 4> kVideoExtensions{".mp4", ".avi", ".mkv", ".mov"};
// Encoders pad frames to whole 16-pixel macroblocks and re-encoders may crop the padding off.
constexpr int kMacroblock = 16;
// A seek decodes from the key frame before its target, so for short gaps decoding straight
// ahead is cheaper.
constexpr int kMaxFramesToDecodeAhead = 16;

template <std::size_t N>
bool hasExtension(const fs::path& path, const std::array<std::string_view, N>& extensions) {
  std::string extension = path.extension().string();
  std::transform(extension.begin(), extension.end(), extension.begin(), [](unsigned char c) { return std::tolower(c); });
  return std::find(extensions.begin(), extensions.end(), extension) != extensions.end();
}

// A piece of a malformed file, fit for a one-line message.
std::string shown(std::string_view text) {
  std::string result(text.substr(0, 24));
  for (char& c : result)
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) c = '?';
  return text.size() > 24 ? result + "…" : result;
}

// --- frame sources ---------------------------------------------------------------------------

class ImageFiles final : public FrameSource {
 public:
  // The files numbered first, first + 1, … up to `limit` of them, stopping at the first gap.
  ImageFiles(const NumberedFiles& files, long long first, int limit, int read_flags) : read_flags_(read_flags) {
    for (long long number = first; static_cast<int>(paths_.size()) < limit; ++number) {
      const auto found = files.find(number);
      if (found == files.end()) break;
      paths_.push_back(found->second);
    }
  }
  int count() const override { return static_cast<int>(paths_.size()); }
  cv::Mat read(int index) const override {
    cv::Mat image;
    try {
      image = cv::imread(paths_[index].string(), read_flags_);
    } catch (const cv::Exception&) {
    }
    if (image.empty()) throw Error(fmt::format("{}: cannot read the image (missing, corrupt or not an image)", where(index)));
    return image;
  }
  std::string where(int index) const override { return paths_[index].string(); }

 private:
  std::vector<fs::path> paths_;
  int read_flags_;
};

// One open decoder per video, positioned after the frame read last: reading in order decodes
// each frame once; going back or far ahead seeks.
class VideoFrames final : public FrameSource {
 public:
  explicit VideoFrames(fs::path path) : path_(std::move(path)) {
    reopen();
    count_ = static_cast<int>(capture_.get(cv::CAP_PROP_FRAME_COUNT));
    fps_ = capture_.get(cv::CAP_PROP_FPS);
    if (count_ <= 0) throw Error(fmt::format("{}: the video does not say how many frames it has", path_.string()));
  }
  int count() const override { return count_; }
  double fps() const override { return fps_; }
  bool isVideo() const override { return true; }
  std::string where(int index) const override { return fmt::format("{} frame {}", path_.string(), index); }

  cv::Mat read(int index) const override {
    const std::lock_guard lock(mutex_);
    // The same frame again (an image and its colour statistics, say) costs a copy, not a seek.
    if (index == cached_index_) return cached_.clone();
    if (index < next_ || index > next_ + kMaxFramesToDecodeAhead) seek(index);
    for (; next_ < index; ++next_)
      if (!capture_.grab()) throw decodeError(next_);
    cv::Mat frame;  // fresh, so the decoder never writes into an image handed out before
    if (!capture_.read(frame) || frame.empty()) throw decodeError(index);
    ++next_;
    if (frame.channels() == 1) cv::cvtColor(frame, frame, cv::COLOR_GRAY2BGR);
    cached_index_ = index;
    cached_ = frame;
    return frame.clone();
  }

 private:
  void reopen() const {
    capture_.open(path_.string(), cv::CAP_FFMPEG);
    if (!capture_.isOpened()) throw Error(fmt::format("{}: cannot open the video (not a video FFmpeg decodes)", path_.string()));
    next_ = 0;
  }
  // CAP_PROP_POS_FRAMES lands on the exact frame with FFmpeg (the tests compare against
  // decoding in order); where a container cannot seek, decode again from the start.
  void seek(int index) const {
    if (capture_.set(cv::CAP_PROP_POS_FRAMES, index)) {
      next_ = index;
    } else {
      reopen();
    }
  }
  Error decodeError(int index) const {
    return Error(fmt::format("{}: cannot decode frame {} (the video says it has {}; truncated or corrupt)", path_.string(), index, count_));
  }

  fs::path path_;
  int count_ = 0;
  double fps_ = 0;
  mutable std::mutex mutex_;
  mutable cv::VideoCapture capture_;
  mutable int next_ = 0;
  mutable int cached_index_ = -1;
  mutable cv::Mat cached_;
};

// --- image folders ---------------------------------------------------------------------------

// The image files of `dir` by the number that ends their name (000012.png, image0012.bmp).
NumberedFiles numberedImages(const fs::path& dir) {
  NumberedFiles files;
  int unnumbered = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (!entry.is_regular_file() || !hasExtension(entry.path(), kImageExtensions)) continue;
    const std::string stem = entry.path().stem().string();
    const std::size_t digits = stem.find_last_not_of("0123456789") + 1;  // npos + 1 == 0
    if (digits == stem.size() || stem.size() - digits > 15) {
      ++unnumbered;
      continue;
    }
    const long long number = std::stoll(stem.substr(digits));
    const auto [existing, inserted] = files.emplace(number, entry.path());
    if (!inserted)
      throw Error(fmt::format("{}: two images for frame number {}: {} and {}", dir.string(), number,
                              existing->second.filename().string(), entry.path().filename().string()));
  }
  if (unnumbered > 0) spdlog::warn("{}: {} image(s) without a frame number ending the name ignored", dir.string(), unnumbered);
  return files;
}

struct NumberRun {
  long long first = 0;
  int count = 0;
};

// The file numbers every folder has: from the first number all of them have, as long as none
// has a gap. Files outside it are said once and ignored.
NumberRun commonRun(const std::vector<NumberedFiles>& folders, const std::string& what) {
  NumberRun run{std::numeric_limits<long long>::min(), 0};
  if (folders.empty() || std::any_of(folders.begin(), folders.end(), [](const NumberedFiles& f) { return f.empty(); })) return {};
  for (const NumberedFiles& files : folders) run.first = std::max(run.first, files.begin()->first);
  auto everyone_has = [&](long long number) {
    return std::all_of(folders.begin(), folders.end(), [&](const NumberedFiles& files) { return files.count(number) > 0; });
  };
  while (everyone_has(run.first + run.count)) ++run.count;
  std::size_t ignored = 0;
  for (const NumberedFiles& files : folders) ignored += files.size() - run.count;
  if (ignored > 0 && run.count > 0)
    spdlog::warn("{}: frame numbers {}..{} are in every camera; {} file(s) outside them ignored", what, run.first,
                 run.first + run.count - 1, ignored);
  return run;
}

std::vector<NumberedFiles> listEach(const std::vector<fs::path>& dirs) {
  std::vector<NumberedFiles> listings;
  for (const fs::path& dir : dirs) listings.push_back(numberedImages(dir));
  return listings;
}

std::string joined(const std::vector<std::string>& items) { return fmt::format("{}", fmt::join(items, ", ")); }

// Per-camera folders of an optional kind (masks, background plates): `where` gives each
// camera's; nullopt unless every camera has one, with what is missing said once.
std::optional<std::vector<fs::path>> optionalFolders(const SequenceContents& s, const std::string& kind,
                                                     const std::function<fs::path(std::size_t)>& where) {
  std::vector<fs::path> dirs;
  std::vector<std::string> missing;
  for (std::size_t c = 0; c < s.cameras.size(); ++c) {
    dirs.push_back(where(c));
    if (!fs::is_directory(dirs.back())) missing.push_back(dirs.back().lexically_relative(s.folder).string());
  }
  if (missing.size() == dirs.size()) {
    spdlog::info("{}: no {}", s.folder.string(), kind);
    return std::nullopt;
  }
  if (!missing.empty()) {
    spdlog::warn("{}: {} not used: missing {}", s.folder.string(), kind, joined(missing));
    return std::nullopt;
  }
  return dirs;
}

// Masks are numbered as the frames are; they are used only when there is one for every frame.
void attachMasks(SequenceContents& s, const std::vector<fs::path>& dirs, NumberRun frames) {
  const std::vector<NumberedFiles> listings = listEach(dirs);
  for (std::size_t c = 0; c < dirs.size(); ++c) {
    auto masks = std::make_unique<ImageFiles>(listings[c], frames.first, frames.count, cv::IMREAD_GRAYSCALE);
    if (masks->count() < frames.count) {
      spdlog::warn("{}: masks not used: {} has {} of the {} frames' masks (numbers {}..)", s.folder.string(), dirs[c].string(),
                   masks->count(), frames.count, frames.first);
      for (CameraStreams& streams : s.streams) streams.masks.reset();
      return;
    }
    s.streams[c].masks = std::move(masks);
  }
}

void attachBackgrounds(SequenceContents& s, const std::vector<fs::path>& dirs) {
  const std::vector<NumberedFiles> listings = listEach(dirs);
  const NumberRun run = commonRun(listings, s.folder.string() + " background");
  if (run.count == 0) {
    spdlog::warn("{}: background folders have no frame number in common: none used", s.folder.string());
    return;
  }
  for (std::size_t c = 0; c < dirs.size(); ++c)
    s.streams[c].background = std::make_unique<ImageFiles>(listings[c], run.first, run.count, cv::IMREAD_COLOR);
}

// Image folders of every camera, frame k being the same file number in each.
NumberRun attachImageFrames(SequenceContents& s, const std::vector<std::pair<std::size_t, fs::path>>& folders) {
  std::vector<fs::path> dirs;
  for (const auto& [camera, dir] : folders) dirs.push_back(dir);
  const std::vector<NumberedFiles> listings = listEach(dirs);
  for (std::size_t i = 0; i < dirs.size(); ++i)
    if (listings[i].empty())
      throw Error(fmt::format("{}: no numbered images ({})", dirs[i].string(), fmt::join(kImageExtensions, " ")));
  const NumberRun run = commonRun(listings, s.folder.string());
  if (run.count == 0) throw Error(fmt::format("{}: the cameras' images have no frame number in common", s.folder.string()));
  for (std::size_t i = 0; i < folders.size(); ++i)
    s.streams[folders[i].first].frames = std::make_unique<ImageFiles>(listings[i], run.first, run.count, cv::IMREAD_COLOR);
  return run;
}

// --- meta.json -------------------------------------------------------------------------------

int lineAt(std::string_view text, std::size_t byte) {
  return 1 + static_cast<int>(std::count(text.begin(), text.begin() + std::min(byte, text.size()), '\n'));
}

vision::CaptureVolume captureVolumeFrom(const nlohmann::json& value, const std::string& source) {
  const auto bad = [&] { return Error(fmt::format("{}: 'capture_volume' must be [xmin, ymin, zmin, xmax, ymax, zmax] (m)", source)); };
  if (!value.is_array() || value.size() != 6) throw bad();
  std::array<double, 6> numbers{};
  for (std::size_t i = 0; i < 6; ++i) {
    if (!value[i].is_number() || !std::isfinite(value[i].get<double>())) throw bad();
    numbers[i] = value[i].get<double>();
  }
  vision::CaptureVolume volume{{numbers[0], numbers[1], numbers[2]}, {numbers[3], numbers[4], numbers[5]}};
  if ((volume.min.array() >= volume.max.array()).any()) throw bad();
  return volume;
}

void readMeta(SequenceContents& s) {
  const fs::path path = s.folder / "meta.json";
  if (!fs::exists(path)) {
    spdlog::info("{}: no meta.json: no capture volume, frame rate from the videos or {} fps", s.folder.string(), kDefaultSequenceFps);
    return;
  }
  const std::string text = readTextFile(path);
  nlohmann::json meta;
  try {
    meta = nlohmann::json::parse(text);
  } catch (const nlohmann::json::parse_error& e) {
    throw fileError(path.string(), lineAt(text, e.byte), "not valid JSON");
  }
  if (!meta.is_object()) throw Error(fmt::format("{}: not a JSON object", path.string()));
  if (meta.contains("fps")) {
    const nlohmann::json& fps = meta["fps"];
    if (!fps.is_number() || !(fps.get<double>() > 0 && fps.get<double>() <= 10000))
      throw Error(fmt::format("{}: 'fps' must be a positive number", path.string()));
    s.meta_fps = fps.get<double>();
  }
  if (meta.contains("frames") && meta["frames"].is_number_integer()) s.meta_frames = meta["frames"].get<int>();
  if (meta.contains("capture_volume")) s.volume = captureVolumeFrom(meta["capture_volume"], path.string());
}

// --- the layouts -----------------------------------------------------------------------------

std::unique_ptr<VideoFrames> videoOf(const fs::path& videos, const std::string& camera) {
  for (std::string_view extension : kVideoExtensions) {
    const fs::path path = videos / (camera + std::string(extension));
    if (fs::is_regular_file(path)) return std::make_unique<VideoFrames>(path);
  }
  return nullptr;
}

// readCalibration takes whatever OpenCV parses, NaN and infinity included.
void requireFinite(const vision::Camera& camera, const fs::path& folder) {
  const bool intrinsics = camera.K.allFinite() && std::all_of(camera.distortion.begin(), camera.distortion.end(),
                                                              [](double d) { return std::isfinite(d); });
  if (!intrinsics)
    throw Error(fmt::format("{}: K_{} or dist_{} has a NaN or infinite value", (folder / "intri.yml").string(), camera.name, camera.name));
  if (!camera.R.allFinite() || !camera.t.allFinite())
    throw Error(fmt::format("{}: R_{} or T_{} has a NaN or infinite value", (folder / "extri.yml").string(), camera.name, camera.name));
}

// Folders in images/ and videos in videos/ that the calibration does not name.
std::vector<std::string> uncalibratedCameras(const fs::path& folder, const std::set<std::string>& names) {
  std::vector<std::string> extra;
  for (const char* kind : {"images", "videos"}) {
    if (!fs::is_directory(folder / kind)) continue;
    for (const auto& entry : fs::directory_iterator(folder / kind)) {
      const bool camera = std::string(kind) == "images" ? entry.is_directory() : hasExtension(entry.path(), kVideoExtensions);
      const std::string name = std::string(kind) == "images" ? entry.path().filename().string() : entry.path().stem().string();
      if (camera && !names.count(name)) extra.push_back(fmt::format("{}/{}", kind, entry.path().filename().string()));
    }
  }
  std::sort(extra.begin(), extra.end());
  return extra;
}

void openEasyMocap(SequenceContents& s) {
  s.layout = "easymocap";
  s.cameras = vision::readCalibration(s.folder);
  std::set<std::string> names;
  for (const vision::Camera& camera : s.cameras) {
    requireFinite(camera, s.folder);
    if (!names.insert(camera.name).second)
      throw Error(fmt::format("{}: camera '{}' is named twice", (s.folder / "intri.yml").string(), camera.name));
  }
  if (const auto extra = uncalibratedCameras(s.folder, names); !extra.empty())
    throw Error(fmt::format("{}: {} not in the calibration (intri.yml names {})", s.folder.string(), joined(extra),
                            joined({names.begin(), names.end()})));
  s.streams.resize(s.cameras.size());
  std::vector<std::pair<std::size_t, fs::path>> image_folders;
  for (std::size_t c = 0; c < s.cameras.size(); ++c) {
    const std::string& name = s.cameras[c].name;
    if (fs::is_directory(s.folder / "images" / name)) {
      image_folders.emplace_back(c, s.folder / "images" / name);
    } else if (auto video = videoOf(s.folder / "videos", name)) {
      s.streams[c].frames = std::move(video);
    } else {
      throw Error(fmt::format("{}: camera '{}' of the calibration has no images/{}/ and no videos/{}.mp4", s.folder.string(), name,
                              name, name));
    }
  }
  // Masks are numbered as the image files are, or from 0 for videos.
  NumberRun frames = image_folders.empty() ? NumberRun{} : attachImageFrames(s, image_folders);
  frames.count = std::numeric_limits<int>::max();
  for (const CameraStreams& streams : s.streams) frames.count = std::min(frames.count, streams.frames->count());
  const auto masks = [&](std::size_t c) { return s.folder / "groundtruth" / "masks" / s.cameras[c].name; };
  if (const auto dirs = optionalFolders(s, "groundtruth/masks/<cam>/", masks)) attachMasks(s, *dirs, frames);
  const auto backgrounds = [&](std::size_t c) { return s.folder / "background" / s.cameras[c].name; };
  if (const auto dirs = optionalFolders(s, "background/<cam>/", backgrounds)) attachBackgrounds(s, *dirs);
  readMeta(s);
}

// The numbers n of the entries `<prefix>n<suffix>` of dir (folders, or files when `files`),
// n written without leading zeros as PARSEC does.
std::set<int> numberedEntries(const fs::path& dir, const std::string& prefix, const std::string& suffix, bool files) {
  std::set<int> numbers;
  if (!fs::is_directory(dir)) return numbers;
  for (const auto& entry : fs::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    if ((files ? !entry.is_regular_file() : !entry.is_directory()) || name.size() <= prefix.size() + suffix.size() ||
        !name.starts_with(prefix) || !name.ends_with(suffix))
      continue;
    const std::string_view digits = std::string_view(name).substr(prefix.size(), name.size() - prefix.size() - suffix.size());
    int number = 0;
    const auto [end, error] = std::from_chars(digits.data(), digits.data() + digits.size(), number);
    if (error == std::errc() && end == digits.data() + digits.size() && std::to_string(number) == digits) numbers.insert(number);
  }
  return numbers;
}

void openParsec(SequenceContents& s) {
  s.layout = "parsec";
  const std::set<int> cameras = numberedEntries(s.folder, "CAM", "", false);
  const std::set<int> calibrations = numberedEntries(s.folder / "CALIB", "Camera", ".cal", true);
  std::vector<std::string> unmatched;
  for (int n : cameras)
    if (!calibrations.count(n)) unmatched.push_back(fmt::format("CAM{}/ has no CALIB/Camera{}.cal", n, n));
  for (int n : calibrations)
    if (!cameras.count(n)) unmatched.push_back(fmt::format("CALIB/Camera{}.cal has no folder CAM{}/", n, n));
  if (!unmatched.empty()) throw Error(fmt::format("{}: {}", s.folder.string(), joined(unmatched)));
  if (cameras.empty()) throw Error(fmt::format("{}: no camera folders CAM1/, CAM2/, …", s.folder.string()));
  std::vector<std::pair<std::size_t, fs::path>> image_folders;
  for (int n : cameras) {
    const fs::path calibration = s.folder / "CALIB" / fmt::format("Camera{}.cal", n);
    s.cameras.push_back(parseBouguetCalibration(readTextFile(calibration), calibration.string(), fmt::format("CAM{}", n)));
    image_folders.emplace_back(image_folders.size(), s.folder / fmt::format("CAM{}", n));
  }
  s.streams.resize(s.cameras.size());
  const NumberRun frames = attachImageFrames(s, image_folders);
  std::vector<int> numbers(cameras.begin(), cameras.end());
  if (const auto dirs = optionalFolders(s, "FGn/ masks", [&](std::size_t c) { return s.folder / fmt::format("FG{}", numbers[c]); }))
    attachMasks(s, *dirs, frames);
  spdlog::info("{}: PARSEC sequences say no frame rate: {} fps assumed", s.folder.string(), kDefaultSequenceFps);
}

// Letters and digits only, so that "cam_01" and "cam01" compare equal.
std::string alphanumeric(const std::string& name) {
  std::string result;
  for (char c : name)
    if (std::isalnum(static_cast<unsigned char>(c))) result += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return result;
}

void openPose2Sim(SequenceContents& s) {
  s.layout = "pose2sim";
  std::vector<fs::path> calibrations, videos;
  for (const auto& entry : fs::directory_iterator(s.folder / "calibration"))
    if (entry.is_regular_file() && entry.path().extension() == ".toml") calibrations.push_back(entry.path());
  if (calibrations.size() != 1)
    throw Error(fmt::format("{}: expected one Pose2Sim calibration (*.toml), found {}", (s.folder / "calibration").string(),
                            calibrations.size()));
  if (!fs::is_directory(s.folder / "videos")) throw Error(fmt::format("{}: no videos/ folder", s.folder.string()));
  for (const auto& entry : fs::directory_iterator(s.folder / "videos"))
    if (entry.is_regular_file() && hasExtension(entry.path(), kVideoExtensions)) videos.push_back(entry.path());
  std::sort(videos.begin(), videos.end());
  s.cameras = parsePose2SimCalibration(readTextFile(calibrations.front()), calibrations.front().string());
  if (s.cameras.size() != videos.size())
    throw Error(fmt::format("{}: calibrates {} cameras but videos/ has {} videos", calibrations.front().string(), s.cameras.size(),
                            videos.size()));
  // Pose2Sim pairs the calibration's cameras with the videos sorted by name, in order; the
  // cameras take the videos' names.
  std::vector<std::string> renamed;
  for (std::size_t c = 0; c < videos.size(); ++c) {
    const std::string video_name = videos[c].stem().string();
    if (alphanumeric(video_name) != alphanumeric(s.cameras[c].name)) renamed.push_back(s.cameras[c].name + " → " + video_name);
    s.cameras[c].name = video_name;
    s.streams.push_back({std::make_unique<VideoFrames>(videos[c]), nullptr, nullptr});
  }
  if (!renamed.empty())
    spdlog::warn("{}: calibrated cameras paired with videos of other names, in order: {}", s.folder.string(), joined(renamed));
  spdlog::info("{}: Pose2Sim sequences have no background frames or masks", s.folder.string());
}

// --- checks common to every layout ------------------------------------------------------------

// Encoders pad frames to whole macroblocks (1080 → 1088) and re-encoders may crop the padding
// off again: the calibration's pixel grid is kept, cropped at the right and bottom.
bool isCroppedPadding(const cv::Size& frame, const vision::Camera& camera) {
  const int dw = camera.width - frame.width, dh = camera.height - frame.height;
  return dw >= 0 && dh >= 0 && dw < kMacroblock && dh < kMacroblock;
}

void takeFrameSizes(SequenceContents& s) {
  for (std::size_t c = 0; c < s.cameras.size(); ++c) {
    vision::Camera& camera = s.cameras[c];
    const FrameSource& frames = *s.streams[c].frames;
    const cv::Size size = frames.read(0).size();
    if (camera.width == 0 || camera.height == 0) {
      camera.width = size.width;
      camera.height = size.height;
    } else if (size != cv::Size(camera.width, camera.height)) {
      if (!frames.isVideo() || !isCroppedPadding(size, camera))
        throw Error(fmt::format("{}: the frame is {}x{} but camera '{}' is calibrated for {}x{}", frames.where(0), size.width,
                                size.height, camera.name, camera.width, camera.height));
      spdlog::warn("{}: frames are {}x{}, calibrated {}x{}: taken as codec padding cropped at the right and bottom", frames.where(0),
                   size.width, size.height, camera.width, camera.height);
      camera.width = size.width;
      camera.height = size.height;
    }
  }
}

void countFrames(SequenceContents& s) {
  int most = 0;
  s.frame_count = std::numeric_limits<int>::max();
  s.background_count = std::numeric_limits<int>::max();
  s.has_masks = true;
  for (const CameraStreams& streams : s.streams) {
    s.frame_count = std::min(s.frame_count, streams.frames->count());
    most = std::max(most, streams.frames->count());
    s.background_count = std::min(s.background_count, streams.background ? streams.background->count() : 0);
    s.has_masks = s.has_masks && streams.masks;
  }
  if (most > s.frame_count)
    spdlog::warn("{}: cameras have {} to {} frames: the first {} are used", s.folder.string(), s.frame_count, most, s.frame_count);
  if (s.meta_frames && *s.meta_frames != s.frame_count)
    spdlog::warn("{}: meta.json says {} frames, the cameras have {}", s.folder.string(), *s.meta_frames, s.frame_count);
}

void chooseFps(SequenceContents& s) {
  if (s.meta_fps) {
    s.fps = *s.meta_fps;
    return;
  }
  for (const CameraStreams& streams : s.streams)
    if (streams.frames->fps() > 0) {
      s.fps = streams.frames->fps();
      return;
    }
}

}  // namespace

// --- Sequence --------------------------------------------------------------------------------

Sequence Sequence::open(const fs::path& folder) {
  if (!fs::is_directory(folder)) throw Error(fmt::format("{}: no such folder", folder.string()));
  auto contents = std::make_unique<SequenceContents>();
  contents->folder = folder;
  try {
    if (fs::exists(folder / "intri.yml") || fs::exists(folder / "extri.yml")) {
      openEasyMocap(*contents);
    } else if (fs::is_directory(folder / "CALIB")) {
      openParsec(*contents);
    } else if (fs::is_directory(folder / "calibration")) {
      openPose2Sim(*contents);
    } else {
      throw Error(fmt::format("{}: not a sequence folder (looked for EasyMocap/pirouette intri.yml + extri.yml, PARSEC bodytrack "
                              "CALIB/CameraN.cal + CAMn/, Pose2Sim calibration/*.toml + videos/)",
                              folder.string()));
    }
    takeFrameSizes(*contents);
    countFrames(*contents);
    chooseFps(*contents);
  } catch (const fs::filesystem_error& e) {
    throw Error(e.what());
  } catch (const cv::Exception& e) {
    throw Error(fmt::format("{}: {}", folder.string(), e.err));
  }
  return Sequence(std::move(contents));
}

Sequence::Sequence(std::unique_ptr<detail::SequenceContents> contents) : contents_(std::move(contents)) {}
Sequence::Sequence(Sequence&&) noexcept = default;
Sequence& Sequence::operator=(Sequence&&) noexcept = default;
Sequence::~Sequence() = default;

const fs::path& Sequence::folder() const { return contents_->folder; }
const std::string& Sequence::layout() const { return contents_->layout; }
const std::vector<vision::Camera>& Sequence::cameras() const { return contents_->cameras; }
int Sequence::frameCount() const { return contents_->frame_count; }
double Sequence::fps() const { return contents_->fps; }
const std::optional<vision::CaptureVolume>& Sequence::captureVolume() const { return contents_->volume; }
bool Sequence::hasMasks() const { return contents_->has_masks; }
int Sequence::backgroundFrameCount() const { return contents_->background_count; }

namespace {

void requireIndex(int index, int count, const char* what) {
  if (index < 0 || index >= count) throw Error(fmt::format("{} {} asked for, the sequence has {}", what, index, count));
}

cv::Mat checkedSize(cv::Mat image, const vision::Camera& camera, const std::string& where) {
  if (image.cols != camera.width || image.rows != camera.height)
    throw Error(fmt::format("{}: the image is {}x{} but camera '{}' is {}x{}", where, image.cols, image.rows, camera.name, camera.width,
                            camera.height));
  return image;
}

}  // namespace

cv::Mat Sequence::image(int camera, int frame) const {
  requireIndex(camera, static_cast<int>(contents_->cameras.size()), "camera");
  requireIndex(frame, contents_->frame_count, "frame");
  const FrameSource& frames = *contents_->streams[camera].frames;
  return checkedSize(frames.read(frame), contents_->cameras[camera], frames.where(frame));
}

cv::Mat Sequence::mask(int camera, int frame) const {
  if (!contents_->has_masks) throw Error(fmt::format("{}: the sequence has no masks", contents_->folder.string()));
  requireIndex(camera, static_cast<int>(contents_->cameras.size()), "camera");
  requireIndex(frame, contents_->frame_count, "frame");
  const FrameSource& masks = *contents_->streams[camera].masks;
  cv::Mat binary;
  cv::compare(checkedSize(masks.read(frame), contents_->cameras[camera], masks.where(frame)), 0, binary, cv::CMP_NE);
  return binary;
}

cv::Mat Sequence::background(int camera, int index) const {
  requireIndex(camera, static_cast<int>(contents_->cameras.size()), "camera");
  requireIndex(index, contents_->background_count, "background frame");
  const FrameSource& backgrounds = *contents_->streams[camera].background;
  return checkedSize(backgrounds.read(index), contents_->cameras[camera], backgrounds.where(index));
}

// --- calibration parsers ---------------------------------------------------------------------

vision::Camera parseBouguetCalibration(std::string_view text, const std::string& source, std::string name) {
  constexpr std::size_t kNumbers = 25;
  std::vector<double> values;
  std::vector<int> lines;  // where each value was
  int line_number = 0;
  for (std::size_t start = 0; start < text.size();) {
    const std::size_t end = std::min(text.find('\n', start), text.size());
    std::string_view line = text.substr(start, end - start);
    start = end + 1;
    ++line_number;
    const std::size_t first = line.find_first_not_of(" \t\r\v\f");
    if (first == std::string_view::npos) continue;
    line = line.substr(first, line.find_last_not_of(" \t\r\v\f") - first + 1);
    if (values.size() == kNumbers) throw fileError(source, line_number, "more than 25 numbers (a Bouguet .cal file has 25, one per line)");
    double value = 0;
    const auto [parsed_end, error] = std::from_chars(line.data(), line.data() + line.size(), value);
    if (error != std::errc() || parsed_end != line.data() + line.size() || !std::isfinite(value))
      throw fileError(source, line_number, fmt::format("expected one finite number, found '{}'", shown(line)));
    values.push_back(value);
    lines.push_back(line_number);
  }
  if (values.size() < kNumbers)
    throw fileError(source, std::max(line_number, 1),
                    fmt::format("{} numbers, a Bouguet .cal file has 25 (fc, cc, alpha_c, kc, Rc_ext, Tc_ext, omc_ext)", values.size()));
  if (!(values[0] > 0)) throw fileError(source, lines[0], "the focal length fx must be positive");
  if (!(values[1] > 0)) throw fileError(source, lines[1], "the focal length fy must be positive");
  vision::Camera camera;
  camera.name = std::move(name);
  camera.K << values[0], values[4] * values[0], values[2], 0, values[1], values[3], 0, 0, 1;  // skew alpha_c is relative to fx
  std::copy(values.begin() + 5, values.begin() + 10, camera.distortion.begin());  // kc = k1 k2 p1 p2 k3, OpenCV's order
  camera.R = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(values.data() + 10);
  if ((camera.R * camera.R.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-6 || camera.R.determinant() < 0)
    throw fileError(source, lines[10], "Rc_ext (numbers 11 to 19) is not a rotation matrix");
  camera.t = Eigen::Vector3d(values[19], values[20], values[21]) / 1000.0;  // mm → m
  // omc_ext (numbers 23 to 25) is Rc_ext again as a Rodrigues vector: Rc_ext is used.
  return camera;
}

namespace {

// One camera's table of a Pose2Sim calibration; every error names the line of what is wrong.
class Pose2SimTable {
 public:
  Pose2SimTable(const toml::table& table, const std::string& name, const std::string& source)
      : table_(table), name_(name), source_(source) {}

  // At the line of `key`, or of the table when it has none.
  [[noreturn]] void fail(std::string_view key, const std::string& what) const {
    const toml::node* node = table_.get(key);
    failAt(node ? *node : table_, what);
  }

  // The numbers of the array `key`, which must have min_size..max_size of them.
  std::vector<double> numbers(std::string_view key, std::size_t min_size, std::size_t max_size) const {
    return numbersOf(required(key), key, min_size, max_size);
  }

  // The 3×3 array of arrays `key`.
  Eigen::Matrix3d matrix(std::string_view key) const {
    const toml::node& node = required(key);
    const toml::array* rows = node.as_array();
    if (!rows || rows->size() != 3) failAt(node, fmt::format("'{}' must be 3 rows of 3 numbers", key));
    Eigen::Matrix3d matrix;
    for (std::size_t r = 0; r < 3; ++r) {
      const std::vector<double> row = numbersOf(*rows->get(r), key, 3, 3);
      matrix.row(static_cast<int>(r)) << row[0], row[1], row[2];
    }
    return matrix;
  }

  bool flag(std::string_view key) const {
    const toml::node* node = table_.get(key);
    if (!node) return false;
    if (!node->is_boolean()) failAt(*node, fmt::format("'{}' must be true or false", key));
    return *node->value<bool>();
  }

 private:
  [[noreturn]] void failAt(const toml::node& node, const std::string& what) const {
    throw fileError(source_, std::max(1, static_cast<int>(node.source().begin.line)), fmt::format("camera '{}': {}", name_, what));
  }

  const toml::node& required(std::string_view key) const {
    const toml::node* node = table_.get(key);
    if (!node) failAt(table_, fmt::format("no '{}'", key));
    return *node;
  }

  std::vector<double> numbersOf(const toml::node& node, std::string_view key, std::size_t min_size, std::size_t max_size) const {
    const toml::array* array = node.as_array();
    const std::string expected = min_size == max_size ? std::to_string(min_size) : fmt::format("{} or {}", min_size, max_size);
    if (!array || array->size() < min_size || array->size() > max_size) failAt(node, fmt::format("'{}' must be {} numbers", key, expected));
    std::vector<double> values;
    for (const toml::node& element : *array) {
      const std::optional<double> value = element.value<double>();
      if (!value || !std::isfinite(*value)) failAt(element, fmt::format("'{}' must be {} finite numbers", key, expected));
      values.push_back(*value);
    }
    return values;
  }

  const toml::table& table_;
  const std::string& name_;
  const std::string& source_;
};

vision::Camera pose2SimCamera(const toml::table& table, const std::string& name, const std::string& source) {
  const Pose2SimTable fields(table, name, source);
  if (fields.flag("fisheye")) fields.fail("fisheye", "fisheye cameras are not supported (OpenCV's pinhole model only)");
  vision::Camera camera;
  camera.name = name;
  camera.K = fields.matrix("matrix");
  if (!(camera.K(0, 0) > 0 && camera.K(1, 1) > 0) || camera.K(1, 0) != 0 || camera.K.row(2) != Eigen::RowVector3d(0, 0, 1))
    fields.fail("matrix", "'matrix' must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with positive focal lengths");
  const std::vector<double> distortion = fields.numbers("distortions", 4, 5);  // k1 k2 p1 p2 [k3]
  std::copy(distortion.begin(), distortion.end(), camera.distortion.begin());
  const std::vector<double> rotation = fields.numbers("rotation", 3, 3);  // Rodrigues, world → camera
  cv::Mat R;
  cv::Rodrigues(cv::Vec3d(rotation[0], rotation[1], rotation[2]), R);
  cv::cv2eigen(R, camera.R);
  if (!camera.R.allFinite()) fields.fail("rotation", "'rotation' is not a rotation (Rodrigues vector)");
  const std::vector<double> translation = fields.numbers("translation", 3, 3);  // metres
  camera.t = Eigen::Vector3d(translation[0], translation[1], translation[2]);
  const std::vector<double> size = fields.numbers("size", 2, 2);
  for (double pixels : size)
    if (!(pixels >= 1 && pixels <= 65536 && pixels == std::floor(pixels)))
      fields.fail("size", "'size' must be [width, height] in whole pixels");
  camera.width = static_cast<int>(size[0]);
  camera.height = static_cast<int>(size[1]);
  return camera;
}

}  // namespace

std::vector<vision::Camera> parsePose2SimCalibration(std::string_view text, const std::string& source) {
  toml::table root;
  try {
    root = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    throw fileError(source, std::max(1, static_cast<int>(e.source().begin.line)), std::string(e.description()));
  }
  // toml++ keeps tables sorted by name; Pose2Sim takes them in the file's order.
  std::vector<std::pair<int, std::string>> tables;
  for (const auto& [key, node] : root)
    if (node.is_table() && key.str() != "metadata") tables.emplace_back(static_cast<int>(node.source().begin.line), std::string(key.str()));
  std::sort(tables.begin(), tables.end());
  if (tables.empty()) throw Error(fmt::format("{}: no camera tables", source));
  std::vector<vision::Camera> cameras;
  for (const auto& [line, name] : tables) cameras.push_back(pose2SimCamera(*root[name].as_table(), name, source));
  return cameras;
}

}  // namespace pirouette::io
