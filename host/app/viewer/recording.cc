#include "app/viewer/recording.h"

#include <filesystem>
#include <fstream>

#include <fmt/format.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include "body/kinematics.h"
#include "core/error.h"
#include "core/text_lines.h"
#include "io/report.h"
#include "vision/draw.h"

namespace pirouette::viewer {
namespace fs = std::filesystem;
namespace {

Eigen::Vector3d vector3(const nlohmann::json& j) { return {j.at(0).get<double>(), j.at(1).get<double>(), j.at(2).get<double>()}; }

// The subject's proportions a run tracked with: run.json's "subject" segments, else those of
// the sequence's meta.json, else the built-in body model.
body::BodyModel subjectOf(const fs::path& track, const io::Sequence& sequence) {
  body::BodyModel subject = body::BodyModel::builtin();
  for (const fs::path& file : {track.empty() ? fs::path() : track / "run.json", sequence.folder() / "meta.json"}) {
    if (file.empty() || !fs::exists(file)) continue;
    try {
      const nlohmann::json json = nlohmann::json::parse(readTextFile(file));
      if (!json.contains("subject") || !json.at("subject").contains("segments")) continue;
      for (const nlohmann::json& segment : json.at("subject").at("segments")) {
        const std::string name = segment.at("name").get<std::string>();
        const int s = subject.findSegment(name);
        if (s < 0) throw Error(fmt::format("{}: subject segment '{}' is not in the body model", file.string(), name));
        subject.setSegmentGeometry(s, vector3(segment.at("joint_offset")), vector3(segment.at("bone")));
      }
      return subject;
    } catch (const nlohmann::json::exception& e) {
      throw Error(fmt::format("{}: {}", file.string(), e.what()));
    }
  }
  return subject;
}

std::vector<Eigen::Vector3d> jointsOf(const io::JointTable& table, int frame, const std::vector<std::string>& names) {
  const auto it = table.frames.find(frame);
  if (it == table.frames.end()) return {};
  std::vector<Eigen::Vector3d> joints;
  for (const std::string& name : names) {
    const auto joint = it->second.find(name);
    // A joint the table lacks goes far below the floor: behind no camera, drawn nowhere useful,
    // so mark the whole frame as without joints instead.
    if (joint == it->second.end()) return {};
    joints.push_back(joint->second);
  }
  return joints;
}

}  // namespace

Recording::~Recording() = default;

Recording::Recording(const RecordingOptions& options, std::unique_ptr<carve::VoxelCarver> carver)
    : options_(options), sequence_(io::Sequence::open(options.sequence)), carver_(std::move(carver)) {
  const fs::path track_dir = options.track;
  if (!track_dir.empty()) {
    if (!fs::is_directory(track_dir)) throw Error(fmt::format("{}: not a folder (expected a `pirouette track` output)", options.track));
    if (!fs::exists(track_dir / "track.jsonl"))
      throw Error(fmt::format("{}: no track.jsonl (not a `pirouette track` output)", options.track));
  }
  subject_ = subjectOf(track_dir, sequence_);
  info_.cameras = sequence_.cameras();
  info_.frames = sequence_.frameCount();
  info_.fps = sequence_.fps();
  info_.title = fs::absolute(sequence_.folder()).lexically_normal().filename().string();
  if (info_.title.empty()) info_.title = fs::absolute(sequence_.folder()).lexically_normal().parent_path().filename().string();

  const fs::path truth_path = sequence_.folder() / "groundtruth" / "joints3d.csv";
  if (fs::exists(truth_path)) truth_ = io::readJoints(truth_path);

  if (!track_dir.empty()) {
    std::vector<io::TrackFrame> frames = io::readTrack(track_dir / "track.jsonl");
    int outside = 0;
    for (io::TrackFrame& frame : frames) {
      if (frame.frame >= info_.frames) {
        ++outside;
        continue;
      }
      timeline_.tracked_frames.push_back(frame.frame);
      if (frame.lost) timeline_.lost_frames.push_back(frame.frame);
      track_.emplace(frame.frame, std::move(frame));
    }
    if (outside > 0) spdlog::warn("{}: {} tracked frame(s) beyond the sequence's {} frames: not shown", options.track, outside, info_.frames);
  }
  // Joint names: the track's (run.json lists them), else the ground truth's.
  if (!track_dir.empty() && fs::exists(track_dir / "run.json")) {
    try {
      const nlohmann::json run = nlohmann::json::parse(readTextFile(track_dir / "run.json"));
      if (run.contains("joints")) info_.joint_names = run.at("joints").get<std::vector<std::string>>();
      if (run.contains("fps") && run.at("fps").is_number() && run.at("fps").get<double>() > 0) info_.fps = run.at("fps").get<double>();
    } catch (const nlohmann::json::exception& e) {
      throw Error(fmt::format("{}: {}", (track_dir / "run.json").string(), e.what()));
    }
  }
  if (info_.joint_names.empty() && !track_.empty()) {
    // No run.json: the order of track.jsonl's first line, which readTrack kept for every frame.
    const std::string text = readTextFile(track_dir / "track.jsonl");
    const std::size_t start = text.find_first_not_of(" \t\r\n");
    const auto first = nlohmann::ordered_json::parse(text.substr(start, text.find('\n', start) - start));
    for (const auto& [name, value] : first.at("joints").items()) info_.joint_names.push_back(name);
  }
  if (info_.joint_names.empty()) info_.joint_names = truth_.names;
  for (const auto& [number, frame] : track_)
    if (frame.joints.size() != info_.joint_names.size())
      throw Error(fmt::format("{}: frame {} has {} joints, run.json names {}", (track_dir / "track.jsonl").string(), number,
                              frame.joints.size(), info_.joint_names.size()));
  info_.bones = vision::skeletonBones(subject_, info_.joint_names);

  if (!track_dir.empty() && fs::exists(track_dir / "appearance.txt"))
    appearance_ = vision::AppearanceModel::load(track_dir / "appearance.txt", subject_);

  if (!track_.empty() && !truth_.frames.empty() && fs::exists(track_dir / "joints3d.csv")) {
    try {
      const io::Evaluation evaluation = io::evaluateRun(track_dir, sequence_.folder());
      timeline_.error_frames = evaluation.frames;
      timeline_.max_mm = evaluation.max_mm;
      timeline_.mean_mm = evaluation.mean_mm;
    } catch (const Error& e) {
      spdlog::warn("no error curve: {}", e.what());
    }
  }

  // The volume carve::observe carves (the observation itself waits for the first hull).
  if (sequence_.captureVolume()) {
    info_.volume = *sequence_.captureVolume();
  } else {
    try {
      info_.volume = vision::jointlySeenVolume(info_.cameras);
    } catch (const Error&) {
      info_.volume = {Eigen::Vector3d(-2, -2, 0), Eigen::Vector3d(2, 2, 2.2)};
    }
  }
}

int Recording::firstFrame() const { return track_.empty() ? 0 : track_.begin()->first; }

std::vector<int> Recording::frames() const {
  if (!track_.empty()) return timeline_.tracked_frames;
  std::vector<int> all(info_.frames);
  for (int f = 0; f < info_.frames; ++f) all[f] = f;
  return all;
}

FrameData Recording::frame(int frame, bool voxels) {
  if (frame < 0 || frame >= info_.frames)
    throw Error(fmt::format("frame {} is outside the sequence: it has {} frames (0..{})", frame, info_.frames, info_.frames - 1));
  FrameData data;
  data.frame = frame;
  for (int c = 0; c < static_cast<int>(info_.cameras.size()); ++c) data.images.push_back(sequence_.image(c, frame));
  data.truth = jointsOf(truth_, frame, info_.joint_names);
  std::vector<std::string> status;
  if (const auto it = track_.find(frame); it != track_.end()) {
    data.tracked = it->second.joints;
    if (appearance_) data.blobs = appearance_->place(body::forwardKinematics(subject_, it->second.pose));
    data.observed = it->second.observed;
    if (it->second.lost) status.push_back("LOST");
    if (it->second.recovered) status.push_back("recovered");
  } else if (!track_.empty()) {
    status.push_back("not tracked");
  }
  for (std::size_t i = 0; i < timeline_.error_frames.size(); ++i)
    if (timeline_.error_frames[i] == frame)
      status.push_back(fmt::format("error max {:.0f} mm mean {:.0f} mm", timeline_.max_mm[i], timeline_.mean_mm[i]));
  for (const std::string& s : status) data.status += (data.status.empty() ? "" : "  ") + s;
  if (voxels && carver_) {
    if (!observation_) {
      observation_ = carve::observe(sequence_, options_.voxel, carve::parseForegroundSource(options_.foreground));
      hull_.emplace(*carver_, sequence_.cameras(), *observation_);
    }
    const carve::CarveResult hull = hull_->carveFrame(sequence_, frame);
    data.voxel_size = observation_->grid.voxel;
    for (const carve::Voxel& v : hull.voxels) {
      data.voxels.push_back(observation_->grid.centre(v.cell).cast<float>());
      data.voxel_colours.push_back(Eigen::Vector3f(v.colour & 255, (v.colour >> 8) & 255, (v.colour >> 16) & 255) / 255.0f);
    }
  }
  return data;
}

}  // namespace pirouette::viewer
