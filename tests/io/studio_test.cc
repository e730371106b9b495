// The synthetic studio: ray casting against independent geometry, rigs that see the whole
// capture volume, and rendered sequences checked through OpenCV (calibration read back,
// cv::projectPoints of the ground truth onto the rendered foreground).
#include "io/studio.h"

#include <filesystem>
#include <fstream>
#include <random>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/eigen.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "body/kinematics.h"
#include "core/error.h"
#include "io/render_sequence.h"
#include "io/rig.h"
#include "io/sequence.h"
#include "support/mutate.h"
#include "support/test_seed.h"
#include "vision/background.h"

namespace pirouette::io {
namespace {

namespace fs = std::filesystem;

// A round cone is the union of the spheres whose centres and radii interpolate its ends, so
// a point is inside when one of them (sampled densely) contains it.
bool insideRoundCone(const Eigen::Vector3f& p, const Eigen::Vector3f& a, const Eigen::Vector3f& b, float ra, float rb) {
  for (int i = 0; i <= 400; ++i) {
    const float s = i / 400.0f;
    if ((p - (a + s * (b - a))).norm() <= ra + s * (rb - ra)) return true;
  }
  return false;
}

PlacedCapsule roundCapsule(const Eigen::Vector3f& a, const Eigen::Vector3f& b, float ra, float rb) {
  PlacedCapsule capsule;
  capsule.a = a, capsule.b = b, capsule.radius_a = ra, capsule.radius_b = rb;
  const Eigen::Vector3f axis = (b - a).normalized();
  const Eigen::Vector3f width = axis.unitOrthogonal(), depth = axis.cross(width);
  capsule.to_local.row(0) = axis, capsule.to_local.row(1) = width, capsule.to_local.row(2) = depth;
  return capsule;
}

TEST(Studio, CapsuleIntersectionMatchesRayMarchingTheUnionOfSpheres) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f), radius(0.03f, 0.2f);
  int hits = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const Eigen::Vector3f a(0.3f * u(rng), 0.3f * u(rng), 0.3f * u(rng)), b(0.4f * u(rng), 0.4f * u(rng), 0.4f * u(rng));
    const float ra = radius(rng), rb = radius(rng);
    const PlacedCapsule capsule = roundCapsule(a, b, ra, rb);
    const Eigen::Vector3f origin = 2.0f * Eigen::Vector3f(u(rng), u(rng), u(rng)).normalized();
    // Aim near the axis, so most rays hit and some graze or miss.
    const float s = 0.5f + 0.7f * u(rng);
    const Eigen::Vector3f target = a + s * (b - a) + 0.15f * Eigen::Vector3f(u(rng), u(rng), u(rng));
    const Eigen::Vector3f direction = (target - origin).normalized();
    float marched = -1;
    // Everything lies within 1.1 m of the origin, which is 2 m out: march from 0.8 m on.
    for (float t = 0.8f; t < 3.2f; t += 5e-4f)
      if (insideRoundCone(origin + t * direction, a, b, ra, rb)) {
        marched = t;
        break;
      }
    RayHit hit;
    const bool found = intersectCapsule(capsule, origin, 3.0f * direction, hit);  // direction need not be unit
    ASSERT_EQ(found, marched >= 0) << "trial " << trial;
    if (!found) continue;
    ++hits;
    EXPECT_NEAR(3.0f * hit.t, marched, 1.5e-3f);
    // The normal is the gradient of the distance: it points away from the nearest inner sphere.
    const Eigen::Vector3f point = origin + 3.0f * hit.t * direction;
    EXPECT_FALSE(insideRoundCone(point + 2e-3f * hit.normal, a, b, ra, rb));
    EXPECT_TRUE(insideRoundCone(point - 2e-3f * hit.normal, a, b, ra, rb));
  }
  EXPECT_GT(hits, 100);  // most rays hit: the test is not vacuous
}

