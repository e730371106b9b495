#include "vision/appearance.h"

#include <filesystem>
#include <fstream>

#include <Eigen/Eigenvalues>
#include <gtest/gtest.h>

#include "core/error.h"
#include "support/mutate.h"
#include "support/test_seed.h"

namespace pirouette::vision {
namespace {

const body::BodyModel& body() { return body::BodyModel::builtin(); }

Eigen::VectorXd randomPose(Rng& rng) {
  const Eigen::VectorXd lo = body().lowerBounds(), hi = body().upperBounds();
  Eigen::VectorXd pose(body().poseSize());
  for (int i = 0; i < pose.size(); ++i) pose[i] = i < 6 ? rng.uniform(-1, 1) : rng.uniform(lo[i], hi[i]);
  return pose;
}

// The moments blob EM would report for points it owns entirely (responsibility 1).
ColourBlob momentsOf(const std::vector<Eigen::Vector3d>& points, const std::vector<Eigen::Vector3d>& colours) {
  ColourBlob fit;
  const double n = static_cast<double>(points.size());
  fit.count = n;
  fit.shape.mean.setZero();
  fit.colour_mean.setZero();
  for (std::size_t i = 0; i < points.size(); ++i) fit.shape.mean += points[i] / n, fit.colour_mean += colours[i] / n;
  fit.shape.cov.setZero();
  fit.colour_cov.setZero();
  fit.cross_cov.setZero();
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d dx = points[i] - fit.shape.mean, dc = colours[i] - fit.colour_mean;
    fit.shape.cov += dx * dx.transpose() / n;
    fit.colour_cov += dc * dc.transpose() / n;
    fit.cross_cov += dx * dc.transpose() / n;
  }
  return fit;
}

// Points of a model blob's Gaussian, coloured by `paint(position along the bone, in σ)`.
template <typename Paint>
ColourBlob sampledFit(const AppearanceModel& model, std::size_t blob, const std::vector<body::SegmentFrame>& frames,
                      Paint paint, Rng& rng) {
  const ColourBlob placed = model.place(frames)[blob];
  const Eigen::Vector3d along = frames[model.blobs()[blob].segment].rotation *
                                boneFrame(body().segments()[model.blobs()[blob].segment]).col(0);
  const Eigen::Matrix3d root = placed.shape.cov.llt().matrixL();
  const double sd_along = std::sqrt(along.dot(placed.shape.cov * along));
  std::vector<Eigen::Vector3d> points, colours;
  for (int i = 0; i < 600; ++i) {
    const Eigen::Vector3d x = placed.shape.mean + root * Eigen::Vector3d(rng.normal(), rng.normal(), rng.normal());
    points.push_back(x);
    colours.push_back(paint(along.dot(x - placed.shape.mean) / sd_along) +
                      Eigen::Vector3d(rng.normal(0, 0.02), rng.normal(0, 0.02), rng.normal(0, 0.02)));
  }
  return momentsOf(points, colours);
}

TEST(Appearance, BlobsSitOnTheirBonesWithTheirSizes) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const AppearanceModel model = AppearanceModel::fromLayout(body());
  ASSERT_EQ(model.size(), body().blobs().size());
  const auto frames = body::forwardKinematics(body(), randomPose(rng));
  const auto placed = model.place(frames);
  double layout_weights = 0;
  for (const body::BlobLayout& layout : body().blobs()) layout_weights += layout.weight;
  for (std::size_t i = 0; i < model.size(); ++i) {
    const AppearanceBlob& blob = model.blobs()[i];
    const body::BlobLayout& layout = body().blobs()[i];
    const body::SegmentFrame& f = frames[blob.segment];
    // At the offset's fraction of the line from the joint to the bone's end, moved off it by
    // the layout's offset across the bone along the bone frame's e₂ and e₃.
    const Eigen::Matrix3d bone_frame = f.rotation * boneFrame(body().segments()[blob.segment]);
    const Eigen::Vector3d expected_mean =
        f.joint + layout.offset * (f.end - f.joint) + bone_frame.col(1) * layout.across.x() + bone_frame.col(2) * layout.across.y();
    EXPECT_LT((placed[i].shape.mean - expected_mean).norm(), 1e-9) << i;
    EXPECT_GT(layout.across.norm(), 0.0) << i;  // a check of the asset: the measured layout has no blob exactly on its bone
    EXPECT_NEAR(blob.weight, layout.weight / layout_weights, 1e-12) << i;
    // Variance σ₁² along the bone, and the three variances as the eigenvalues.
    const Eigen::Vector3d bone = (f.end - f.joint).normalized();
    EXPECT_NEAR(bone.dot(placed[i].shape.cov * bone), blob.sigma.x() * blob.sigma.x(), 1e-12) << i;
    Eigen::Vector3d eig = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(placed[i].shape.cov).eigenvalues();
    Eigen::Vector3d expected = blob.sigma.cwiseAbs2();
    std::sort(expected.data(), expected.data() + 3);
    EXPECT_LT((eig - expected).cwiseAbs().maxCoeff(), 1e-12) << i;
  }
}

