#include "body/bvh.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <fstream>
#include <numbers>

#include <fmt/format.h>

#include "core/error.h"
#include "core/text_lines.h"
#include "core/tree.h"

namespace pirouette::body {
namespace {

constexpr int kMaxDepth = 256;          // deeper nesting is not a skeleton
constexpr int kMaxJoints = 10000;
constexpr long long kMaxValues = 1LL << 28;  // 2 GiB of doubles: refuse rather than exhaust memory

bool equalsIgnoreCase(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           return std::tolower(static_cast<unsigned char>(x)) == std::tolower(static_cast<unsigned char>(y));
         });
}

// Whitespace-separated tokens with their line numbers; '\r' counts as whitespace.
class Lexer {
 public:
  Lexer(std::string_view text, std::string source) : text_(text), source_(std::move(source)) {}

  // The next token, or empty at the end of the text.
  std::string_view next() {
    skipSpace();
    token_line_ = line_;
    const std::size_t start = pos_;
    while (pos_ < text_.size() && !isSpace(text_[pos_])) ++pos_;
    return text_.substr(start, pos_ - start);
  }
  std::string_view expectToken(std::string_view what) {
    const std::string_view token = next();
    if (token.empty()) fail(fmt::format("unexpected end of file, expected {}", what));
    return token;
  }
  void expectKeyword(std::string_view keyword) {
    const std::string_view token = expectToken(fmt::format("'{}'", keyword));
    if (!equalsIgnoreCase(token, keyword)) fail(fmt::format("expected '{}', found '{}'", keyword, token));
  }
  double expectNumber(std::string_view what) {
    const std::string_view token = expectToken(what);
    return parseNumber(token, what);
  }
  double parseNumber(std::string_view token, std::string_view what) const {
    double value = 0.0;
    const char* begin = token.data();
    if (!token.empty() && token.front() == '+') ++begin;
    const auto [end, error] = std::from_chars(begin, token.data() + token.size(), value);
    if (error != std::errc() || end != token.data() + token.size()) {
      fail(fmt::format("expected {}, found '{}'", what, token));
    }
    if (!std::isfinite(value)) fail(fmt::format("{} is not finite ('{}')", what, token));
    return value;
  }
  // The rest of the current line as tokens (for motion lines).
  std::vector<std::string_view> restOfLine() {
    std::vector<std::string_view> tokens;
    while (true) {
      while (pos_ < text_.size() && isSpace(text_[pos_]) && text_[pos_] != '\n') ++pos_;
      if (pos_ >= text_.size() || text_[pos_] == '\n') break;
      const std::size_t start = pos_;
      while (pos_ < text_.size() && !isSpace(text_[pos_])) ++pos_;
      tokens.push_back(text_.substr(start, pos_ - start));
    }
    return tokens;
  }
  // Moves to the start of the next line that has a token; false at the end of the text.
  bool nextNonEmptyLine() {
    while (pos_ < text_.size()) {
      if (text_[pos_] == '\n') {
        ++line_;
        ++pos_;
        const std::size_t save = pos_;
        while (pos_ < text_.size() && isSpace(text_[pos_]) && text_[pos_] != '\n') ++pos_;
        if (pos_ < text_.size() && text_[pos_] != '\n') {
          pos_ = save;
          token_line_ = line_;
          return true;
        }
      } else if (isSpace(text_[pos_])) {
        ++pos_;
      } else {
        token_line_ = line_;
        return true;  // already on a line with content
      }
    }
    return false;
  }
  int line() const { return token_line_; }
  [[noreturn]] void fail(const std::string& what) const { throw fileError(source_, token_line_, what); }

 private:
  static bool isSpace(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v'; }
  void skipSpace() {
    while (pos_ < text_.size() && isSpace(text_[pos_])) {
      if (text_[pos_] == '\n') ++line_;
      ++pos_;
    }
  }

  std::string_view text_;
  std::string source_;
  std::size_t pos_ = 0;
  int line_ = 1;
  int token_line_ = 1;
};

std::optional<BvhChannel> parseChannel(std::string_view name) {
  static const std::pair<const char*, BvhChannel> names[] = {
      {"Xposition", BvhChannel::kXposition}, {"Yposition", BvhChannel::kYposition},
      {"Zposition", BvhChannel::kZposition}, {"Xrotation", BvhChannel::kXrotation},
      {"Yrotation", BvhChannel::kYrotation}, {"Zrotation", BvhChannel::kZrotation}};
  for (const auto& [text, channel] : names) {
    if (equalsIgnoreCase(name, text)) return channel;
  }
  return std::nullopt;
}

class HierarchyParser {
 public:
  HierarchyParser(Lexer& lexer, BvhMotion& motion) : lexer_(lexer), motion_(motion) {}

