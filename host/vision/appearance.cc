#include "vision/appearance.h"

#include <algorithm>
#include <cmath>
#include <fstream>

#include <Eigen/Eigenvalues>
#include <fmt/format.h>

#include "core/error.h"
#include "core/text_lines.h"

namespace pirouette::vision {
namespace {

constexpr double kHalfNormalMean = 0.7979;  // E|z| for z ~ N(0, 1): where each half's mean lies
constexpr double kHalfNormalSd = 0.6028;    // sd of |z|: each half's spread along the bone
// Clothes change colour in steps: for c = ν ± d/2 on either side of the blob's middle,
// Cov(c, z) = (d/2)·E|z|, so each half's colour is ν ± slope/E|z|.
constexpr double kStepPerSlope = 1.0 / kHalfNormalMean;

// What one model blob's fits say, averaged over frames in its bone frame.
struct BlobEvidence {
  double count = 0, weight = 0, offset = 0;
  Eigen::Vector2d across = Eigen::Vector2d::Zero();
  Eigen::Vector3d variance = Eigen::Vector3d::Zero();
  Eigen::Vector3d colour_mean = Eigen::Vector3d::Zero();
  Eigen::Matrix3d colour_second = Eigen::Matrix3d::Zero();  // E[Λ + ννᵀ]
  Eigen::Vector3d colour_slope = Eigen::Vector3d::Zero();   // dν per σ along the bone
  double correlation = 0;                                    // squared colour–position correlation
  int frames = 0;
};

// The colour covariance a blob can use: symmetric, eigenvalues at least the floor of a flat
// colour (sensor noise), so blob EM can always whiten it.
Eigen::Matrix3d usableColourCovariance(const Eigen::Matrix3d& m) {
  constexpr double kFloor = 1e-4;  // (0.01)²
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eigen(0.5 * (m + m.transpose()));
  return eigen.eigenvectors() * eigen.eigenvalues().cwiseMax(kFloor).asDiagonal() * eigen.eigenvectors().transpose();
}

void normaliseWeights(std::vector<AppearanceBlob>& blobs) {
  double total = 0;
  for (const auto& b : blobs) total += b.weight;
  for (auto& b : blobs) b.weight = total > 0 ? b.weight / total : 1.0 / blobs.size();
}

BlobEvidence gatherEvidence(const body::BodyModel& body, const AppearanceBlob& blob, int index,
                            const std::vector<std::vector<body::SegmentFrame>>& frames,
                            const std::vector<std::vector<ColourBlob>>& fits, double min_count) {
  const body::Segment& segment = body.segments()[blob.segment];
  const Eigen::Matrix3d bone_frame = boneFrame(segment);
  const double length = segment.bone.norm();
  BlobEvidence e;
  for (std::size_t f = 0; f < fits.size(); ++f) {
    const ColourBlob& fit = fits[f][index];
    if (!(fit.count >= min_count)) continue;
    const body::SegmentFrame& frame = frames[f][blob.segment];
    const Eigen::Matrix3d to_bone = (frame.rotation * bone_frame).transpose();  // world → bone frame
    const Eigen::Vector3d local = to_bone * (fit.shape.mean - frame.joint);
    const Eigen::Matrix3d cov = to_bone * fit.shape.cov * to_bone.transpose();
    const Eigen::Vector3d along = frame.rotation * bone_frame.col(0);
    const Eigen::Vector3d covariation = fit.cross_cov.transpose() * along;  // Cov(colour, b·x)
    const double along_variance = std::max(cov(0, 0), 1e-12);
    const double w = fit.count;
    e.count += w;
    e.weight += w * fit.weight;
    e.offset += w * local.x() / length;
    e.across += w * local.tail<2>();
    e.variance += w * cov.diagonal();
    e.colour_mean += w * fit.colour_mean;
    e.colour_second += w * (fit.colour_cov + fit.colour_mean * fit.colour_mean.transpose());
    e.colour_slope += w * covariation / std::sqrt(along_variance);
    e.correlation += w * covariation.squaredNorm() / (along_variance * std::max(fit.colour_cov.trace(), 1e-12));
    ++e.frames;
  }
  if (e.count > 0) {
    for (double* v : {&e.weight, &e.offset, &e.correlation}) *v /= e.count;
    e.variance /= e.count;
    e.across /= e.count;
    e.colour_mean /= e.count;
    e.colour_second /= e.count;
    e.colour_slope /= e.count;
  }
  return e;
}

void adopt(AppearanceBlob& blob, const BlobEvidence& e, bool geometry) {
  if (geometry) {
    blob.offset = e.offset;
    blob.across = e.across;
    blob.sigma = e.variance.cwiseSqrt();
    blob.weight = e.weight;
  }
  blob.colour_mean = e.colour_mean;
  blob.colour_cov = usableColourCovariance(e.colour_second - e.colour_mean * e.colour_mean.transpose());
}

// The two halves of a blob whose colour changes along its bone.
std::pair<AppearanceBlob, AppearanceBlob> split(const AppearanceBlob& blob, const BlobEvidence& e, double length) {
  AppearanceBlob near = blob, far = blob;
  const double shift = kHalfNormalMean * blob.sigma.x();
  near.offset -= shift / length;
  far.offset += shift / length;
  near.sigma.x() = far.sigma.x() = kHalfNormalSd * blob.sigma.x();
  const Eigen::Vector3d half_step = kStepPerSlope * e.colour_slope;
  near.colour_mean -= half_step;
  far.colour_mean += half_step;
  const Eigen::Matrix3d explained = half_step * half_step.transpose();
  near.colour_cov = far.colour_cov = usableColourCovariance(blob.colour_cov - explained);
  near.weight = far.weight = blob.weight / 2;
  near.from_split = far.from_split = true;
  return {near, far};
}

bool indistinguishable(const AppearanceBlob& a, const AppearanceBlob& b, double distance) {
  const double spread = std::sqrt(std::max((a.colour_cov + b.colour_cov).trace() / 6.0, 1e-12));
  return (a.colour_mean - b.colour_mean).norm() / spread < distance;
}

// Moment matching of two neighbours on one bone.
AppearanceBlob merge(const AppearanceBlob& a, const AppearanceBlob& b, double length) {
  const double wa = a.weight / (a.weight + b.weight), wb = 1 - wa;
  AppearanceBlob m = a;
  m.offset = wa * a.offset + wb * b.offset;
  m.across = wa * a.across + wb * b.across;
  const double spread = (a.offset - b.offset) * length;
  m.sigma = (wa * a.sigma.cwiseAbs2() + wb * b.sigma.cwiseAbs2()).cwiseSqrt();
  m.sigma.x() = std::sqrt(wa * a.sigma.x() * a.sigma.x() + wb * b.sigma.x() * b.sigma.x() + wa * wb * spread * spread);
  m.colour_mean = wa * a.colour_mean + wb * b.colour_mean;
  const Eigen::Vector3d d = a.colour_mean - b.colour_mean;
  m.colour_cov = usableColourCovariance(wa * a.colour_cov + wb * b.colour_cov + wa * wb * d * d.transpose());
  m.weight = a.weight + b.weight;
  return m;
}

}  // namespace

Eigen::Matrix3d boneFrame(const body::Segment& segment) {
  const Eigen::Vector3d e1 = segment.bone.normalized();
  const Eigen::Vector3d reference = std::abs(e1.x()) > 0.9 ? Eigen::Vector3d::UnitY() : Eigen::Vector3d::UnitX();
  const Eigen::Vector3d e2 = (reference - reference.dot(e1) * e1).normalized();
  Eigen::Matrix3d frame;
  frame << e1, e2, e1.cross(e2);
  return frame;
}

AppearanceModel AppearanceModel::fromLayout(const body::BodyModel& body) {
  AppearanceModel model;
  for (const body::BlobLayout& layout : body.blobs()) {
    AppearanceBlob blob;
    blob.segment = layout.segment;
    blob.offset = layout.offset;
    blob.across = layout.across;
    blob.sigma = layout.sigma;
    blob.weight = layout.weight > 0 ? layout.weight : layout.sigma.prod();  // a filled ellipsoid's voxels ∝ its volume
    model.blobs_.push_back(blob);
  }
  if (model.blobs_.empty()) throw Error("the body model has no blob layout");
  normaliseWeights(model.blobs_);
  model.prepare(body);
  return model;
}

void AppearanceModel::prepare(const body::BodyModel& body) {
  local_mean_.clear();
  local_cov_.clear();
  for (const AppearanceBlob& blob : blobs_) {
    const body::Segment& segment = body.segments().at(blob.segment);
    const Eigen::Matrix3d frame = boneFrame(segment);
    local_mean_.push_back(blob.offset * segment.bone + frame.rightCols<2>() * blob.across);
    local_cov_.push_back(frame * blob.sigma.cwiseAbs2().asDiagonal() * frame.transpose());
  }
}

std::vector<ColourBlob> AppearanceModel::place(const std::vector<body::SegmentFrame>& frames) const {
  std::vector<Blob> shapes(blobs_.size());
  placeShapes(frames, shapes);
  std::vector<ColourBlob> out(blobs_.size());
  for (std::size_t i = 0; i < blobs_.size(); ++i) {
    out[i].weight = blobs_[i].weight;
    out[i].shape = shapes[i].shape;
    out[i].colour_mean = blobs_[i].colour_mean;
    out[i].colour_cov = blobs_[i].colour_cov;
  }
  return out;
}

std::vector<body::ModelPoint> AppearanceModel::centres() const {
  std::vector<body::ModelPoint> points;
  for (std::size_t i = 0; i < blobs_.size(); ++i) points.push_back({blobs_[i].segment, false, local_mean_[i]});
  return points;
}

void AppearanceModel::placeShapes(const std::vector<body::SegmentFrame>& frames, std::span<Blob> out) const {
  for (std::size_t i = 0; i < blobs_.size(); ++i) {
    const body::SegmentFrame& frame = frames[blobs_[i].segment];
    out[i].shape.mean = frame.joint + frame.rotation * local_mean_[i];
    out[i].shape.cov = frame.rotation * local_cov_[i] * frame.rotation.transpose();
    out[i].weight = blobs_[i].weight;
  }
}

int AppearanceModel::learn(const body::BodyModel& body, const std::vector<std::vector<body::SegmentFrame>>& frames,
                           const std::vector<std::vector<ColourBlob>>& fits, const SplitMergeOptions& options) {
  if (frames.size() != fits.size()) throw Error("appearance learning: one set of segment frames per fit");
  for (const auto& fit : fits) {
    if (fit.size() != blobs_.size()) throw Error("appearance learning: a fit must have one blob per model blob");
  }
  std::vector<AppearanceBlob> next;
  int changes = 0;
  for (std::size_t i = 0; i < blobs_.size(); ++i) {
    AppearanceBlob blob = blobs_[i];
    const BlobEvidence e = gatherEvidence(body, blob, static_cast<int>(i), frames, fits, options.min_count);
    if (e.frames == 0) {  // never seen enough: keep what we had
      next.push_back(blob);
      continue;
    }
    adopt(blob, e, !options.keep_layout_geometry || blob.from_split);
    const double step = 2 * kStepPerSlope * e.colour_slope.norm();
    if (options.split && e.correlation > options.split_correlation && step > options.min_colour_step) {
      const auto [near, far] = split(blob, e, body.segments()[blob.segment].bone.norm());
      next.push_back(near);
      next.push_back(far);
      ++changes;
    } else {
      next.push_back(blob);
    }
  }
  // Merge back neighbouring split blobs of one bone whose colours turned out the same.
  std::vector<AppearanceBlob> merged;
  for (const AppearanceBlob& blob : next) {
    if (!merged.empty()) {
      AppearanceBlob& last = merged.back();
      if (last.segment == blob.segment && last.from_split && blob.from_split &&
          indistinguishable(last, blob, options.merge_distance)) {
        last = merge(last, blob, body.segments()[blob.segment].bone.norm());
        ++changes;
        continue;
      }
    }
    merged.push_back(blob);
  }
  blobs_ = std::move(merged);
  normaliseWeights(blobs_);
  learned_ = true;
  prepare(body);
  return changes;
}

std::string AppearanceModel::layoutLines(const body::BodyModel& body) const {
  std::string text = "# blob SEGMENT OFFSET_ALONG_BONE(fraction) SIGMA_ALONG SIGMA_ACROSS_1 SIGMA_ACROSS_2 ACROSS_2 ACROSS_3 (m) WEIGHT\n";
  // Sizes and weights to 4 significant digits, never printed as 0 (the parser wants them > 0).
  for (const AppearanceBlob& b : blobs_) {
    text += fmt::format("blob {:<11} {:7.4f} {:.4g} {:.4g} {:.4g} {:7.4f} {:7.4f} {:.4g}\n", body.segments()[b.segment].name, b.offset,
                        b.sigma.x(), b.sigma.y(), b.sigma.z(), b.across.x(), b.across.y(), b.weight);
  }
  return text;
}

void AppearanceModel::save(const std::filesystem::path& path, const body::BodyModel& body) const {
  std::ofstream out(path);
  if (!out) throw Error(fmt::format("{}: cannot write", path.string()));
  out << "pirouette-appearance 2\n"
         "# The appearance model (paper §5.1), host/vision/appearance.h. learned: 0 = the layout's defaults.\n"
      << "learned " << (learned_ ? 1 : 0) << "\n"
      << "# blob SEGMENT OFFSET ACROSS_2 ACROSS_3 SIGMA_ALONG SIGMA_ACROSS_1 SIGMA_ACROSS_2 WEIGHT R G B "
         "CRR CGG CBB CRG CRB CGB FROM_SPLIT\n";
  for (const AppearanceBlob& b : blobs_) {
    const Eigen::Matrix3d& c = b.colour_cov;
    out << fmt::format("blob {} {:.6g} {:.6g} {:.6g} {:.6g} {:.6g} {:.6g} {:.6g} {:.6g} {:.6g} {:.6g} {:.6g} {:.6g} {:.6g} {:.6g} {:.6g} {:.6g} {}\n",
                       body.segments()[b.segment].name, b.offset, b.across.x(), b.across.y(), b.sigma.x(), b.sigma.y(), b.sigma.z(), b.weight,
                       b.colour_mean.x(), b.colour_mean.y(), b.colour_mean.z(), c(0, 0), c(1, 1), c(2, 2), c(0, 1),
                       c(0, 2), c(1, 2), b.from_split ? 1 : 0);
  }
  if (!out.flush()) throw Error(fmt::format("{}: cannot write", path.string()));
}

AppearanceModel AppearanceModel::load(const std::filesystem::path& path, const body::BodyModel& body) {
  return parse(readTextFile(path), path.string(), body);
}

AppearanceModel AppearanceModel::parse(std::string_view text, const std::string& source_name, const body::BodyModel& body) {
  const TextLines file(text, source_name);
  // Version 1 had no offset across the bone.
  const int version = file.expectHeader("pirouette-appearance", 1, 2);
  const std::size_t first = version >= 2 ? 5 : 3;  // the field of SIGMA_ALONG
  AppearanceModel model;
  for (std::size_t l = 1; l < file.lines().size(); ++l) {
    const TextLine& line = file.lines()[l];
    if (line.fields[0] == "learned") {
      file.expectFieldCount(line, 2);
      model.learned_ = file.number(line, 1) != 0;
      continue;
    }
    if (line.fields[0] != "blob") file.fail(line, fmt::format("unknown entry '{}' (expected learned or blob)", line.fields[0]));
    file.expectFieldCount(line, first + 14);
    AppearanceBlob b;
    b.segment = body.findSegment(line.fields[1]);
    if (b.segment < 0) file.fail(line, fmt::format("the body model has no segment '{}'", line.fields[1]));
    b.offset = file.number(line, 2);
    if (version >= 2) b.across = {file.number(line, 3), file.number(line, 4)};
    b.sigma = file.vector3(line, first);
    b.weight = file.number(line, first + 3);
    b.colour_mean = file.vector3(line, first + 4);
    const Eigen::Vector3d diag = file.vector3(line, first + 7), off = file.vector3(line, first + 10);
    b.colour_cov << diag.x(), off.x(), off.y(), off.x(), diag.y(), off.z(), off.y(), off.z(), diag.z();
    b.from_split = file.number(line, first + 13) != 0;
    if (!(b.sigma.array() > 0).all() || !b.sigma.allFinite()) file.fail(line, "blob sizes must be finite and > 0");
    if (!(b.weight > 0) || !std::isfinite(b.weight)) file.fail(line, "the weight must be finite and > 0");
    if (!std::isfinite(b.offset) || !b.across.allFinite() || !b.colour_mean.allFinite())
      file.fail(line, "offsets and colour must be finite");
    if (!isSymmetricPositiveDefinite(b.colour_cov)) file.fail(line, "the colour covariance is not positive definite");
    model.blobs_.push_back(b);
  }
  if (model.blobs_.empty()) throw fileError(source_name, 1, "no blobs");
  normaliseWeights(model.blobs_);
  model.prepare(body);
  return model;
}

}  // namespace pirouette::vision