// A body file without weights: the layout's blobs weigh in proportion to their volumes.
TEST(Appearance, ALayoutWithoutWeightsWeighsBlobsByVolume) {
  const body::BodyModel model = body::BodyModel::parse(
      "pirouette-body 1\nsegment pelvis - 0 0 0 0 0 0.1\nsegment leg pelvis 0 0 0 0 0 -0.4\n"
      "blob pelvis 0 0.1 0.1 0.1\nblob leg 0.5 0.2 0.05 0.05\n",
      "m.body");
  const AppearanceModel layout = AppearanceModel::fromLayout(model);
  ASSERT_EQ(layout.size(), 2u);
  EXPECT_NEAR(layout.blobs()[0].weight, 0.001 / (0.001 + 0.0005), 1e-12);
  EXPECT_NEAR(layout.blobs()[1].weight, 0.0005 / (0.001 + 0.0005), 1e-12);
  EXPECT_EQ(layout.blobs()[1].across, Eigen::Vector2d::Zero());
}

// Fits that sit off the bone (the belly in front of the spine) move the model blob there: the
// learned blob lands where the fits were, in every pose, not only on the bone line.
TEST(Appearance, LearnsWhereBlobsSitAcrossTheBone) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  AppearanceModel model = AppearanceModel::fromLayout(body());
  const Eigen::Vector3d shift_local(0.0, 0.03, -0.02);  // m, in each blob's bone frame (e₂, e₃)
  auto shifted = [&](const AppearanceModel& m, const std::vector<body::SegmentFrame>& frames) {
    std::vector<ColourBlob> out = m.place(frames);
    for (std::size_t i = 0; i < out.size(); ++i) {
      const int segment = m.blobs()[i].segment;
      out[i].shape.mean += frames[segment].rotation * boneFrame(body().segments()[segment]) * shift_local;
    }
    return out;
  };
  std::vector<std::vector<body::SegmentFrame>> frames;
  std::vector<std::vector<ColourBlob>> fits;
  for (int f = 0; f < 4; ++f) {
    frames.push_back(body::forwardKinematics(body(), randomPose(rng)));
    std::vector<ColourBlob> fit = shifted(model, frames.back());
    for (ColourBlob& b : fit) b.count = 100, b.colour_cov = Eigen::Matrix3d::Identity() * 1e-3;
    fits.push_back(fit);
  }
  const AppearanceModel layout = model;
  ASSERT_EQ(model.learn(body(), frames, fits), 0);
  const auto test_frames = body::forwardKinematics(body(), randomPose(rng));
  const auto expected = shifted(layout, test_frames), placed = model.place(test_frames);
  for (std::size_t i = 0; i < placed.size(); ++i) EXPECT_LT((placed[i].shape.mean - expected[i].shape.mean).norm(), 1e-9) << i;
}

