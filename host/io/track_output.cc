#include "io/track_output.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <functional>
#include <string_view>
#include <type_traits>
#include <unistd.h>

#include <fmt/format.h>

#include "body/bvh.h"
#include "body/retarget.h"
#include "core/error.h"
#include "core/text_lines.h"
#include "io/render_sequence.h"
#include "io/trc.h"

namespace pirouette::io {
namespace fs = std::filesystem;
namespace {

// ordered_json keeps the fields in the order written: the struct's, and the joints' own.
using Json = nlohmann::ordered_json;

constexpr const char* kJointsHeader = "frame,joint,x,y,z";
// Everything a track run and `pirouette eval` write: what `force` replaces.
constexpr const char* kRunFiles[] = {"track.jsonl", "joints3d.csv", "poses.bvh", "poses.trc", "run.json",
                                     "report.json", "error.svg",    "error.png"};

std::ofstream openForWriting(const fs::path& path) {
  std::ofstream file(path, std::ios::binary | std::ios::trunc);
  if (!file) throw Error(fmt::format("{}: cannot write", path.string()));
  return file;
}

// At most 40 characters of what a file holds, control characters escaped, so an error
// message stays one short line whatever the file holds.
std::string shown(std::string text) {
  constexpr std::size_t kMax = 40;
  return text.size() > kMax ? text.substr(0, kMax - 3) + "..." : text;
}
// Containers by their size only: dumping them would recurse as deep as the file nests.
std::string shown(const Json& value) {
  if (value.is_array()) return fmt::format("an array of {}", value.size());
  if (value.is_object()) return fmt::format("an object of {}", value.size());
  return shown(value.dump(-1, ' ', false, Json::error_handler_t::replace));
}
std::string inQuotes(std::string_view text) { return shown(Json(text)); }

// Calls `line_fn(line, number)` for every line (1-based, '\r' of CRLF dropped).
void forEachLine(std::string_view text, const std::function<void(std::string_view, int)>& line_fn) {
  int number = 0;
  while (!text.empty()) {
    const std::size_t end = text.find('\n');
    std::string_view line = text.substr(0, end);
    text = end == std::string_view::npos ? std::string_view() : text.substr(end + 1);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    line_fn(line, ++number);
  }
}

bool isBlank(std::string_view line) { return line.find_first_not_of(" \t") == std::string_view::npos; }

Json frameJson(const TrackFrame& frame, const std::vector<std::string>& names) {
  Json joints = Json::object();
  for (std::size_t i = 0; i < names.size(); ++i) joints[names[i]] = {frame.joints[i].x(), frame.joints[i].y(), frame.joints[i].z()};
  Json timings = Json::object();
  for (const StageTiming& timing : frame.timings) timings[timing.name] = timing.ms;
  Json line = {{"frame", frame.frame},
          {"pose", std::vector<double>(frame.pose.data(), frame.pose.data() + frame.pose.size())},
          {"joints", joints},
          {"cluster", frame.cluster},
          {"vlmm_state", frame.vlmm_state},
          {"log_likelihood", frame.log_likelihood},  // NaN is written as null
          {"fit_gain", frame.fit_gain},
          {"divergence", frame.divergence},
          {"lost", frame.lost},
          {"recovered", frame.recovered},
          {"effective_particles", frame.effective_particles},
          {"particle_evaluations", frame.particle_evaluations},
          {"voxels", frame.voxels},
          {"timings", timings},
          {"frame_ms", frame.frame_ms}};
  if (!frame.observed.empty()) {
    Json blobs = Json::array();
    for (const ColourBlob& blob : frame.observed) {
      const Eigen::Matrix3d& c = blob.shape.cov;
      const Eigen::Vector3d& m = blob.shape.mean;
      const Eigen::Vector3d& colour = blob.colour_mean;
      blobs.push_back({{"weight", blob.weight},
                       {"mean", {m.x(), m.y(), m.z()}},
                       {"cov", {c(0, 0), c(0, 1), c(0, 2), c(1, 1), c(1, 2), c(2, 2)}},
                       {"colour", {colour.x(), colour.y(), colour.z()}}});
    }
    line["blobs"] = std::move(blobs);
  }
  return line;
}

Json segmentsJson(const body::BodyModel& model) {
  Json segments = Json::array();
  for (const body::Segment& segment : model.segments()) {
    const Eigen::Vector3d& offset = segment.joint_offset;
    segments.push_back({{"name", segment.name},
                        {"parent", segment.parent < 0 ? "" : model.segments()[segment.parent].name},
                        {"joint_offset", {offset.x(), offset.y(), offset.z()}},
                        {"bone", {segment.bone.x(), segment.bone.y(), segment.bone.z()}}});
  }
  return segments;
}

// ---- reading track.jsonl ----------------------------------------------------------------

// Where a value came from, to say so when it is wrong.
struct Place {
  const std::string& source;
  int line;
  [[noreturn]] void fail(const std::string& what) const { throw fileError(source, line, what); }
};

const Json* find(const Json& object, const char* key) {
  const auto it = object.find(key);
  return it == object.end() ? nullptr : &*it;
}

const Json& required(const Json& object, const char* key, const Place& at) {
  const Json* value = find(object, key);
  if (!value) at.fail(fmt::format("no '{}'", key));
  return *value;
}

// A number, or null for "not measured".
double number(const Json& value, const std::string& what, const Place& at) {
  if (value.is_null()) return std::numeric_limits<double>::quiet_NaN();
  if (!value.is_number()) at.fail(fmt::format("{} is not a number: {}", what, shown(value)));
  return value.get<double>();
}

double optionalNumber(const Json& object, const char* key, const Place& at) {
  const Json* value = find(object, key);
  return value ? number(*value, fmt::format("'{}'", key), at) : std::numeric_limits<double>::quiet_NaN();
}

template <typename T>
T integer(const Json& value, const char* key, const Place& at) {
  const auto out_of_range = [&] { at.fail(fmt::format("'{}' is out of range: {}", key, shown(value))); };
  if (!value.is_number_integer()) at.fail(fmt::format("'{}' is not an integer: {}", key, shown(value)));
  if (value.is_number_unsigned()) {
    const auto u = value.get<std::uint64_t>();
    if (u > static_cast<std::uint64_t>(std::numeric_limits<T>::max())) out_of_range();
    return static_cast<T>(u);
  }
  const auto i = value.get<std::int64_t>();
  if (i < std::numeric_limits<T>::min() || i > std::numeric_limits<T>::max()) out_of_range();
  return static_cast<T>(i);
}

template <typename T>
T optionalInteger(const Json& object, const char* key, T fallback, const Place& at) {
  const Json* value = find(object, key);
  return value ? integer<T>(*value, key, at) : fallback;
}

bool optionalFlag(const Json& object, const char* key, const Place& at) {
  const Json* value = find(object, key);
  if (!value) return false;
  if (!value->is_boolean()) at.fail(fmt::format("'{}' is not true or false: {}", key, shown(*value)));
  return value->get<bool>();
}

Eigen::VectorXd poseOf(const Json& object, const Place& at) {
  const Json& pose = required(object, "pose", at);
  if (!pose.is_array()) at.fail("'pose' is not an array");
  Eigen::VectorXd result(static_cast<Eigen::Index>(pose.size()));
  for (std::size_t i = 0; i < pose.size(); ++i) {
    if (!pose[i].is_number()) at.fail(fmt::format("'pose'[{}] is not a number: {}", i, shown(pose[i])));
    result[static_cast<Eigen::Index>(i)] = pose[i].get<double>();
  }
  return result;
}

Eigen::Vector3d pointOf(const Json& value, const std::string& name, const Place& at) {
  if (!value.is_array() || value.size() != 3 || !value[0].is_number() || !value[1].is_number() || !value[2].is_number())
    at.fail(fmt::format("joint {} is not [x, y, z]: {}", inQuotes(name), shown(value)));
  return {value[0].get<double>(), value[1].get<double>(), value[2].get<double>()};
}

// The joints in `names` order; an empty `names` is filled from this line (the first one).
std::vector<Eigen::Vector3d> jointsOf(const Json& object, std::vector<std::string>& names, const Place& at) {
  const Json& joints = required(object, "joints", at);
  if (!joints.is_object()) at.fail("'joints' is not an object {name: [x, y, z]}");
  if (names.empty()) {
    if (joints.empty()) at.fail("'joints' is empty");
    for (const auto& [name, value] : joints.items()) names.push_back(name);
  }
  for (const auto& [name, value] : joints.items())
    if (std::find(names.begin(), names.end(), name) == names.end()) at.fail(fmt::format("joint {} is not in the first line", inQuotes(name)));
  std::vector<Eigen::Vector3d> result;
  for (const std::string& name : names) {
    const Json* value = find(joints, name.c_str());
    if (!value) at.fail(fmt::format("joint {} is missing (the first line has it)", inQuotes(name)));
    result.push_back(pointOf(*value, name, at));
  }
  return result;
}

std::vector<StageTiming> timingsOf(const Json& object, const Place& at) {
  const Json* timings = find(object, "timings");
  if (!timings || timings->is_null()) return {};
  if (!timings->is_object()) at.fail("'timings' is not an object {stage: ms}");
  std::vector<StageTiming> result;
  for (const auto& [stage, ms] : timings->items()) result.push_back({stage, number(ms, "timing " + inQuotes(stage), at)});
  return result;
}

std::vector<double> numbers(const Json& value, std::size_t count, const std::string& what, const Place& at) {
  if (!value.is_array() || value.size() != count) at.fail(fmt::format("{} is not {} numbers: {}", what, count, shown(value)));
  std::vector<double> result;
  for (const Json& v : value) {
    if (!v.is_number()) at.fail(fmt::format("{} is not {} numbers: {}", what, count, shown(value)));
    result.push_back(v.get<double>());
  }
  return result;
}

std::vector<ColourBlob> blobsOf(const Json& object, const Place& at) {
  const Json* blobs = find(object, "blobs");
  if (!blobs || blobs->is_null()) return {};
  if (!blobs->is_array()) at.fail("'blobs' is not an array");
  std::vector<ColourBlob> result;
  for (std::size_t i = 0; i < blobs->size(); ++i) {
    const Json& blob = (*blobs)[i];
    const std::string what = fmt::format("'blobs'[{}]", i);
    if (!blob.is_object()) at.fail(what + " is not an object");
    ColourBlob out;
    out.weight = number(required(blob, "weight", at), what + " weight", at);
    const auto m = numbers(required(blob, "mean", at), 3, what + " mean", at);
    const auto c = numbers(required(blob, "cov", at), 6, what + " cov", at);
    const auto colour = numbers(required(blob, "colour", at), 3, what + " colour", at);
    out.shape.mean = Eigen::Vector3d(m[0], m[1], m[2]);
    out.shape.cov << c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5];
    out.colour_mean = Eigen::Vector3d(colour[0], colour[1], colour[2]);
    result.push_back(out);
  }
  return result;
}

TrackFrame frameOf(const Json& object, std::vector<std::string>& names, const Place& at) {
  if (!object.is_object()) at.fail("not a JSON object");
  TrackFrame frame;
  frame.frame = integer<int>(required(object, "frame", at), "frame", at);
  if (frame.frame < 0) at.fail(fmt::format("'frame' is negative: {}", frame.frame));
  frame.pose = poseOf(object, at);
  frame.joints = jointsOf(object, names, at);
  frame.cluster = optionalInteger<int>(object, "cluster", -1, at);
  frame.vlmm_state = optionalInteger<int>(object, "vlmm_state", -1, at);
  frame.log_likelihood = optionalNumber(object, "log_likelihood", at);
  frame.fit_gain = optionalNumber(object, "fit_gain", at);
  frame.divergence = optionalNumber(object, "divergence", at);
  frame.lost = optionalFlag(object, "lost", at);
  frame.recovered = optionalFlag(object, "recovered", at);
  frame.effective_particles = optionalNumber(object, "effective_particles", at);
  frame.particle_evaluations = optionalInteger<long long>(object, "particle_evaluations", 0, at);
  frame.voxels = optionalInteger<int>(object, "voxels", 0, at);
  frame.timings = timingsOf(object, at);
  frame.frame_ms = optionalNumber(object, "frame_ms", at);
  frame.observed = blobsOf(object, at);
  return frame;
}

// ---- reading joints CSV ------------------------------------------------------------------

std::string_view trimmed(std::string_view text) {
  const std::size_t first = text.find_first_not_of(" \t");
  if (first == std::string_view::npos) return {};
  return text.substr(first, text.find_last_not_of(" \t") - first + 1);
}

std::vector<std::string_view> csvFields(std::string_view line) {
  std::vector<std::string_view> fields;
  for (std::size_t start = 0;;) {
    const std::size_t comma = line.find(',', start);
    fields.push_back(trimmed(line.substr(start, comma == std::string_view::npos ? std::string_view::npos : comma - start)));
    if (comma == std::string_view::npos) return fields;
    start = comma + 1;
  }
}

template <typename T>
T csvNumber(std::string_view field, const char* what, const Place& at) {
  T value{};
  const auto [end, error] = std::from_chars(field.data(), field.data() + field.size(), value);
  if (error != std::errc() || end != field.data() + field.size() || field.empty())
    at.fail(fmt::format("{}: expected a number, found {}", what, inQuotes(field)));
  if constexpr (std::is_floating_point_v<T>) {
    if (!std::isfinite(value)) at.fail(fmt::format("{}: not a finite number: {}", what, inQuotes(field)));
  }
  return value;
}

}  // namespace

