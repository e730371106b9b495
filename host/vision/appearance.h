#pragma once
// The appearance model of paper §5.1: Gaussian blobs attached to the bones of the body model.
// A blob keeps its shape in its segment's frame — an offset along the bone, three standard
// deviations (along the bone, then across it) and, beyond the paper, an offset across the bone
// (the belly sits in front of the spine, a forearm's flesh off its bone line: without it the
// model blobs of the torso miss the observed ones by 4 cm) — and a colour Gaussian; forward
// kinematics places it in the world.
//
// The bone frame of a blob: e₁ along the bone; e₂ the part of the segment's x axis (the body's
// left at rest) orthogonal to e₁, or of its y axis for bones along x (the arms); e₃ = e₁ × e₂.
// The covariance is diagonal in that frame (the paper's "three eigenvalues").
//
// Learning (§5.1, §5.3): blob EM fits the observed blobs to the voxels at known poses; each
// model blob takes the average of its fits, expressed in its bone frame. A blob is split in two
// along its bone when the colour varies along the bone: the share of its colour variance that a
// linear function of the position along the bone explains, |Σ_XCᵀ b|² / ((bᵀΣ_X b)·tr Λ), is
// the squared correlation of colour with that position — 0 for a plain segment, 2/π ≈ 0.64 for a
// blob one colour on one side of its middle and another on the other. Two blobs made by splits merge back when their colours cannot be told apart.
// The blobs of the body file's layout describe shape, so they never merge with each other.
// With SplitMergeOptions::keep_layout_geometry a model learns only colours on the layout's blobs
// (the tracker's skeletal appearance, tracking/blob_observer.h).
#include <filesystem>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"
#include "body/kinematics.h"
#include "core/colour_blob.h"

namespace pirouette::vision {

struct AppearanceBlob {
  int segment = 0;
  double offset = 0.0;                               // along the bone, a fraction of its length
  Eigen::Vector2d across = Eigen::Vector2d::Zero();  // m, off the bone along e₂ and e₃
  Eigen::Vector3d sigma = Eigen::Vector3d::Ones();   // m, in the bone frame (e₁, e₂, e₃)
  Eigen::Vector3d colour_mean = Eigen::Vector3d::Constant(0.5);
  Eigen::Matrix3d colour_cov = Eigen::Matrix3d::Identity() * 0.25;
  double weight = 0.0;                               // α: the share of the body's voxels
  bool from_split = false;                           // made by a split (may merge back)
};

struct SplitMergeOptions {
  bool split = true;               // false: no blob splits (so none merges): the layout's blobs measured
  double split_correlation = 0.4;  // split above this squared colour–position correlation
  double min_colour_step = 0.1;    // … and the colour step between the halves is at least this (RGB)
  double merge_distance = 1.0;     // merge split blobs whose colours are < this many σ apart
  double min_count = 30;           // voxels a fit needs to count (average per frame)
  // true: the layout's blobs keep their offsets, sizes and weights and learn only their colours;
  // blobs made by splits (whose geometry the layout does not know) learn everything. The
  // tracker refines its poses with such a model (tracker.h, refine_layout_geometry).
  bool keep_layout_geometry = false;
};

class AppearanceModel {
 public:
  // The body file's blob layout, colour unknown (a broad grey Gaussian), weights as the file
  // gives them, else ∝ volume.
  static AppearanceModel fromLayout(const body::BodyModel& body);
  // Throws Error "path:line: what is wrong" on malformed files.
  static AppearanceModel load(const std::filesystem::path& path, const body::BodyModel& body);
  static AppearanceModel parse(std::string_view text, const std::string& source_name, const body::BodyModel& body);
  void save(const std::filesystem::path& path, const body::BodyModel& body) const;
  // The blobs' geometry and weights as the blob lines of a body file (body/body_model.h), with
  // the comment line naming their fields: a layout measured at known poses.
  std::string layoutLines(const body::BodyModel& body) const;

  const std::vector<AppearanceBlob>& blobs() const { return blobs_; }
  std::size_t size() const { return blobs_.size(); }
  bool learned() const { return learned_; }

  // The blobs in the world for segment frames from forward kinematics.
  std::vector<ColourBlob> place(const std::vector<body::SegmentFrame>& frames) const;
  // The blobs' centres as points of the body model, for fitting a pose to blobs.
  std::vector<body::ModelPoint> centres() const;
  // Spatial part only, into `out` (size() entries): the particle evaluation's inner loop.
  void placeShapes(const std::vector<body::SegmentFrame>& frames, std::span<Blob> out) const;
  // Blob i's mean and covariance in its segment's frame (from the joint), which placing moves
  // into the world: μ = joint + R·localMean, Σ = R·localCov·Rᵀ.
  const Eigen::Vector3d& localMean(std::size_t i) const { return local_mean_.at(i); }
  const Eigen::Matrix3d& localCov(std::size_t i) const { return local_cov_.at(i); }

  // One learning step from blob fits at known poses: `fits[f][i]` is model blob i fitted in
  // the frame whose segment frames are `frames[f]`. Returns the number of blobs split plus
  // merged (0: the layout is settled).
  int learn(const body::BodyModel& body, const std::vector<std::vector<body::SegmentFrame>>& frames,
            const std::vector<std::vector<ColourBlob>>& fits, const SplitMergeOptions& options = {});

 private:
  void prepare(const body::BodyModel& body);  // bone frames and local covariances

  std::vector<AppearanceBlob> blobs_;
  bool learned_ = false;
  // Per blob, cached by prepare(): its mean and covariance in the segment frame.
  std::vector<Eigen::Vector3d> local_mean_;
  std::vector<Eigen::Matrix3d> local_cov_;
};

// The bone frame (columns e₁, e₂, e₃) of a segment, in the segment's own frame.
Eigen::Matrix3d boneFrame(const body::Segment& segment);

}  // namespace pirouette::vision