// SplitMergeOptions::keep_layout_geometry: the same shifted fits move no blob, and the colours
// are still learned.
TEST(Appearance, KeepingTheLayoutGeometryLearnsOnlyTheColours) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const AppearanceModel layout = AppearanceModel::fromLayout(body());
  const Eigen::Vector3d shift_local(0.02, 0.03, -0.02);  // m, in each blob's bone frame
  const Eigen::Vector3d colour(0.7, 0.2, 0.1);
  std::vector<std::vector<body::SegmentFrame>> frames;
  std::vector<std::vector<ColourBlob>> fits;
  for (int f = 0; f < 4; ++f) {
    frames.push_back(body::forwardKinematics(body(), randomPose(rng)));
    std::vector<ColourBlob> fit = layout.place(frames.back());
    for (std::size_t i = 0; i < fit.size(); ++i) {
      const int segment = layout.blobs()[i].segment;
      fit[i].shape.mean += frames.back()[segment].rotation * boneFrame(body().segments()[segment]) * shift_local;
      fit[i].shape.cov *= 1.5;
      fit[i].weight = 1.0 / static_cast<double>(fit.size());
      fit[i].count = 100;
      fit[i].colour_mean = colour;
      fit[i].colour_cov = Eigen::Matrix3d::Identity() * 1e-3;
    }
    fits.push_back(fit);
  }
  SplitMergeOptions keep;
  keep.keep_layout_geometry = true;
  AppearanceModel kept = layout, learned = layout;
  ASSERT_EQ(kept.learn(body(), frames, fits, keep), 0);
  ASSERT_EQ(learned.learn(body(), frames, fits), 0);
  ASSERT_EQ(kept.size(), layout.size());
  const auto test_frames = body::forwardKinematics(body(), randomPose(rng));
  const auto expected = layout.place(test_frames), placed = kept.place(test_frames), moved = learned.place(test_frames);
  for (std::size_t i = 0; i < placed.size(); ++i) {
    EXPECT_LT((placed[i].shape.mean - expected[i].shape.mean).norm(), 1e-9) << i;
    EXPECT_LT((placed[i].shape.cov - expected[i].shape.cov).norm(), 1e-9) << i;
    EXPECT_NEAR(placed[i].weight, expected[i].weight, 1e-12) << i;
    EXPECT_GT((moved[i].shape.mean - expected[i].shape.mean).norm(), 0.03) << i;  // the fits did say move
    EXPECT_LT((kept.blobs()[i].colour_mean - colour).norm(), 1e-9) << i;
  }
  EXPECT_TRUE(kept.learned());
}

// The studio's subject: an upper arm half sleeve (blue) half skin; everything else plain. Fits
// of every model blob in six random poses.
const Eigen::Vector3d kSleeveBlue(0.12, 0.30, 0.80), kSkin(0.86, 0.63, 0.52);

struct SleeveFits {
  int arm = 0;  // the two-coloured segment
  std::vector<std::vector<body::SegmentFrame>> frames;
  std::vector<std::vector<ColourBlob>> fits;
};

SleeveFits sleeveFits(const AppearanceModel& model, Rng& rng) {
  SleeveFits out;
  out.arm = body().findSegment("l_upper_arm");
  for (int f = 0; f < 6; ++f) {
    out.frames.push_back(body::forwardKinematics(body(), randomPose(rng)));
    std::vector<ColourBlob> fit;
    for (std::size_t i = 0; i < model.size(); ++i) {
      const bool sleeve = model.blobs()[i].segment == out.arm;
      fit.push_back(sampledFit(model, i, out.frames.back(), [&](double t) { return sleeve && t < 0 ? kSleeveBlue : kSkin; }, rng));
    }
    out.fits.push_back(fit);
  }
  return out;
}

TEST(Appearance, SplitsATwoColouredSegmentAndNotAPlainOne) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  AppearanceModel model = AppearanceModel::fromLayout(body());
  SleeveFits sleeve = sleeveFits(model, rng);
  auto& [arm, frames, fits] = sleeve;
  const Eigen::Vector3d &blue = kSleeveBlue, &skin = kSkin;
  const std::size_t before = model.size();
  EXPECT_EQ(model.learn(body(), frames, fits), 1);
  ASSERT_EQ(model.size(), before + 1);
  std::vector<const AppearanceBlob*> on_arm;
  for (const AppearanceBlob& b : model.blobs()) {
    if (b.segment == arm) on_arm.push_back(&b);
  }
  ASSERT_EQ(on_arm.size(), 2u);
  const AppearanceBlob& near = on_arm[0]->offset < on_arm[1]->offset ? *on_arm[0] : *on_arm[1];
  const AppearanceBlob& far = &near == on_arm[0] ? *on_arm[1] : *on_arm[0];
  EXPECT_LT((near.colour_mean - blue).norm(), 0.15);  // the shoulder end is the sleeve
  EXPECT_LT((far.colour_mean - skin).norm(), 0.15);
  EXPECT_TRUE(model.learned());

  // Refitted with its two blobs, the arm is settled: a second round changes nothing.
  for (std::size_t f = 0; f < frames.size(); ++f) {
    fits[f].clear();
    for (std::size_t i = 0; i < model.size(); ++i) {
      const Eigen::Vector3d colour = model.blobs()[i].segment == arm ? model.blobs()[i].colour_mean : skin;
      fits[f].push_back(sampledFit(model, i, frames[f], [&](double) { return colour; }, rng));
    }
  }
  EXPECT_EQ(model.learn(body(), frames, fits), 0);
}