// ---- writing -------------------------------------------------------------------------------

void writeFileAtomically(const fs::path& path, const std::string& bytes) {
  const fs::path temporary = path.parent_path() / fmt::format(".{}.partial-{}", path.filename().string(), ::getpid());
  std::ofstream file = openForWriting(temporary);
  file << bytes;
  file.close();
  std::error_code error;
  if (file) fs::rename(temporary, path, error);
  if (!file || error) {
    fs::remove(temporary, error);
    throw Error(fmt::format("{}: cannot write", path.string()));
  }
}

std::string jointRows(int frame, const std::vector<std::string>& names, const std::vector<Eigen::Vector3d>& joints) {
  std::string rows;
  for (std::size_t i = 0; i < names.size(); ++i)
    rows += fmt::format("{},{},{:.6f},{:.6f},{:.6f}\n", frame, names[i], joints[i].x(), joints[i].y(), joints[i].z());
  return rows;
}

TrackWriter::TrackWriter(const fs::path& out, body::BodyModel subject, std::vector<std::string> joint_names, TrackRun run, bool force)
    : out_(out), subject_(std::move(subject)), joint_names_(std::move(joint_names)), run_(std::move(run)) {
  if (joint_names_.empty()) throw Error("track output: no joint names");
  if (!(run_.fps > 0)) throw Error(fmt::format("track output: frame rate {} is not positive", run_.fps));
  checkOutputFolder(out_, force);
  std::error_code error;
  for (const char* name : kRunFiles) fs::remove(out_ / name, error);
  fs::create_directories(out_, error);
  if (error) throw Error(fmt::format("{}: cannot create ({})", out_.string(), error.message()));
  writeRunJson(false);
  track_ = openForWriting(out_ / "track.jsonl");
  joints_ = openForWriting(out_ / "joints3d.csv");
  joints_ << kJointsHeader << '\n' << std::flush;
}