TEST(Studio, CapsuleDistanceHasTheSignOfTheUnionOfSpheres) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f), radius(0.03f, 0.2f);
  for (int trial = 0; trial < 100; ++trial) {
    const Eigen::Vector3f a(0.3f * u(rng), 0.3f * u(rng), 0.3f * u(rng)), b(0.4f * u(rng), 0.4f * u(rng), 0.4f * u(rng));
    const float ra = radius(rng), rb = radius(rng);
    const PlacedCapsule capsule = roundCapsule(a, b, ra, rb);
    for (int i = 0; i < 50; ++i) {
      const Eigen::Vector3f p(0.6f * u(rng), 0.6f * u(rng), 0.6f * u(rng));
      const float distance = capsuleDistance(capsule, p);
      if (std::abs(distance) < 2e-3f) continue;  // too close to the surface for the sampled truth
      EXPECT_EQ(distance < 0, insideRoundCone(p, a, b, ra, rb)) << "distance " << distance;
    }
  }
}

TEST(Studio, FlattenedCapsulesScaleTheirDepth) {
  PlacedCapsule capsule = roundCapsule({0, 0, 0}, {1, 0, 0}, 0.2f, 0.2f);
  capsule.to_local.row(2) /= 0.5f;  // depth (here z) half the width
  RayHit hit;
  ASSERT_TRUE(intersectCapsule(capsule, {0.5f, 0, 5}, {0, 0, -1}, hit));
  EXPECT_NEAR(hit.t, 5.0f - 0.1f, 1e-5f);
  ASSERT_TRUE(intersectCapsule(capsule, {0.5f, 5, 0}, {0, -1, 0}, hit));
  EXPECT_NEAR(hit.t, 5.0f - 0.2f, 1e-5f);
  EXPECT_TRUE(hit.normal.isApprox(Eigen::Vector3f::UnitY(), 1e-5f));
}

TEST(Studio, EveryGroundTruthPointIsInsideTheSubjectsSurface) {
  PIROUETTE_FRESH_SEED(seed);
  const body::BodyModel& model = body::BodyModel::builtin();
  const SubjectSurface surface = SubjectSurface::builtin(model);
  const Studio studio(model, surface, {vision::lookAtCamera("c", {4, 0, 1}, {0, 0, 1}, 32, 24, 1.0)}, {});
  std::mt19937_64 rng(seed);
  const Eigen::VectorXd lo = model.lowerBounds(), hi = model.upperBounds();
  for (int trial = 0; trial < 50; ++trial) {
    Eigen::VectorXd pose = model.restPose();
    for (int i = body::kRootDofs; i < pose.size(); ++i) pose[i] = std::uniform_real_distribution<double>(lo[i], hi[i])(rng);
    const auto capsules = studio.place(pose);
    const auto frames = body::forwardKinematics(model, pose);
    for (const auto& [name, point] : groundTruthPoints(model)) {
      const Eigen::Vector3f p = body::pointPosition(frames, point).cast<float>();
      // Inside some capsule, tested in the capsule's frame where its cross-section is round.
      bool inside = false;
      for (const PlacedCapsule& capsule : capsules) {
        const Eigen::Vector3f local = capsule.to_local * (p - capsule.a);
        const Eigen::Vector3f end = capsule.to_local * (capsule.b - capsule.a);
        inside = inside || insideRoundCone(local, Eigen::Vector3f::Zero(), end, capsule.radius_a, capsule.radius_b);
      }
      EXPECT_TRUE(inside) << name << " is outside the rendered body";
    }
  }
}

