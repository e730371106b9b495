#pragma once
// BVH motion files: reading (any joint names, any channel order per joint, End Sites, CRLF and
// tabs, exporter quirks), writing (the standard layout, 6 decimals) and the file's own forward
// kinematics, evaluated channel by channel as the format defines it.
//
// Conventions of the format kept as they are: the file's own axes and units, Euler angles in
// degrees, the local transform of a joint = translate(offset + position channels) · R(ch1) ·
// R(ch2) · … in the order the channels are listed, parents applied on the left.
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>

namespace pirouette::body {

enum class BvhChannel { kXposition, kYposition, kZposition, kXrotation, kYrotation, kZrotation };
std::string_view toString(BvhChannel channel);

struct BvhJoint {
  std::string name;
  int parent = -1;  // index into BvhMotion::joints; -1 for the root
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  std::vector<BvhChannel> channels;
  int first_channel = 0;                    // where this joint's values start in a frame
  std::optional<Eigen::Vector3d> end_site;  // offset of the End Site, when there is one
};

struct BvhMotion {
  std::vector<BvhJoint> joints;  // file order: every parent before its children
  double frame_time = 1.0 / 30.0;
  int channel_count = 0;
  std::vector<double> values;  // frameCount() × channel_count, frame-major

  int frameCount() const { return channel_count == 0 ? 0 : static_cast<int>(values.size() / channel_count); }
  std::span<const double> frame(int index) const;
  int findJoint(std::string_view name) const;  // -1 when absent
};

struct BvhReadOptions {
  std::optional<double> frame_time;  // overrides the header (e.g. CMU salsa: 1/60, not 1/120)
  int first_frame = 0;               // frames before this one are dropped
};

// Throws Error "path:line: what is wrong" on malformed input; never crashes.
BvhMotion readBvh(const std::filesystem::path& path, const BvhReadOptions& options = {});
BvhMotion parseBvh(std::string_view text, const std::string& source_name, const BvhReadOptions& options = {});

void writeBvh(const BvhMotion& motion, const std::filesystem::path& path);
std::string formatBvh(const BvhMotion& motion);

// Global transform of every joint at `frame`, in the file's axes and units.
std::vector<Eigen::Isometry3d> bvhGlobalTransforms(const BvhMotion& motion, int frame);
std::vector<Eigen::Isometry3d> bvhGlobalTransforms(const BvhMotion& motion, std::span<const double> values);
// The rest pose: every channel 0 (the skeleton as its offsets draw it).
std::vector<Eigen::Isometry3d> bvhRestTransforms(const BvhMotion& motion);
// Global position of every joint at `frame` (the translation of its global transform).
std::vector<Eigen::Vector3d> bvhJointPositions(const BvhMotion& motion, int frame);
// Global position of joint `joint`'s End Site at `frame`; throws Error when it has none.
Eigen::Vector3d bvhEndSitePosition(const BvhMotion& motion, int frame, int joint);

}  // namespace pirouette::body