// Measuring a layout (SplitMergeOptions::split false): the same two-coloured arm that splits by
// default keeps its one blob, and every blob stays where its fits (drawn from it) put it.
TEST(Appearance, WithoutSplitsTheBlobsKeepTheirNumber) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  AppearanceModel model = AppearanceModel::fromLayout(body());
  const SleeveFits sleeve = sleeveFits(model, rng);
  const auto& frames = sleeve.frames;
  const auto& fits = sleeve.fits;
  const std::vector<AppearanceBlob> before = model.blobs();
  AppearanceModel with_splits = model;  // the same fits split the sleeve by default
  EXPECT_EQ(with_splits.learn(body(), frames, fits), 1);
  EXPECT_EQ(with_splits.size(), before.size() + 1);
  SplitMergeOptions no_split;
  no_split.split = false;
  EXPECT_EQ(model.learn(body(), frames, fits, no_split), 0);
  ASSERT_EQ(model.size(), before.size());
  for (std::size_t i = 0; i < model.size(); ++i) {
    EXPECT_EQ(model.blobs()[i].segment, before[i].segment) << i;
    EXPECT_FALSE(model.blobs()[i].from_split) << i;
    // Fits sampled from the blob itself (600 points): the geometry stays within sampling noise.
    EXPECT_NEAR(model.blobs()[i].offset, before[i].offset, 0.1) << i;
  }
  EXPECT_TRUE(model.learned());
}

// The layout knows no geometry for the halves of a split: with keep_layout_geometry they
// learn theirs (the sleeve's halves move to where their fits are), the other blobs keep the
// layout's, and the model splits as the default one does.
TEST(Appearance, KeepingTheLayoutGeometrySplitsAndLearnsTheHalves) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const AppearanceModel layout = AppearanceModel::fromLayout(body());
  SleeveFits sleeve = sleeveFits(layout, rng);
  SplitMergeOptions keep;
  keep.keep_layout_geometry = true;
  AppearanceModel kept = layout, learned = layout;
  ASSERT_EQ(kept.learn(body(), sleeve.frames, sleeve.fits, keep), 1);
  ASSERT_EQ(learned.learn(body(), sleeve.frames, sleeve.fits), 1);
  ASSERT_EQ(kept.size(), learned.size());
  // Second round: fits drawn from the learned model, every blob 3 cm along e₂.
  std::vector<std::vector<ColourBlob>> fits;
  for (const auto& frames : sleeve.frames) {
    std::vector<ColourBlob> fit = learned.place(frames);
    for (std::size_t i = 0; i < fit.size(); ++i) {
      const int segment = learned.blobs()[i].segment;
      fit[i].shape.mean += frames[segment].rotation * boneFrame(body().segments()[segment]) * Eigen::Vector3d(0, 0.03, 0);
      fit[i].count = 100;
      fit[i].cross_cov.setZero();
      fit[i].colour_cov = Eigen::Matrix3d::Identity() * 1e-3;
    }
    fits.push_back(fit);
  }
  ASSERT_EQ(kept.learn(body(), sleeve.frames, fits, keep), 0);
  std::size_t from = 0;  // the layout blob that kept blob i came from (the two halves: the same)
  for (std::size_t i = 0; i < kept.size(); ++i) {
    const AppearanceBlob& b = kept.blobs()[i];
    EXPECT_EQ(b.segment, learned.blobs()[i].segment) << i;
    EXPECT_EQ(b.from_split, b.segment == sleeve.arm) << i;
    const double expected = b.from_split ? learned.blobs()[i].across.x() + 0.03 : layout.blobs()[from].across.x();
    EXPECT_NEAR(b.across.x(), expected, 1e-9) << i;
    if (!b.from_split || kept.blobs()[i - 1].from_split) ++from;  // past a plain blob, or the second half
  }
  EXPECT_EQ(from, layout.size());
}