// No room surface may hide the subject from the shadow-tolerant foreground test: every pixel of
// each camera's learned background, against every material at every shade the key and ambient
// give it, is either outside the test's brightness range or off its colour line by more than
// the threshold. (A fresh-seed failure once found the hair's dark side hidden by a mauve
// cupboard that the old, albedo-distance rule let through.) The studio keeps one σ more than
// the threshold, which absorbs the colours' rounding to 8 bits and the learned mean's own
// noise here (σ/√32 = 0.35 grey levels, which tilts a dark surface's colour line: the residual
// moves by up to α times that).
TEST(Studio, NoRoomSurfaceCanHideTheSubjectFromTheForegroundTest) {
  PIROUETTE_FRESH_SEED(seed);
  const body::BodyModel& model = body::BodyModel::builtin();
  const SubjectSurface surface = SubjectSurface::builtin(model);
  const vision::CaptureVolume volume{{-1.2, -1.2, 0.0}, {1.2, 1.2, 2.2}};
  StudioOptions options;
  options.seed = seed;
  const Studio studio(model, surface, fitRig(Rig::load("paper4"), volume, 4), options);
  const Lighting light;
  const vision::BackgroundOptions test;
  const float sigma = std::max(options.noise_sigma, static_cast<float>(test.min_sigma));
  const float tolerance = (vision::chiQuantile(test.detection_rate) + 1.0f) * sigma;
  std::vector<cv::Vec3b> seen;  // every material at 12 shades, BGR
  for (const Material& material : surface.materials) {
    // Left out, as the studio leaves it out: a material so close to grey at its darkest that
    // only its darkness tells it from a neutral surface (the black shoes).
    const Eigen::Vector3f m = material.albedo;
    const float off_grey = 255.0f * light.ambient * (m - Eigen::Vector3f::Constant(m.mean())).norm();
    if (off_grey < tolerance) continue;
    for (int s = 0; s < 12; ++s) {
      const Eigen::Vector3f rgb = 255.0f * (light.ambient + light.key * s / 11.0f) * m;
      seen.emplace_back(cv::saturate_cast<std::uint8_t>(rgb.z()), cv::saturate_cast<std::uint8_t>(rgb.y()),
                        cv::saturate_cast<std::uint8_t>(rgb.x()));
    }
  }
  ASSERT_GE(seen.size(), 12u * 5) << "the builtin subject has five materials with colour";
  for (int c = 0; c < 4; ++c) {
    // The learned mean's own error eats into the studio's one-σ margin, amplified by the
    // brightness ratio α (up to 1/darkest_shadow) when the subject is brighter than the surface:
    // from 32 frames, a dark furniture band's mean 1.2 grey levels off (3.4 standard errors, one
    // pixel of the 300 000; one-sided p ≈ 3e-4) hid the blue shirt in ~1 run of 50. From 64
    // frames the same error is 4.8 standard errors (p ≈ 8e-7).
    std::vector<cv::Mat> empty;
    for (int b = 0; b < 64; ++b) empty.push_back(studio.renderBackground(c, -1 - b));
    const vision::BackgroundModel background = vision::BackgroundModel::learn(empty);
    const vision::ForegroundThresholds& thresholds = background.thresholds();
    int hidden = 0;
    for (vision::BackgroundPixel pixel : background.pixels()) {
      // The sensor's own noise, not each pixel's estimate of it (which spreads by ±30 % at
      // random, pixel by pixel: the carve's majority rule, half of a voxel's pixels, absorbs
      // that; a surface the test cannot see the subject against would not be absorbed).
      for (float& inv : pixel.inv_sigma) inv = 1.0f / sigma;
      for (const cv::Vec3b& colour : seen) hidden += !vision::BackgroundModel::isForeground(pixel, colour, thresholds);
    }
    EXPECT_EQ(hidden, 0) << "camera " << c << ": (pixel, material shade) pairs the test calls background";
  }
}