std::string TrackWriter::write(const TrackFrame& frame) {
  if (finished_) throw Error("track output: write after finish");
  if (frame.frame <= last_frame_) throw Error(fmt::format("track output: frame {} after frame {}", frame.frame, last_frame_));
  if (frame.pose.size() != subject_.poseSize() || !frame.pose.allFinite())
    throw Error(fmt::format("track output: frame {}: the pose is not {} finite numbers", frame.frame, subject_.poseSize()));
  const bool finite = std::all_of(frame.joints.begin(), frame.joints.end(), [](const auto& p) { return p.allFinite(); });
  if (frame.joints.size() != joint_names_.size() || !finite)
    throw Error(fmt::format("track output: frame {}: expected {} finite joints", frame.frame, joint_names_.size()));
  // Both files are flushed per frame: whoever tails them sees whole frames, and a run that
  // dies keeps every frame it finished.
  std::string line = frameJson(frame, joint_names_).dump();
  track_ << line << '\n' << std::flush;
  joints_ << jointRows(frame.frame, joint_names_, frame.joints) << std::flush;
  if (!track_ || !joints_) throw Error(fmt::format("{}: cannot write", out_.string()));
  // Frames never tracked (frame sets a live run dropped) hold the last pose, so poses.bvh keeps
  // the sequence's time axis.
  if (!poses_.empty()) poses_.insert(poses_.end(), static_cast<std::size_t>(frame.frame - last_frame_ - 1), poses_.back());
  poses_.push_back(frame.pose);
  joints_by_frame_.emplace_back(frame.frame, frame.joints);
  last_frame_ = frame.frame;
  return line;
}

