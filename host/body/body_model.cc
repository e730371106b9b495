#include "body/body_model.h"

#include <cmath>
#include <numbers>

#include <fmt/format.h>

#include "core/embedded_assets.h"
#include "core/error.h"
#include "core/text_lines.h"

namespace pirouette::body {
namespace {

constexpr double kDegree = std::numbers::pi / 180.0;
constexpr int kMaxDofsPerJoint = 2;  // paper §2.1: no redundant configurations
const char* const kRootNames[kRootDofs] = {"root.x", "root.y", "root.z", "root.yaw", "root.pitch", "root.roll"};

Eigen::Vector3d axisNamed(const TextLines& file, const TextLine& line, std::string_view name) {
  if (name == "x") return Eigen::Vector3d::UnitX();
  if (name == "y") return Eigen::Vector3d::UnitY();
  if (name == "z") return Eigen::Vector3d::UnitZ();
  file.fail(line, fmt::format("axis must be x, y or z, found '{}'", name));
}

}  // namespace

BodyModel BodyModel::parse(std::string_view text, const std::string& source_name) {
  const TextLines file(text, source_name);
  file.expectHeader("pirouette-body", 1);
  BodyModel model;
  for (std::size_t i = 1; i < file.lines().size(); ++i) {
    const TextLine& line = file.lines()[i];
    const std::string_view kind = line.fields[0];
    if (kind == "segment") {
      file.expectFieldCount(line, 9);
      Segment segment;
      segment.name = std::string(line.fields[1]);
      if (model.findSegment(segment.name) >= 0) file.fail(line, fmt::format("segment '{}' defined twice", segment.name));
      if (line.fields[2] == "-") {
        if (!model.segments_.empty()) file.fail(line, "only the first segment may be the root ('-')");
      } else {
        segment.parent = model.findSegment(line.fields[2]);
        if (segment.parent < 0) file.fail(line, fmt::format("parent '{}' is not defined above", line.fields[2]));
      }
      if (model.segments_.empty() && segment.parent != -1) file.fail(line, "the first segment must be the root ('-')");
      segment.joint_offset = file.vector3(line, 3);
      segment.bone = file.vector3(line, 6);
      model.segments_.push_back(std::move(segment));
    } else if (kind == "dof") {
      file.expectFieldCount(line, 6);
      Dof dof;
      dof.segment = model.findSegment(line.fields[1]);
      if (dof.segment < 0) file.fail(line, fmt::format("segment '{}' is not defined above", line.fields[1]));
      if (dof.segment == 0) file.fail(line, "the root's 6 DOFs are fixed (position + yaw/pitch/roll)");
      dof.name = std::string(line.fields[2]);
      dof.axis = axisNamed(file, line, line.fields[3]);
      dof.min = file.number(line, 4) * kDegree;
      dof.max = file.number(line, 5) * kDegree;
      if (!(dof.min <= dof.max)) file.fail(line, "the lower bound is above the upper bound");
      Segment& segment = model.segments_[dof.segment];
      if (static_cast<int>(segment.dofs.size()) >= kMaxDofsPerJoint) {
        file.fail(line, fmt::format("joint '{}' already has {} DOFs", segment.name, kMaxDofsPerJoint));
      }
      const std::string full = segment.name + "." + dof.name;
      if (model.poseIndex(full) >= 0) file.fail(line, fmt::format("DOF '{}' defined twice", full));
      segment.dofs.push_back(static_cast<int>(model.dofs_.size()));
      model.dofs_.push_back(std::move(dof));
    } else if (kind == "blob") {
      // The segment and four numbers, or seven with the offset across the bone and the weight;
      // the same on every blob line, so the weights are all given or all ∝ volume.
      if (line.fields.size() != 6 && line.fields.size() != 9)
        file.fail(line, fmt::format("'blob' takes 5 or 8 fields, found {}", line.fields.size() - 1));
      BlobLayout blob;
      blob.segment = model.findSegment(line.fields[1]);
      if (blob.segment < 0) file.fail(line, fmt::format("segment '{}' is not defined above", line.fields[1]));
      blob.offset = file.number(line, 2);
      blob.sigma = file.vector3(line, 3);
      if (!(blob.sigma.array() > 0).all()) file.fail(line, "blob sizes must be > 0");
      const bool weighted = line.fields.size() == 9;
      if (!model.blobs_.empty() && weighted != (model.blobs_.front().weight > 0))
        file.fail(line, "every blob line gives its offset across the bone and weight, or none does");
      if (weighted) {
        blob.across = {file.number(line, 6), file.number(line, 7)};
        blob.weight = file.number(line, 8);
        if (!(blob.weight > 0)) file.fail(line, "a blob's weight must be > 0");
      }
      model.blobs_.push_back(blob);
    } else {
      file.fail(line, fmt::format("unknown entry '{}' (expected segment, dof or blob)", kind));
    }
  }
  if (model.segments_.empty()) throw fileError(source_name, 1, "no segments");
  model.measured_blobs_ = model.blobs_;
  for (const Segment& segment : model.segments_) model.measured_bones_.push_back(segment.bone.norm());
  model.measured_size_ = model.size();
  return model;
}

BodyModel BodyModel::load(const std::filesystem::path& path) {
  return parse(readTextFile(path), path.string());
}

const BodyModel& BodyModel::builtin() {
  static const BodyModel model = parse(embeddedAsset("body/default.body"), "assets/body/default.body");
  return model;
}

std::string BodyModel::poseName(int index) const {
  if (index < 0 || index >= poseSize()) throw Error(fmt::format("pose index {} out of range", index));
  if (index < kRootDofs) return kRootNames[index];
  const Dof& dof = dofs_[index - kRootDofs];
  return segments_[dof.segment].name + "." + dof.name;
}

int BodyModel::poseIndex(std::string_view name) const {
  for (int i = 0; i < kRootDofs + static_cast<int>(dofs_.size()); ++i) {
    if (poseName(i) == name) return i;
  }
  return -1;
}

int BodyModel::findSegment(std::string_view name) const {
  for (std::size_t s = 0; s < segments_.size(); ++s) {
    if (segments_[s].name == name) return static_cast<int>(s);
  }
  return -1;
}

ModelPoint BodyModel::point(std::string_view name) const {
  const bool at_end = name.ends_with(".end");
  const std::string_view segment_name = at_end ? name.substr(0, name.size() - 4) : name;
  const int segment = findSegment(segment_name);
  if (segment < 0) throw Error(fmt::format("no model point '{}' (segment '{}' does not exist)", name, segment_name));
  return {segment, at_end};
}

Eigen::VectorXd BodyModel::lowerBounds() const {
  Eigen::VectorXd lower = Eigen::VectorXd::Constant(poseSize(), -INFINITY);
  for (std::size_t d = 0; d < dofs_.size(); ++d) lower[kRootDofs + d] = dofs_[d].min;
  return lower;
}

Eigen::VectorXd BodyModel::upperBounds() const {
  Eigen::VectorXd upper = Eigen::VectorXd::Constant(poseSize(), INFINITY);
  for (std::size_t d = 0; d < dofs_.size(); ++d) upper[kRootDofs + d] = dofs_[d].max;
  return upper;
}

Eigen::VectorXd BodyModel::restPose() const {
  return Eigen::VectorXd::Zero(poseSize()).cwiseMax(lowerBounds()).cwiseMin(upperBounds());
}

void BodyModel::setSegmentGeometry(int segment, const Eigen::Vector3d& joint_offset, const Eigen::Vector3d& bone) {
  Segment& s = segments_.at(segment);
  s.joint_offset = joint_offset;
  s.bone = bone;
  fitLayout();
}

double BodyModel::size() const {
  double total = 0;
  for (const char* name : {"abdomen", "chest", "l_thigh", "l_shin"}) {
    if (const int segment = findSegment(name); segment >= 0) total += segments_[segment].bone.norm();
  }
  return total;
}

void BodyModel::fitLayout() {
  const double size_now = size();
  const double girth = measured_size_ > 0 && size_now > 0 ? size_now / measured_size_ : 1.0;
  for (std::size_t j = 0; j < blobs_.size(); ++j) {
    const BlobLayout& measured = measured_blobs_[j];
    const double bone_then = measured_bones_[measured.segment], bone_now = segments_[measured.segment].bone.norm();
    const double along = bone_then > 0 && bone_now > 0 ? bone_now / bone_then : 1.0;
    BlobLayout& blob = blobs_[j];
    blob.sigma = {measured.sigma.x() * along, measured.sigma.y() * girth, measured.sigma.z() * girth};
    blob.across = measured.across * girth;
    blob.weight = measured.weight * along * girth * girth;  // 0 (∝ volume) stays 0
  }
}

}  // namespace pirouette::body