TEST(Rig, BuiltinRigsSeeTheWholeCaptureVolume) {
  for (const std::string& name : Rig::builtinNames()) {
    const Rig rig = Rig::load(name);
    const CaptureVolume volume{{-2.5, -1.0, 0.0}, {2.0, 1.5, 2.3}};
    const auto cameras = fitRig(rig, volume, static_cast<int>(rig.cameras.size()));
    ASSERT_EQ(cameras.size(), rig.cameras.size());
    for (const vision::Camera& camera : cameras) {
      for (int corner = 0; corner < 8; ++corner) {
        const Eigen::Vector3d p((corner & 1) ? volume.max.x() : volume.min.x(), (corner & 2) ? volume.max.y() : volume.min.y(),
                                (corner & 4) ? volume.max.z() : volume.min.z());
        const auto pixel = camera.project(p);
        ASSERT_TRUE(pixel) << name << " " << camera.name;
        EXPECT_GE(pixel->x(), 0);
        EXPECT_LE(pixel->x(), camera.width);
        EXPECT_GE(pixel->y(), 0);
        EXPECT_LE(pixel->y(), camera.height);
      }
      // Outside the volume: no camera stands where the subject may be.
      const Eigen::Vector3d centre = camera.centre();
      EXPECT_FALSE(centre.x() > volume.min.x() && centre.x() < volume.max.x() && centre.y() > volume.min.y() &&
                   centre.y() < volume.max.y());
    }
  }
  EXPECT_EQ(Rig::load("paper4").cameras.size(), 4u);
  EXPECT_EQ(Rig::load("ring8").cameras.size(), 8u);
}

TEST(Rig, MalformedRigsAreClearErrors) {
  const std::string good = "pirouette-rig 1\nsize 320 240\nfov 60\ncamera a 0 2\n";
  EXPECT_NO_THROW(Rig::parse(good, "good.rig"));
  for (const std::string& bad : {std::string("pirouette-rig 1\nsize 320 240\n"),  // no cameras
                                 std::string("pirouette-rig 1\nsize 0 240\ncamera a 0 2\n"),
                                 std::string("pirouette-rig 1\nsize 100000 240\ncamera a 0 2\n"),
                                 std::string("pirouette-rig 1\nfov 500\ncamera a 0 2\n"),
                                 std::string("pirouette-rig 1\ncamera a 0 2\ncamera a 90 2\n"),
                                 std::string("pirouette-rig 2\ncamera a 0 2\n"), std::string("pirouette-rig 1\nwhat 3\n")}) {
    EXPECT_THROW(Rig::parse(bad, "bad.rig"), Error) << bad;
  }
  try {
    Rig::parse("pirouette-rig 1\nsize 320 240\ncamera a zero 2\n", "x.rig");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("x.rig:3:"), std::string::npos) << e.what();
  }
  EXPECT_THROW(Rig::load("no-such-rig"), Error);
  EXPECT_THROW(fitRig(Rig::parse(good, "good.rig"), {}, 2), Error);  // more cameras than the rig has
}

TEST(RigFuzz, MutatedRigsAndSurfacesNeverCrash) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  const std::string rig = "pirouette-rig 1\nsize 320 240\nfov 62\ndistortion -0.06 0.01\narea 2.5 2.5\ncamera c0 15 2.3\n";
  const std::string surfaces =
      "pirouette-surfaces 1\nmaterial skin 0.8 0.6 0.5\ncapsule head skin 0 1 0.05 0.05 1 0 0 0\n";
  const std::vector<std::string> tokens{" ", "\n", "#", "-1", "1e309", "nan", "camera", "size", "capsule", "material", "0"};
  for (int i = 0; i < 2000; ++i) {
    try {
      Rig::parse(testing::mutate(rig, tokens, rng), "fuzz.rig");
    } catch (const Error&) {
    }
    try {
      SubjectSurface::parse(testing::mutate(surfaces, tokens, rng), "fuzz.surfaces", body::BodyModel::builtin());
    } catch (const Error&) {
    }
  }
}

// --- rendered sequences ---------------------------------------------------------------

class RenderedSequence : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = fs::temp_directory_path() / ("pirouette_render_" + std::to_string(::getpid()));
    fs::remove_all(root_);
    fs::create_directories(root_);
  }
  void TearDown() override { fs::remove_all(root_); }

  // A short, lively performance: the rest stance walking and waving about the origin.
  static Performance performance(int frames) {
    const body::BodyModel& model = body::BodyModel::builtin();
    Performance result{model, {}, 30.0, "test"};
    for (int f = 0; f < frames; ++f) {
      Eigen::VectorXd pose = model.restPose();
      pose.head<3>() = Eigen::Vector3d(0.4 * std::sin(0.2 * f), 0.1 * f, 0.98);
      pose[3] = 0.3 * f;
      pose[model.poseIndex("l_upper_arm.elevate")] = -0.8 + 0.1 * f;
      pose[model.poseIndex("r_thigh.flex")] = -0.5 * std::sin(0.4 * f);
      result.poses.push_back(pose);
    }
    return result;
  }

  static RenderOptions smallOptions() {
    RenderOptions options;
    options.width = 160;
    options.height = 120;
    options.background_frames = 3;
    options.studio.noise_sigma = 0.0f;
    return options;
  }

  fs::path root_;
};

