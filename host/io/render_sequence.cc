#include "io/render_sequence.h"

#include <atomic>
#include <cmath>
#include <fstream>
#include <unistd.h>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "body/kinematics.h"
#include "core/error.h"
#include "core/parallel.h"
#include "core/timer.h"

namespace pirouette::io {
namespace fs = std::filesystem;

std::vector<std::pair<std::string, body::ModelPoint>> groundTruthPoints(const body::BodyModel& model) {
  const auto& segments = model.segments();
  std::vector<bool> has_child(segments.size(), false);
  for (const body::Segment& segment : segments)
    if (segment.parent >= 0) has_child[segment.parent] = true;
  std::vector<std::pair<std::string, body::ModelPoint>> points;
  for (std::size_t s = 0; s < segments.size(); ++s) points.push_back({segments[s].name, {static_cast<int>(s), false}});
  for (std::size_t s = 0; s < segments.size(); ++s)
    if (!has_child[s]) points.push_back({segments[s].name + ".end", {static_cast<int>(s), true}});
  return points;
}

CaptureVolume captureVolume(const body::BodyModel& subject, const std::vector<Eigen::VectorXd>& poses) {
  CaptureVolume volume{Eigen::Vector3d::Constant(1e300), Eigen::Vector3d::Constant(-1e300)};
  const auto points = groundTruthPoints(subject);
  for (const Eigen::VectorXd& pose : poses) {
    const auto frames = body::forwardKinematics(subject, pose);
    for (const auto& [name, point] : points) {
      const Eigen::Vector3d p = body::pointPosition(frames, point);
      volume.min = volume.min.cwiseMin(p);
      volume.max = volume.max.cwiseMax(p);
    }
  }
  volume.min.head<2>() -= Eigen::Vector2d::Constant(0.3);
  volume.max.head<2>() += Eigen::Vector2d::Constant(0.3);
  volume.min.z() = 0.0;
  volume.max.z() = std::max(2.2, volume.max.z() + 0.2);
  return volume;
}

namespace {

constexpr int kMaxPixels = 4096 * 4096;

fs::path imagePath(const fs::path& root, const std::string& kind, const std::string& camera, int index,
                   const std::string& format) {
  return root / kind / camera / fmt::format("{:06d}.{}", index, format);
}

void writeImage(const fs::path& path, const cv::Mat& image, const std::string& format) {
  std::vector<int> params;  // BMP has none
  if (format == "png") params = {cv::IMWRITE_PNG_COMPRESSION, 1};
  if (format == "jpg") params = {cv::IMWRITE_JPEG_QUALITY, 95};
  if (!cv::imwrite(path.string(), image, params)) throw Error(fmt::format("{}: cannot write", path.string()));
}

// The poses of the sub-frames averaged for motion blur: a shutter open for half a frame,
// centred on the frame, poses interpolated linearly between frames (angles are continuous).
std::vector<Eigen::VectorXd> subframePoses(const std::vector<Eigen::VectorXd>& poses, int frame, int samples) {
  if (samples <= 1) return {poses[frame]};
  std::vector<Eigen::VectorXd> result;
  const int last = static_cast<int>(poses.size()) - 1;
  for (int s = 0; s < samples; ++s) {
    const double time = frame + 0.5 * ((s + 0.5) / samples - 0.5);
    const int before = std::clamp(static_cast<int>(std::floor(time)), 0, last);
    const int after = std::min(before + 1, last);
    const double blend = std::clamp(time - before, 0.0, 1.0);
    result.push_back((1.0 - blend) * poses[before] + blend * poses[after]);
  }
  return result;
}

void writeGroundTruth(const fs::path& root, const Performance& performance) {
  const auto points = groundTruthPoints(performance.subject);
  std::ofstream joints(root / "groundtruth" / "joints3d.csv");
  joints << "frame,joint,x,y,z\n";
  std::ofstream poses(root / "groundtruth" / "poses.csv");
  poses << "frame";
  for (int i = 0; i < performance.subject.poseSize(); ++i) poses << ',' << performance.subject.poseName(i);
  poses << '\n';
  for (std::size_t f = 0; f < performance.poses.size(); ++f) {
    const auto frames = body::forwardKinematics(performance.subject, performance.poses[f]);
    for (const auto& [name, point] : points) {
      const Eigen::Vector3d p = body::pointPosition(frames, point);
      joints << fmt::format("{},{},{:.6f},{:.6f},{:.6f}\n", f, name, p.x(), p.y(), p.z());
    }
    poses << f;
    for (int i = 0; i < performance.poses[f].size(); ++i) poses << fmt::format(",{:.8g}", performance.poses[f][i]);
    poses << '\n';
  }
  if (!joints || !poses) throw Error(fmt::format("{}: cannot write the ground truth", (root / "groundtruth").string()));
}

nlohmann::json metadata(const Performance& performance, const RenderOptions& options, const std::vector<vision::Camera>& cameras,
                        const CaptureVolume& volume) {
  nlohmann::json segments = nlohmann::json::array();
  for (const body::Segment& segment : performance.subject.segments()) {
    const auto& parent = performance.subject.segments();
    segments.push_back({{"name", segment.name},
                        {"parent", segment.parent < 0 ? "" : parent[segment.parent].name},
                        {"joint_offset", {segment.joint_offset.x(), segment.joint_offset.y(), segment.joint_offset.z()}},
                        {"bone", {segment.bone.x(), segment.bone.y(), segment.bone.z()}}});
  }
  nlohmann::json names = nlohmann::json::array();
  for (const vision::Camera& camera : cameras) names.push_back(camera.name);
  nlohmann::json points = nlohmann::json::array();
  for (const auto& [name, point] : groundTruthPoints(performance.subject)) points.push_back(name);
  return {{"format", "pirouette-sequence 1"},
          {"fps", performance.fps},
          {"frames", performance.poses.size()},
          {"cameras", names},
          {"image_format", options.image_format},
          {"capture_volume", {volume.min.x(), volume.min.y(), volume.min.z(), volume.max.x(), volume.max.y(), volume.max.z()}},
          {"background_frames", options.background_frames},
          {"subject", {{"model", "pirouette default body, subject proportions"}, {"segments", segments}}},
          {"groundtruth",
           {{"joints3d", "groundtruth/joints3d.csv"}, {"poses", "groundtruth/poses.csv"}, {"masks", "groundtruth/masks/<cam>/"},
            {"points", points}}},
          {"provenance",
           {{"generator", fmt::format("pirouette {} render", PIROUETTE_VERSION)},
            {"source", performance.source},
            {"rig", options.rig},
            {"seed", options.studio.seed},
            {"noise_sigma", options.studio.noise_sigma},
            {"flicker", options.studio.flicker},
            {"motion_blur_samples", options.studio.motion_blur_samples}}}};
}

// Up to three frames (first, middle, last) × every camera, the ground-truth skeleton drawn on.
cv::Mat contactSheet(const fs::path& root, const Performance& performance, const std::vector<vision::Camera>& cameras,
                     const std::string& format) {
  const int frames = static_cast<int>(performance.poses.size());
  std::vector<int> shown{0};
  if (frames > 2) shown.push_back(frames / 2);
  if (frames > 1) shown.push_back(frames - 1);
  const int tile_w = cameras.front().width, tile_h = cameras.front().height;
  cv::Mat sheet(tile_h * static_cast<int>(shown.size()), tile_w * static_cast<int>(cameras.size()), CV_8UC3, cv::Scalar(0, 0, 0));
  const auto& segments = performance.subject.segments();
  for (std::size_t row = 0; row < shown.size(); ++row) {
    const auto frames_fk = body::forwardKinematics(performance.subject, performance.poses[shown[row]]);
    for (std::size_t col = 0; col < cameras.size(); ++col) {
      const vision::Camera& camera = cameras[col];
      cv::Mat tile = cv::imread(imagePath(root, "images", camera.name, shown[row], format).string());
      if (tile.empty()) continue;
      cv::resize(tile, tile, {tile_w, tile_h});
      auto pixel = [&](const Eigen::Vector3d& world) {
        const auto p = camera.project(world);
        const double sx = double(tile_w) / camera.width, sy = double(tile_h) / camera.height;
        return p ? cv::Point(static_cast<int>(std::lround(p->x() * sx)), static_cast<int>(std::lround(p->y() * sy))) : cv::Point(-1, -1);
      };
      // The ground-truth skeleton, half transparent so the subject stays visible under it.
      cv::Mat skeleton = tile.clone();
      for (std::size_t s = 0; s < segments.size(); ++s) {
        const cv::Point from = pixel(frames_fk[s].joint);
        const bool leaf = std::none_of(segments.begin(), segments.end(), [&](const body::Segment& other) { return other.parent == int(s); });
        if (leaf) cv::line(skeleton, from, pixel(frames_fk[s].end), cv::Scalar(0, 255, 0), 1, cv::LINE_AA);
        if (segments[s].parent >= 0) cv::line(skeleton, from, pixel(frames_fk[segments[s].parent].joint), cv::Scalar(0, 255, 0), 1, cv::LINE_AA);
      }
      cv::addWeighted(tile, 0.5, skeleton, 0.5, 0.0, tile);
      cv::putText(tile, fmt::format("{} frame {}", camera.name, shown[row]), {4, 14}, cv::FONT_HERSHEY_SIMPLEX, 0.4,
                  cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
      tile.copyTo(sheet(cv::Rect(static_cast<int>(col) * tile_w, static_cast<int>(row) * tile_h, tile_w, tile_h)));
    }
  }
  return sheet;
}

void checkOptions(const Performance& performance, const RenderOptions& options) {
  if (performance.poses.empty()) throw Error("nothing to render: the take has no frames");
  if (options.image_format != "png" && options.image_format != "jpg" && options.image_format != "bmp")
    throw Error("image format is png, jpg or bmp");
  if (options.width && options.height) {
    const long long pixels = static_cast<long long>(*options.width) * *options.height;
    if (*options.width < 16 || *options.height < 16 || pixels > kMaxPixels)
      throw Error(fmt::format("image size {}x{} is not 16x16 .. {} pixels", *options.width, *options.height, kMaxPixels));
  }
  if (options.background_frames < 1 || options.background_frames > 1000) throw Error("background frames are 1..1000");
  if (options.studio.motion_blur_samples < 1 || options.studio.motion_blur_samples > 64) throw Error("motion blur samples are 1..64");
  if (!(options.studio.noise_sigma >= 0 && options.studio.noise_sigma <= 64)) throw Error("noise sigma is 0..64 grey levels");
  if (!(options.studio.flicker >= 0 && options.studio.flicker < 1)) throw Error("flicker is 0..1");
}

// A fresh sibling folder to render into; a stale one from an interrupted run is replaced.
fs::path stagingFolder(const fs::path& out, const RenderOptions& options) {
  checkOutputFolder(out, options.force);
  std::error_code error;
  const fs::path absolute = fs::absolute(out).lexically_normal();
  const fs::path name = absolute.has_filename() ? absolute.filename() : absolute.parent_path().filename();
  const fs::path parent = absolute.has_filename() ? absolute.parent_path() : absolute.parent_path().parent_path();
  const fs::path staging = parent / fmt::format(".{}.partial-{}", name.string(), ::getpid());
  fs::remove_all(staging);
  fs::create_directories(staging, error);
  if (error) throw Error(fmt::format("{}: cannot create ({})", staging.string(), error.message()));
  return staging;
}

}  // namespace

void checkOutputFolder(const fs::path& out, bool force) {
  std::error_code error;
  if (!fs::exists(out, error)) return;
  if (!fs::is_directory(out)) throw Error(fmt::format("{}: exists and is not a folder", out.string()));
  if (!fs::is_empty(out) && !force) throw Error(fmt::format("{}: exists and is not empty (use --force to replace it)", out.string()));
}

RenderSummary renderSequence(const Performance& performance, const RenderOptions& options, const fs::path& out) {
  const Stopwatch watch;
  checkOptions(performance, options);
  Rig rig = Rig::load(options.rig);
  if (options.width) rig.width = *options.width;
  if (options.height) rig.height = *options.height;
  const int camera_count = options.cameras > 0 ? options.cameras : static_cast<int>(rig.cameras.size());
  const CaptureVolume volume = captureVolume(performance.subject, performance.poses);
  const std::vector<vision::Camera> cameras = fitRig(rig, volume, camera_count);
  const fs::path staging = stagingFolder(out, options);
  try {
    const Studio studio(performance.subject, SubjectSurface::builtin(performance.subject), cameras, options.studio);
    for (const vision::Camera& camera : cameras)
      for (const char* kind : {"images", "background", "groundtruth/masks"}) fs::create_directories(staging / kind / camera.name);
    writeCalibration(staging, cameras);
    writeGroundTruth(staging, performance);

    const int frames = static_cast<int>(performance.poses.size());
    const long long total = static_cast<long long>(frames + options.background_frames) * camera_count;
    long long done = 0;
    // Work in batches of frames so every image of a batch renders in parallel and progress
    // is reported from this thread.
    constexpr int kBatchFrames = 4;
    for (int first = 0; first < frames + options.background_frames; first += kBatchFrames) {
      const int count = std::min(kBatchFrames, frames + options.background_frames - first);
      parallelFor(static_cast<std::size_t>(count) * camera_count, [&](std::size_t begin, std::size_t end) {
        for (std::size_t item = begin; item < end; ++item) {
          const int index = first + static_cast<int>(item) / camera_count, camera = static_cast<int>(item) % camera_count;
          const std::string& name = cameras[camera].name;
          if (index < frames) {
            cv::Mat mask;
            const cv::Mat image = studio.renderFrame(camera, index, subframePoses(performance.poses, index, options.studio.motion_blur_samples), &mask);
            writeImage(imagePath(staging, "images", name, index, options.image_format), image, options.image_format);
            writeImage(imagePath(staging, "groundtruth/masks", name, index, "png"), mask, "png");
          } else {
            const int background = index - frames;
            // Noise and flicker of background frames are drawn apart from the sequence's.
            const cv::Mat image = studio.renderBackground(camera, -1 - background);
            writeImage(imagePath(staging, "background", name, background, options.image_format), image, options.image_format);
          }
        }
      }, 1);
      done += static_cast<long long>(count) * camera_count;
      if (options.progress) options.progress(done, total);
    }
    std::ofstream(staging / "meta.json") << metadata(performance, options, cameras, volume).dump(2) << '\n';
    writeImage(staging / "preview.png", contactSheet(staging, performance, cameras, options.image_format), "png");
    if (fs::exists(out)) fs::remove_all(out);
    fs::rename(staging, out);
  } catch (...) {
    std::error_code ignored;
    fs::remove_all(staging, ignored);
    throw;
  }
  RenderSummary summary;
  summary.frames = static_cast<int>(performance.poses.size());
  summary.cameras = camera_count;
  summary.width = rig.width;
  summary.height = rig.height;
  summary.volume = volume;
  summary.seconds = watch.seconds();
  return summary;
}

}  // namespace pirouette::io