  void parse() {
    lexer_.expectKeyword("HIERARCHY");
    lexer_.expectKeyword("ROOT");
    parseJoint(-1, 0);
    lexer_.expectKeyword("MOTION");
  }

 private:
  Eigen::Vector3d parseOffset() {
    lexer_.expectKeyword("OFFSET");
    Eigen::Vector3d offset;
    for (int i = 0; i < 3; ++i) offset[i] = lexer_.expectNumber("an OFFSET coordinate");
    return offset;
  }

  void parseJoint(int parent, int depth) {
    if (depth > kMaxDepth) lexer_.fail(fmt::format("joints nested deeper than {}", kMaxDepth));
    if (static_cast<int>(motion_.joints.size()) >= kMaxJoints) lexer_.fail(fmt::format("more than {} joints", kMaxJoints));
    BvhJoint joint;
    joint.name = std::string(lexer_.expectToken("a joint name"));
    if (joint.name == "{") lexer_.fail("joint without a name");
    if (motion_.findJoint(joint.name) >= 0) lexer_.fail(fmt::format("joint '{}' defined twice", joint.name));
    joint.parent = parent;
    lexer_.expectKeyword("{");
    joint.offset = parseOffset();
    lexer_.expectKeyword("CHANNELS");
    const double count = lexer_.expectNumber("a channel count");
    if (count != std::floor(count) || count < 0 || count > 6) {
      lexer_.fail(fmt::format("channel count must be 0 to 6, found {}", count));
    }
    for (int c = 0; c < static_cast<int>(count); ++c) {
      const std::string_view name = lexer_.expectToken("a channel name");
      const auto channel = parseChannel(name);
      if (!channel) lexer_.fail(fmt::format("unknown channel '{}' ({} channels announced)", name, count));
      if (std::find(joint.channels.begin(), joint.channels.end(), *channel) != joint.channels.end()) {
        lexer_.fail(fmt::format("channel '{}' listed twice", name));
      }
      joint.channels.push_back(*channel);
    }
    joint.first_channel = motion_.channel_count;
    motion_.channel_count += static_cast<int>(joint.channels.size());
    const int index = static_cast<int>(motion_.joints.size());
    motion_.joints.push_back(std::move(joint));

    while (true) {
      const std::string_view token = lexer_.expectToken("JOINT, End Site or '}'");
      if (token == "}") return;
      if (equalsIgnoreCase(token, "JOINT")) {
        parseJoint(index, depth + 1);
      } else if (equalsIgnoreCase(token, "End")) {
        lexer_.expectKeyword("Site");
        parseEndSite(index);
      } else if (equalsIgnoreCase(token, "EndSite")) {
        parseEndSite(index);
      } else {
        lexer_.fail(fmt::format("expected JOINT, End Site or '}}', found '{}'", token));
      }
    }
  }

  void parseEndSite(int joint) {
    if (motion_.joints[joint].end_site) lexer_.fail("second End Site in one joint");
    lexer_.expectKeyword("{");
    motion_.joints[joint].end_site = parseOffset();
    lexer_.expectKeyword("}");
  }