void TrackWriter::finish() {
  if (finished_) return;
  writeFileAtomically(out_ / "poses.bvh", body::formatBvh(body::modelToBvh(subject_, poses_, run_.fps)));
  std::vector<TrcFrame> trc;
  for (const auto& [number, joints] : joints_by_frame_) trc.push_back({number, joints});
  writeTrc(out_ / "poses.trc", run_.fps, joint_names_, trc);
  track_.close();
  joints_.close();
  if (!track_ || !joints_) throw Error(fmt::format("{}: cannot write", out_.string()));
  writeRunJson(true);
  finished_ = true;
}

void TrackWriter::writeRunJson(bool finished) const {
  Json pose_names = Json::array();
  for (int i = 0; i < subject_.poseSize(); ++i) pose_names.push_back(subject_.poseName(i));
  const Json run = {{"format", "pirouette-track 1"},
                    {"generator", fmt::format("pirouette {} track", PIROUETTE_VERSION)},
                    {"filter", run_.filter},
                    {"fps", run_.fps},
                    {"frames", frames()},
                    {"finished", finished},
                    {"files", {{"track", "track.jsonl"}, {"joints3d", "joints3d.csv"}, {"poses", "poses.bvh"}, {"trc", "poses.trc"}}},
                    {"pose", pose_names},
                    {"joints", joint_names_},
                    {"subject", {{"model", "pirouette body model, subject proportions"}, {"segments", segmentsJson(subject_)}}},
                    {"provenance", run_.provenance}};
  writeFileAtomically(out_ / "run.json", run.dump(2) + "\n");
}