std::vector<cv::Point2d> projectWithOpenCv(const cv::FileStorage& intri, const cv::FileStorage& extri, const std::string& name,
                                           const std::vector<cv::Point3d>& points) {
  cv::Mat K, dist, rvec, tvec;
  intri["K_" + name] >> K;
  intri["dist_" + name] >> dist;
  extri["R_" + name] >> rvec;
  extri["T_" + name] >> tvec;
  std::vector<cv::Point2d> pixels;
  cv::projectPoints(points, rvec, tvec, K, dist, pixels);
  return pixels;
}

TEST_F(RenderedSequence, GroundTruthProjectsOntoTheRenderedSubjectInEveryCamera) {
  const fs::path seq = root_ / "seq";
  const Performance take = performance(6);
  const RenderSummary summary = renderSequence(take, smallOptions(), seq);
  EXPECT_EQ(summary.frames, 6);
  EXPECT_EQ(summary.cameras, 4);

  cv::FileStorage intri((seq / "intri.yml").string(), cv::FileStorage::READ), extri((seq / "extri.yml").string(), cv::FileStorage::READ);
  std::vector<std::string> names;
  intri["names"] >> names;
  ASSERT_EQ(names.size(), 4u);
  // Ground truth from the CSV the sequence carries, grouped per frame.
  std::ifstream csv(seq / "groundtruth" / "joints3d.csv");
  std::string line;
  std::getline(csv, line);
  EXPECT_EQ(line, "frame,joint,x,y,z");
  std::vector<std::vector<cv::Point3d>> truth(6);
  int rows = 0;
  while (std::getline(csv, line)) {
    int frame;
    char joint[64];
    double x, y, z;
    ASSERT_EQ(std::sscanf(line.c_str(), "%d,%63[^,],%lf,%lf,%lf", &frame, joint, &x, &y, &z), 5) << line;
    truth.at(frame).emplace_back(x, y, z);
    ++rows;
  }
  EXPECT_EQ(rows, 6 * 19);
  for (const std::string& name : names) {
    const cv::Mat background = cv::imread((seq / "background" / name / "000000.png").string());
    ASSERT_EQ(background.cols, 160);
    ASSERT_EQ(background.rows, 120);
    for (int frame = 0; frame < 6; ++frame) {
      const cv::Mat image = cv::imread((seq / "images" / name / cv::format("%06d.png", frame)).string());
      const cv::Mat mask = cv::imread((seq / "groundtruth" / "masks" / name / cv::format("%06d.png", frame)).string(), cv::IMREAD_GRAYSCALE);
      ASSERT_FALSE(image.empty());
      ASSERT_FALSE(mask.empty());
      for (const cv::Point2d& p : projectWithOpenCv(intri, extri, name, truth[frame])) {
        const int x = static_cast<int>(std::lround(p.x)), y = static_cast<int>(std::lround(p.y));
        ASSERT_TRUE(x >= 1 && x < 159 && y >= 1 && y < 119) << name << " frame " << frame << " joint outside the image";
        // Foreground: the image differs from the empty scene (noise is off) and the mask
        // agrees. Joints lie inside the body, but the toes and wrists are within a pixel of
        // its outline here (1 px ≈ 4 cm), so the pixel or one of its neighbours must be.
        bool landed = false;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx)
            landed = landed || (image.at<cv::Vec3b>(y + dy, x + dx) != background.at<cv::Vec3b>(y + dy, x + dx) &&
                                mask.at<std::uint8_t>(y + dy, x + dx) == 255);
        EXPECT_TRUE(landed) << name << " frame " << frame << " joint at " << p;
      }
      // Outside the silhouette the frame is the empty scene, or the scene in the subject's
      // shadow (darker): nothing else changed.
      int shadow = 0;
      for (int y = 0; y < 120; ++y)
        for (int x = 0; x < 160; ++x) {
          if (mask.at<std::uint8_t>(y, x)) continue;
          const cv::Vec3b a = image.at<cv::Vec3b>(y, x), b = background.at<cv::Vec3b>(y, x);
          if (a == b) continue;
          ++shadow;
          for (int c = 0; c < 3; ++c) ASSERT_LE(a[c], b[c]) << "a brighter pixel outside the subject";
        }
      EXPECT_GT(shadow, 0) << "the subject casts a shadow on the floor";
    }
  }
  // The written calibration is what the renderer used: our reader agrees with OpenCV's.
  const auto cameras = vision::readCalibration(seq);
  EXPECT_EQ(cameras.size(), 4u);
  EXPECT_EQ(cameras[0].width, 160);
  const nlohmann::json meta = nlohmann::json::parse(std::ifstream(seq / "meta.json"));
  EXPECT_EQ(meta["frames"], 6);
  EXPECT_EQ(meta["fps"], 30.0);
  EXPECT_EQ(meta["capture_volume"].size(), 6u);
  EXPECT_FALSE(cv::imread((seq / "preview.png").string()).empty());
}