  Lexer& lexer_;
  BvhMotion& motion_;
};

void parseMotion(Lexer& lexer, BvhMotion& motion, const BvhReadOptions& options) {
  lexer.expectKeyword("Frames:");
  const double frames = lexer.expectNumber("a frame count");
  if (frames != std::floor(frames) || frames < 0) lexer.fail(fmt::format("frame count must be a whole number ≥ 0"));
  if (frames * std::max(motion.channel_count, 1) > static_cast<double>(kMaxValues)) {
    lexer.fail(fmt::format("{} frames × {} channels is more than this reader accepts", frames, motion.channel_count));
  }
  lexer.expectKeyword("Frame");
  lexer.expectKeyword("Time:");
  const double frame_time = lexer.expectNumber("a frame time");
  if (!(frame_time > 0)) lexer.fail("frame time must be > 0");
  motion.frame_time = options.frame_time.value_or(frame_time);
  if (!(motion.frame_time > 0)) throw Error("frame time override must be > 0");

  const auto frame_count = static_cast<long long>(frames);
  const long long first = std::clamp<long long>(options.first_frame, 0, frame_count);
  motion.values.reserve(static_cast<std::size_t>((frame_count - first) * motion.channel_count));
  // The rest of the Frame Time line must be empty: motion starts on the next line.
  if (!lexer.restOfLine().empty()) lexer.fail("unexpected text after the frame time");
  for (long long f = 0; f < frame_count; ++f) {
    if (!lexer.nextNonEmptyLine()) {
      lexer.fail(fmt::format("file ends after {} of {} frames", f, frame_count));
    }
    const auto tokens = lexer.restOfLine();
    if (static_cast<int>(tokens.size()) != motion.channel_count) {
      lexer.fail(fmt::format("frame {} has {} values, expected {}", f, tokens.size(), motion.channel_count));
    }
    for (const std::string_view token : tokens) {
      const double value = lexer.parseNumber(token, "a channel value");
      if (f >= first) motion.values.push_back(value);
    }
  }
  if (lexer.nextNonEmptyLine()) lexer.fail(fmt::format("text after the last of {} frames", frame_count));
}

Eigen::Matrix3d axisRotation(BvhChannel channel, double degrees) {
  const double radians = degrees * std::numbers::pi / 180.0;
  switch (channel) {
    case BvhChannel::kXrotation: return Eigen::AngleAxisd(radians, Eigen::Vector3d::UnitX()).toRotationMatrix();
    case BvhChannel::kYrotation: return Eigen::AngleAxisd(radians, Eigen::Vector3d::UnitY()).toRotationMatrix();
    case BvhChannel::kZrotation: return Eigen::AngleAxisd(radians, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    default: return Eigen::Matrix3d::Identity();
  }
}

}  // namespace

std::string_view toString(BvhChannel channel) {
  switch (channel) {
    case BvhChannel::kXposition: return "Xposition";
    case BvhChannel::kYposition: return "Yposition";
    case BvhChannel::kZposition: return "Zposition";
    case BvhChannel::kXrotation: return "Xrotation";
    case BvhChannel::kYrotation: return "Yrotation";
    case BvhChannel::kZrotation: return "Zrotation";
  }
  return "?";
}

std::span<const double> BvhMotion::frame(int index) const {
  if (index < 0 || index >= frameCount()) throw Error(fmt::format("frame {} out of range (0..{})", index, frameCount() - 1));
  return {values.data() + static_cast<std::size_t>(index) * channel_count, static_cast<std::size_t>(channel_count)};
}

int BvhMotion::findJoint(std::string_view name) const {
  for (std::size_t j = 0; j < joints.size(); ++j) {
    if (joints[j].name == name) return static_cast<int>(j);
  }
  return -1;
}

BvhMotion parseBvh(std::string_view text, const std::string& source_name, const BvhReadOptions& options) {
  Lexer lexer(text, source_name);
  BvhMotion motion;
  HierarchyParser(lexer, motion).parse();
  parseMotion(lexer, motion, options);
  return motion;
}

BvhMotion readBvh(const std::filesystem::path& path, const BvhReadOptions& options) {
  return parseBvh(readTextFile(path), path.string(), options);
}

namespace {

void formatJoint(const BvhMotion& motion, const std::vector<std::vector<int>>& children, int j, int depth,
                 std::string& out) {
  const BvhJoint& joint = motion.joints[j];
  const std::string pad(depth, '\t');
  out += fmt::format("{}{} {}\n{}{{\n", pad, joint.parent < 0 ? "ROOT" : "JOINT", joint.name, pad);
  out += fmt::format("{}\tOFFSET {:.6f} {:.6f} {:.6f}\n", pad, joint.offset.x(), joint.offset.y(), joint.offset.z());
  out += fmt::format("{}\tCHANNELS {}", pad, joint.channels.size());
  for (const BvhChannel c : joint.channels) out += fmt::format(" {}", toString(c));
  out += "\n";
  for (const int child : children[j]) formatJoint(motion, children, child, depth + 1, out);
  if (joint.end_site) {
    const Eigen::Vector3d& e = *joint.end_site;
    out += fmt::format("{0}\tEnd Site\n{0}\t{{\n{0}\t\tOFFSET {1:.6f} {2:.6f} {3:.6f}\n{0}\t}}\n", pad, e.x(), e.y(),
                       e.z());
  }
  out += pad + "}\n";
}

}  // namespace

std::string formatBvh(const BvhMotion& motion) {
  if (motion.joints.empty() || motion.joints.front().parent != -1) throw Error("formatBvh: no root joint");
  std::vector<std::vector<int>> children(motion.joints.size());
  for (std::size_t j = 1; j < motion.joints.size(); ++j) {
    const int parent = motion.joints[j].parent;
    if (parent < 0 || parent >= static_cast<int>(j)) throw Error("formatBvh: joints must follow their parents");
    children[parent].push_back(static_cast<int>(j));
  }
  // Channel values are written in joint order, so the joints must be in depth-first order
  // for the file's channel blocks to line up: check it.
  std::vector<int> parents;
  for (const BvhJoint& joint : motion.joints) parents.push_back(joint.parent);
  const std::vector<int> order = depthFirstOrder(parents);
  for (std::size_t i = 0; i < order.size(); ++i) {
    if (order[i] != static_cast<int>(i)) throw Error("formatBvh: joints are not in depth-first order");
  }
  std::string out = "HIERARCHY\n";
  formatJoint(motion, children, 0, 0, out);
  out += fmt::format("MOTION\nFrames: {}\nFrame Time: {:.8f}\n", motion.frameCount(), motion.frame_time);
  for (int f = 0; f < motion.frameCount(); ++f) {
    const auto values = motion.frame(f);
    for (std::size_t c = 0; c < values.size(); ++c) out += fmt::format("{}{:.6f}", c == 0 ? "" : " ", values[c]);
    out += "\n";
  }
  return out;
}

void writeBvh(const BvhMotion& motion, const std::filesystem::path& path) {
  const std::string text = formatBvh(motion);
  // Write next to the target and rename, so a failure never leaves half a file behind.
  const std::filesystem::path partial = path.string() + ".partial";
  {
    std::ofstream out(partial, std::ios::binary);
    if (!out) throw Error(fmt::format("{}: cannot write", path.string()));
    out << text;
    if (!out) throw Error(fmt::format("{}: write failed", path.string()));
  }
  std::filesystem::rename(partial, path);
}

std::vector<Eigen::Isometry3d> bvhGlobalTransforms(const BvhMotion& motion, int frame) {
  return bvhGlobalTransforms(motion, motion.frame(frame));
}

std::vector<Eigen::Isometry3d> bvhRestTransforms(const BvhMotion& motion) {
  const std::vector<double> zeros(motion.channel_count, 0.0);
  return bvhGlobalTransforms(motion, zeros);
}

std::vector<Eigen::Isometry3d> bvhGlobalTransforms(const BvhMotion& motion, std::span<const double> values) {
  if (static_cast<int>(values.size()) != motion.channel_count) throw Error("channel values do not match the skeleton");
  std::vector<Eigen::Isometry3d> global(motion.joints.size());
  for (std::size_t j = 0; j < motion.joints.size(); ++j) {
    const BvhJoint& joint = motion.joints[j];
    Eigen::Vector3d translation = joint.offset;
    Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
    for (std::size_t c = 0; c < joint.channels.size(); ++c) {
      const double v = values[joint.first_channel + c];
      switch (joint.channels[c]) {
        case BvhChannel::kXposition: translation.x() += v; break;
        case BvhChannel::kYposition: translation.y() += v; break;
        case BvhChannel::kZposition: translation.z() += v; break;
        default: rotation = rotation * axisRotation(joint.channels[c], v);
      }
    }
    Eigen::Isometry3d local = Eigen::Isometry3d::Identity();
    local.translation() = translation;
    local.linear() = rotation;
    global[j] = joint.parent < 0 ? local : global[joint.parent] * local;
  }
  return global;
}

std::vector<Eigen::Vector3d> bvhJointPositions(const BvhMotion& motion, int frame) {
  const auto global = bvhGlobalTransforms(motion, frame);
  std::vector<Eigen::Vector3d> positions;
  positions.reserve(global.size());
  for (const auto& t : global) positions.push_back(t.translation());
  return positions;
}

Eigen::Vector3d bvhEndSitePosition(const BvhMotion& motion, int frame, int joint) {
  if (joint < 0 || joint >= static_cast<int>(motion.joints.size()) || !motion.joints[joint].end_site) {
    throw Error("joint has no End Site");
  }
  return bvhGlobalTransforms(motion, frame)[joint] * *motion.joints[joint].end_site;
}

}  // namespace pirouette::body
