#pragma once
// The body model of paper §2.1 as data (assets/body/default.body): a kinematic tree of
// segments, each joint with at most 2 rotational DOFs with bounds, and the default blob
// layout of the appearance model.
//
// The pose vector (25-D for the default model) is laid out here and nowhere else:
//   [0..2]  root position x, y, z (m, world)
//   [3..5]  root orientation yaw, pitch, roll (rad): R_root = Rz(yaw)·Rx(pitch)·Ry(roll)
//   [6..]   the joint DOFs in the order of the model file (rad), named "<segment>.<dof>"
// Root pitch = ±90° (lying flat) is the singular configuration of this parametrisation.
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

namespace pirouette::body {

inline constexpr int kRootDofs = 6;

struct Dof {
  std::string name;  // e.g. "flex"
  int segment = 0;
  Eigen::Vector3d axis = Eigen::Vector3d::UnitX();  // in the segment's rest frame
  double min = 0.0, max = 0.0;                      // rad
};

struct Segment {
  std::string name;
  int parent = -1;                                   // -1: the root (pelvis)
  Eigen::Vector3d joint_offset = Eigen::Vector3d::Zero();  // from the parent's joint, parent frame
  Eigen::Vector3d bone = Eigen::Vector3d::Zero();    // joint → segment end, own frame
  std::vector<int> dofs;                             // indices into BodyModel::dofs, ≤ 2
};

struct BlobLayout {
  int segment = 0;
  double offset = 0.0;  // along the bone, as a fraction of its length
  Eigen::Vector3d sigma = Eigen::Vector3d::Ones();  // along the bone, then two across it (m)
  Eigen::Vector2d across = Eigen::Vector2d::Zero();  // off the bone line along e₂, e₃ (m), vision/appearance.h's bone frame
  double weight = 0.0;  // relative share of the body's voxels; 0: in proportion to the blob's volume
};

// A point of the model: a segment's joint, or with at_end its bone's end, moved by `offset`
// (in the segment's frame; zero for the named points).
struct ModelPoint {
  int segment = 0;
  bool at_end = false;
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
};

class BodyModel {
 public:
  // Throws Error "path:line: what is wrong" on malformed files.
  static BodyModel load(const std::filesystem::path& path);
  static BodyModel parse(std::string_view text, const std::string& source_name);
  // The model shipped in assets/body/default.body (embedded in the binary).
  static const BodyModel& builtin();

  const std::vector<Segment>& segments() const { return segments_; }
  const std::vector<Dof>& dofs() const { return dofs_; }
  const std::vector<BlobLayout>& blobs() const { return blobs_; }

  int poseSize() const { return kRootDofs + static_cast<int>(dofs_.size()); }
  // "root.x" … "root.roll", then "<segment>.<dof>".
  std::string poseName(int index) const;
  int poseIndex(std::string_view name) const;  // -1 when absent
  int findSegment(std::string_view name) const;  // -1 when absent
  // "pelvis" (joint) or "l_forearm.end" (bone end); throws Error for unknown names.
  ModelPoint point(std::string_view name) const;

  // Lower and upper bound of every pose entry (root: unbounded).
  Eigen::VectorXd lowerBounds() const;
  Eigen::VectorXd upperBounds() const;
  Eigen::VectorXd restPose() const;  // all zero, clamped into the bounds

  // A subject's proportions: joint offsets and bones replaced segment by segment. The blob
  // layout follows (below).
  void setSegmentGeometry(int segment, const Eigen::Vector3d& joint_offset, const Eigen::Vector3d& bone);

  // The subject's size: the lengths of the abdomen, chest, left thigh and left shin bones (those
  // present). The studio scales its subject's girth by it (io/studio.h), and so does the layout.
  double size() const;

 private:
  // The layout for the present proportions from the one the file measured on its own: a blob's
  // offset is a fraction of its bone already; its size along the bone scales with the bone, its
  // size and offset across it with size() (girth), its weight with its volume. A body measured
  // at other proportions keeps most of its shape: at the true poses of the CMU takes, the
  // refinement from the truth moves the joints 17–22 mm on average with the layout so fitted,
  // 24–33 with the file's sizes as they are (README, "The layout follows the subject").
  void fitLayout();

  std::vector<Segment> segments_;
  std::vector<Dof> dofs_;
  std::vector<BlobLayout> blobs_;           // for the present proportions
  std::vector<BlobLayout> measured_blobs_;  // as the file gives them
  std::vector<double> measured_bones_;      // each segment's bone length in the file
  double measured_size_ = 0;
};

}  // namespace pirouette::body