TEST_F(RenderedSequence, DeterministicUnderTheSeedAndBackgroundsHaveNoSubject) {
  RenderOptions options = smallOptions();
  options.cameras = 2;
  options.studio.noise_sigma = 3.0f;
  options.studio.flicker = 0.05f;
  const Performance take = performance(3);
  renderSequence(take, options, root_ / "a");
  renderSequence(take, options, root_ / "b");
  options.studio.seed = 2;
  renderSequence(take, options, root_ / "c");
  auto read = [&](const std::string& seq, const std::string& path) { return cv::imread((root_ / seq / path).string()); };
  for (const char* path : {"images/c0/000002.png", "background/c1/000001.png"}) {
    EXPECT_EQ(cv::norm(read("a", path), read("b", path), cv::NORM_INF), 0.0) << path;
    EXPECT_GT(cv::norm(read("a", path), read("c", path), cv::NORM_INF), 0.0) << path;
  }
  // Background frames differ from one another only by noise and flicker: no subject walks
  // through them (the subject is dozens of grey levels away from the walls behind it).
  const cv::Mat mask = cv::imread((root_ / "a/groundtruth/masks/c0/000000.png").string(), cv::IMREAD_GRAYSCALE);
  const cv::Mat frame = read("a", "images/c0/000000.png");
  cv::Mat background_sum = cv::Mat::zeros(frame.size(), CV_32FC3);
  for (int b = 0; b < 3; ++b) cv::accumulate(read("a", cv::format("background/c0/%06d.png", b)), background_sum);
  const cv::Mat background_mean = background_sum / 3.0;
  cv::Mat frame_float;
  frame.convertTo(frame_float, CV_32FC3);
  const double on_subject = cv::mean(cv::abs(frame_float - background_mean), mask)[0];
  EXPECT_GT(on_subject, 15.0);
  for (int b = 0; b < 3; ++b) {
    cv::Mat single;
    read("a", cv::format("background/c0/%06d.png", b)).convertTo(single, CV_32FC3);
    EXPECT_LT(cv::mean(cv::abs(single - background_mean), mask)[0], 0.35 * on_subject);
  }
}