// ---- reading -------------------------------------------------------------------------------

std::vector<TrackFrame> parseTrack(const std::string& text, const std::string& source_name) {
  std::vector<TrackFrame> frames;
  std::vector<std::string> names;
  forEachLine(text, [&](std::string_view line, int number) {
    if (isBlank(line)) return;
    const Place at{source_name, number};
    Json object;
    try {
      object = Json::parse(line);
    } catch (const Json::parse_error& e) {
      at.fail(fmt::format("not valid JSON (at column {})", e.byte));
    } catch (const Json::out_of_range&) {
      at.fail("a number too large for a double");
    }
    TrackFrame frame = frameOf(object, names, at);
    if (!frames.empty()) {
      if (frame.frame <= frames.back().frame) at.fail(fmt::format("frame {} after frame {}: frames must increase", frame.frame, frames.back().frame));
      if (frame.pose.size() != frames.front().pose.size())
        at.fail(fmt::format("'pose' has {} values, the first line's {}", frame.pose.size(), frames.front().pose.size()));
    }
    frames.push_back(std::move(frame));
  });
  return frames;
}

std::vector<TrackFrame> readTrack(const fs::path& path) { return parseTrack(readTextFile(path), path.string()); }

JointTable parseJoints(const std::string& text, const std::string& source_name) {
  JointTable table;
  bool header = false;
  forEachLine(text, [&](std::string_view line, int number) {
    const Place at{source_name, number};
    if (!header) {
      if (trimmed(line) != kJointsHeader) at.fail(fmt::format("expected the header '{}', found {}", kJointsHeader, inQuotes(line)));
      header = true;
      return;
    }
    if (isBlank(line)) return;
    const std::vector<std::string_view> fields = csvFields(line);
    if (fields.size() != 5) at.fail(fmt::format("expected 5 fields (frame,joint,x,y,z), found {}", fields.size()));
    const int frame = csvNumber<int>(fields[0], "frame", at);
    if (frame < 0) at.fail(fmt::format("frame: negative: {}", frame));
    const std::string name(fields[1]);
    if (name.empty()) at.fail("joint: empty name");
    const Eigen::Vector3d p(csvNumber<double>(fields[2], "x", at), csvNumber<double>(fields[3], "y", at), csvNumber<double>(fields[4], "z", at));
    if (!table.frames[frame].emplace(name, p).second) at.fail(fmt::format("frame {}: joint {} given twice", frame, inQuotes(name)));
    if (std::find(table.names.begin(), table.names.end(), name) == table.names.end()) table.names.push_back(name);
  });
  if (!header) throw fileError(source_name, 1, fmt::format("empty: expected the header '{}'", kJointsHeader));
  return table;
}