TEST(Appearance, SplitBlobsOfOneColourMergeBack) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  AppearanceModel model = AppearanceModel::fromLayout(body());
  const int arm = body().findSegment("l_upper_arm");
  const Eigen::Vector3d &blue = kSleeveBlue, &skin = kSkin;
  std::vector<std::vector<body::SegmentFrame>> frames = {body::forwardKinematics(body(), randomPose(rng))};
  auto fitsPainted = [&](bool two_coloured) {
    std::vector<std::vector<ColourBlob>> fits(1);
    for (std::size_t i = 0; i < model.size(); ++i) {
      const bool sleeve = model.blobs()[i].segment == arm && two_coloured;
      fits[0].push_back(sampledFit(model, i, frames[0], [&](double t) { return sleeve && t < 0 ? blue : skin; }, rng));
    }
    return fits;
  };
  ASSERT_EQ(model.learn(body(), frames, fitsPainted(true)), 1);
  const std::size_t split_size = model.size();
  // The subject changed into a plain shirt: the two halves look alike and merge.
  EXPECT_EQ(model.learn(body(), frames, fitsPainted(false)), 1);
  EXPECT_EQ(model.size(), split_size - 1);
}

TEST(Appearance, SavesAndLoadsItself) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  AppearanceModel model = AppearanceModel::fromLayout(body());
  const auto frames = body::forwardKinematics(body(), randomPose(rng));
  std::vector<ColourBlob> fit;
  for (std::size_t i = 0; i < model.size(); ++i)
    fit.push_back(sampledFit(model, i, frames, [&](double) { return Eigen::Vector3d(0.3, 0.5, 0.7); }, rng));
  model.learn(body(), {frames}, {fit});
  const auto path = std::filesystem::temp_directory_path() / ("appearance_" + std::to_string(seed) + ".txt");
  model.save(path, body());
  const AppearanceModel loaded = AppearanceModel::load(path, body());
  std::filesystem::remove(path);
  ASSERT_EQ(loaded.size(), model.size());
  EXPECT_TRUE(loaded.learned());
  const auto a = model.place(frames), b = loaded.place(frames);
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_LT((a[i].shape.mean - b[i].shape.mean).norm(), 1e-5) << i;
    EXPECT_LT((a[i].colour_mean - b[i].colour_mean).norm(), 1e-5) << i;
    EXPECT_NEAR(a[i].weight, b[i].weight, 1e-5) << i;
  }
}

TEST(Appearance, MalformedFilesSayWhereAndNeverCrash) {
  const std::string good =
      "pirouette-appearance 1\nlearned 1\n"
      "blob l_thigh 0.5 0.11 0.07 0.07 0.2 0.5 0.1 0.1 0.01 0.01 0.01 0 0 0 0\n";
  EXPECT_NO_THROW(AppearanceModel::parse(good, "a.txt", body()));
  auto message = [&](const std::string& text) {
    try {
      AppearanceModel::parse(text, "a.txt", body());
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_EQ(message("pirouette-appearance 1\nblob nose 0.5 0.1 0.1 0.1 1 0.5 0.5 0.5 0.01 0.01 0.01 0 0 0 0\n"),
            "a.txt:2: the body model has no segment 'nose'");
  EXPECT_EQ(message("pirouette-appearance 1\nblob l_thigh 0.5 0.1 0.1 0.1 1 0.5 0.5 0.5 -1 0.01 0.01 0 0 0 0\n"),
            "a.txt:2: the colour covariance is not positive definite");
  EXPECT_EQ(message("pirouette-appearance 1\n"), "a.txt:1: no blobs");
  EXPECT_EQ(message("pirouette-appearance 3\n"), "a.txt:1: pirouette-appearance version 3 is not supported (expected 1 to 2)");
  // Version 2 has the offset across the bone after the one along it; version 1 (above) has none.
  const std::string version2 =
      "pirouette-appearance 2\nlearned 1\n"
      "blob l_thigh 0.5 0.02 -0.01 0.11 0.07 0.07 0.2 0.5 0.1 0.1 0.01 0.01 0.01 0 0 0 0\n";
  EXPECT_DOUBLE_EQ(AppearanceModel::parse(version2, "a.txt", body()).blobs()[0].across.x(), 0.02);
  EXPECT_EQ(message("pirouette-appearance 2\nblob l_thigh 0.5 0.11 0.07 0.07 0.2 0.5 0.1 0.1 0.01 0.01 0.01 0 0 0 0\n"),
            "a.txt:2: 'blob' takes 18 fields, found 16");
  std::mt19937_64 rng(7);
  const std::vector<std::string> tokens = {"blob ", "learned ", "nan ", "-1 ", "1e999 ", "\n", "l_thigh "};
  for (int i = 0; i < 2000; ++i) {
    try {
      AppearanceModel::parse(testing::mutate(i % 2 ? good : version2, tokens, rng), "mutant.txt", body());
    } catch (const Error&) {
    }
  }
}

}  // namespace
}  // namespace pirouette::vision