// BMP frames (fast to read: 0.03 ms a 320×240 frame here against PNG's 2) hold the same
// pixels as PNG ones, and a sequence of them opens and reads like any other.
TEST_F(RenderedSequence, BmpFramesHoldThePngFramesPixels) {
  RenderOptions options = smallOptions();
  options.cameras = 2;
  options.studio.noise_sigma = 3.0f;
  const Performance take = performance(2);
  renderSequence(take, options, root_ / "png");
  options.image_format = "bmp";
  renderSequence(take, options, root_ / "bmp");
  const Sequence png = Sequence::open(root_ / "png"), bmp = Sequence::open(root_ / "bmp");
  ASSERT_EQ(bmp.frameCount(), png.frameCount());
  EXPECT_TRUE(fs::exists(root_ / "bmp/images/c0/000001.bmp"));
  for (int camera = 0; camera < 2; ++camera)
    for (int frame = 0; frame < png.frameCount(); ++frame)
      EXPECT_EQ(cv::norm(png.image(camera, frame), bmp.image(camera, frame), cv::NORM_INF), 0.0) << camera << " " << frame;
  options.image_format = "tga";
  EXPECT_THROW(renderSequence(take, options, root_ / "tga"), Error);
}

TEST(Studio, MotionBlurSmearsOnlyWhereTheSubjectMoves) {
  const body::BodyModel& model = body::BodyModel::builtin();
  StudioOptions options;
  options.noise_sigma = 0.0f;
  const Studio studio(model, SubjectSurface::builtin(model), {vision::lookAtCamera("c", {0, -4, 1.2}, {0, 0, 1}, 160, 120, 1.0)},
                      options);  // in front of the subject
  Eigen::VectorXd still = model.restPose(), moved = model.restPose();
  still.head<3>() = moved.head<3>() = Eigen::Vector3d(0, 0, 0.98);
  moved[model.poseIndex("l_upper_arm.elevate")] = -1.2;  // the left arm sweeps up from the T-pose
  const Eigen::VectorXd halfway = 0.5 * (still + moved);
  const cv::Mat sharp = studio.renderFrame(0, 0, {halfway});
  const cv::Mat blurred = studio.renderFrame(0, 0, {still, halfway, moved});
  cv::Mat changed;
  cv::compare(sharp, blurred, changed, cv::CMP_NE);
  cv::cvtColor(changed, changed, cv::COLOR_BGR2GRAY);
  ASSERT_GT(cv::countNonZero(changed), 20) << "the sweeping arm leaves a smear";
  // Only the arm and its shadow: a few per cent of the image, and not the trunk.
  EXPECT_LT(cv::countNonZero(changed), 160 * 120 / 20);
  const Eigen::Vector2d pelvis = *studio.cameras()[0].project({0, 0, 0.98});
  EXPECT_EQ(changed.at<std::uint8_t>(int(std::lround(pelvis.y())), int(std::lround(pelvis.x()))), 0);
}

TEST_F(RenderedSequence, BadOutputsAndOptionsAreRefusedAndNothingIsOverwritten) {
  const fs::path seq = root_ / "existing";
  fs::create_directories(seq);
  std::ofstream(seq / "keep.txt") << "precious";
  const Performance take = performance(2);
  EXPECT_THROW(renderSequence(take, smallOptions(), seq), Error);
  EXPECT_TRUE(fs::exists(seq / "keep.txt"));
  RenderOptions options = smallOptions();
  options.width = 100000;
  EXPECT_THROW(renderSequence(take, options, root_ / "huge"), Error);
  options = smallOptions();
  options.cameras = 9;  // paper4 has 4
  EXPECT_THROW(renderSequence(take, options, root_ / "nine"), Error);
  options = smallOptions();
  options.rig = "no-such-rig";
  EXPECT_THROW(renderSequence(take, options, root_ / "norig"), Error);
  EXPECT_FALSE(fs::exists(root_ / "huge"));
  EXPECT_FALSE(fs::exists(root_ / "nine"));
  // Nothing half-written is left beside the output either.
  for (const auto& entry : fs::directory_iterator(root_)) EXPECT_EQ(entry.path().filename().string().find(".partial"), std::string::npos);
  options = smallOptions();
  options.force = true;
  renderSequence(take, options, seq);
  EXPECT_FALSE(fs::exists(seq / "keep.txt"));
  EXPECT_TRUE(fs::exists(seq / "meta.json"));
}

}  // namespace
}  // namespace pirouette::io