JointTable readJoints(const fs::path& path) { return parseJoints(readTextFile(path), path.string()); }

std::map<int, Eigen::VectorXd> parsePoses(const std::string& text, const std::string& source_name, const body::BodyModel& body) {
  std::string expected = "frame";
  for (int i = 0; i < body.poseSize(); ++i) expected += "," + body.poseName(i);
  std::map<int, Eigen::VectorXd> poses;
  bool header = false;
  forEachLine(text, [&](std::string_view line, int number) {
    const Place at{source_name, number};
    if (!header) {
      if (trimmed(line) != expected) at.fail(fmt::format("expected the header of this body model's {} pose values ('frame,{},...'), found {}",
                                                         body.poseSize(), body.poseName(0), inQuotes(line)));
      header = true;
      return;
    }
    if (isBlank(line)) return;
    const std::vector<std::string_view> fields = csvFields(line);
    if (static_cast<int>(fields.size()) != body.poseSize() + 1)
      at.fail(fmt::format("expected {} fields (frame and the pose), found {}", body.poseSize() + 1, fields.size()));
    const int frame = csvNumber<int>(fields[0], "frame", at);
    if (frame < 0) at.fail(fmt::format("frame: negative: {}", frame));
    Eigen::VectorXd pose(body.poseSize());
    for (int i = 0; i < body.poseSize(); ++i) pose[i] = csvNumber<double>(fields[i + 1], body.poseName(i).c_str(), at);
    if (!poses.emplace(frame, pose).second) at.fail(fmt::format("frame {} given twice", frame));
  });
  if (!header) throw fileError(source_name, 1, "empty: expected a header line");
  return poses;
}

std::map<int, Eigen::VectorXd> readPoses(const fs::path& path, const body::BodyModel& body) {
  return parsePoses(readTextFile(path), path.string(), body);
}

}  // namespace pirouette::io
