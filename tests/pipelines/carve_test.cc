// The carve pass: Vulkan against the CPU reference on fresh random inputs (validation layer
// on), and the hull of rendered studio sequences against the true body.
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <set>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "gpu/backend.h"
#include "io/rig.h"
#include "io/trc_keypoints.h"
#include "io/studio.h"
#include "pipelines/carve/carve.h"
#include "pipelines/carve/carve_cpu.h"
#include "pipelines/carve/carve_vulkan.h"
#include "io/sequence.h"
#include "pipelines/carve/observe.h"
#include "support/parity.h"
#include "support/shared_data.h"
#include "support/test_seed.h"

namespace pirouette::carve {
namespace {

const vision::CaptureVolume kVolume{{-1.0, -1.0, 0.0}, {1.0, 1.0, 2.0}};
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::vector<vision::Camera> ringOfCameras(int count, int width, int height, std::mt19937_64& rng) {
  std::uniform_real_distribution<double> jitter(-0.3, 0.3);
  std::vector<vision::Camera> cameras;
  for (int c = 0; c < count; ++c) {
    const double azimuth = 2 * M_PI * c / count + jitter(rng);
    const Eigen::Vector3d eye(4.5 * std::cos(azimuth), 4.5 * std::sin(azimuth), 1.8 + jitter(rng));
    vision::Camera camera = vision::lookAtCamera("c" + std::to_string(c), eye, {0, 0, 1}, width, height, 1.0);
    camera.distortion = {0.05 * jitter(rng), 0.01 * jitter(rng), 0, 0, 0};
    cameras.push_back(camera);
  }
  return cameras;
}

// Silhouettes of a few random balls around the volume's middle, the same balls in every camera
// so the hull is never empty, plus per-camera clutter ellipses the other cameras carve away:
// structure at every scale of the hierarchy. (Independent random masks per camera could
// intersect in nothing, which once made these tests compare two empty hulls.)
struct Ball {
  Eigen::Vector3d centre;
  double radius;
};

std::vector<Ball> randomBalls(std::mt19937_64& rng) {
  std::normal_distribution<double> spread(0, 0.25);
  std::uniform_real_distribution<double> radius(0.08, 0.3);
  std::vector<Ball> balls;
  for (int b = 0; b < 5; ++b) balls.push_back({Eigen::Vector3d(spread(rng), spread(rng), 1 + spread(rng)), radius(rng)});
  return balls;
}

cv::Mat blobMask(const vision::Camera& camera, const std::vector<Ball>& balls, std::mt19937_64& rng) {
  cv::Mat mask = cv::Mat::zeros(camera.height, camera.width, CV_8UC1);
  for (const Ball& ball : balls) {
    const Eigen::Vector2d centre = *camera.project(ball.centre);
    // The disc a little wider than the ball's outline (f r / depth), so the ball is inside the hull
    // despite the lens distortion.
    const double pixels = 1.1 * camera.K(0, 0) * ball.radius / camera.toCamera(ball.centre).z();
    cv::circle(mask, cv::Point(int(centre.x()), int(centre.y())), int(std::ceil(pixels)), cv::Scalar(255), cv::FILLED);
  }
  const Eigen::Vector2d middle = *camera.project({0, 0, 1});
  std::normal_distribution<double> spread(0, 0.12 * camera.height);
  std::uniform_real_distribution<double> axis(2, 0.15 * camera.height), angle(0, 180);
  for (int e = 0; e < 3; ++e)
    cv::ellipse(mask, cv::Point(int(middle.x() + spread(rng)), int(middle.y() + spread(rng))),
                cv::Size(int(axis(rng)), int(axis(rng))), angle(rng), 0, 360, cv::Scalar(255), cv::FILLED);
  return mask;
}

// Uniform noise from OpenCV's generator (seeded from the test seed in each test).
cv::Mat noiseImage(int width, int height) {
  cv::Mat image(height, width, CV_8UC3);
  cv::randu(image, cv::Scalar::all(0), cv::Scalar::all(255));
  return image;
}

// One frame of random inputs: per camera a noise image and the silhouettes of the same random
// balls plus that camera's clutter.
struct RandomFrame {
  std::vector<cv::Mat> images, masks;
};

RandomFrame randomFrame(const std::vector<vision::Camera>& cameras, std::mt19937_64& rng) {
  const std::vector<Ball> balls = randomBalls(rng);
  RandomFrame frame;
  for (const auto& camera : cameras) {
    frame.images.push_back(noiseImage(camera.width, camera.height));
    frame.masks.push_back(blobMask(camera, balls, rng));
  }
  return frame;
}

bool sameColour(const Voxel& a, const Voxel& b) { return a.colour == b.colour; }
std::uint32_t cellOf(const Voxel& v) { return v.cell; }

class CarveParity : public testing::VulkanTest {};

TEST_F(CarveParity, SilhouettesGiveTheSameVoxels) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  cv::theRNG().state = seed;
  CarveCpu cpu;
  CarveVulkan vulkan(sharedContext());
  for (int trial = 0; trial < 3; ++trial) {
    const auto cameras = ringOfCameras(4, 160 + 40 * trial, 120 + 30 * trial, rng);
    const CarveGrid grid = CarveGrid::fit(kVolume, 0.04 / (1 + trial % 2));
    const RandomFrame frame = randomFrame(cameras, rng);
    cpu.configure(cameras, grid, nullptr);
    vulkan.configure(cameras, grid, nullptr);
    const CarveResult reference = cpu.carve(frame.images, frame.masks);
    const CarveResult actual = vulkan.carve(frame.images, frame.masks);
    EXPECT_GT(reference.voxels.size(), 50u) << "the inputs leave something to compare";
    EXPECT_FALSE(reference.overflow);
    EXPECT_FALSE(actual.overflow);
    // Same float arithmetic in the same order: only a projection that lands exactly on a
    // pixel boundary could round differently, so allow 0.5 % of the voxels to differ.
    EXPECT_TRUE(testing::matchesReferenceSet<Voxel>(reference.voxels, actual.voxels, cellOf, sameColour, 0.005));
  }
}

// Cameras level with the volume's middle, looking along the grid's axes: every edge of a voxel
// along the image's x axis projects level (a half-edge with no vertical extent, which the
// finest level's painted-pixel count treats apart), and many lattice points fall on pixel
// rows. The backends still keep the same voxels.
TEST_F(CarveParity, CamerasAlignedWithTheGridGiveTheSameVoxels) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  cv::theRNG().state = seed;
  std::vector<vision::Camera> cameras;
  for (const Eigen::Vector3d& eye : {Eigen::Vector3d(0, -4.5, 1), Eigen::Vector3d(4.5, 0, 1), Eigen::Vector3d(0, 4.5, 1),
                                    Eigen::Vector3d(-4.5, 0, 1)})
    cameras.push_back(vision::lookAtCamera("c" + std::to_string(cameras.size()), eye, {0, 0, 1}, 320, 240, 1.0));
  const CarveGrid grid = CarveGrid::fit(kVolume, 0.04);
  const RandomFrame frame = randomFrame(cameras, rng);
  CarveCpu cpu;
  CarveVulkan vulkan(sharedContext());
  cpu.configure(cameras, grid, nullptr);
  vulkan.configure(cameras, grid, nullptr);
  const CarveResult reference = cpu.carve(frame.images, frame.masks);
  EXPECT_GT(reference.voxels.size(), 50u) << "the inputs leave something to compare";
  EXPECT_TRUE(testing::matchesReferenceSet<Voxel>(reference.voxels, vulkan.carve(frame.images, frame.masks).voxels, cellOf,
                                                  sameColour, 0.005));
}

TEST_F(CarveParity, BackgroundModelGivesTheSameVoxels) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  cv::theRNG().state = seed;
  const auto cameras = ringOfCameras(4, 200, 150, rng);
  const CarveGrid grid = CarveGrid::fit(kVolume, 0.03);
  const std::vector<Ball> balls = randomBalls(rng);
  std::vector<vision::BackgroundModel> models;
  std::vector<cv::Mat> images;
  for (const auto& camera : cameras) {
    const cv::Mat plate = noiseImage(camera.width, camera.height);
    std::vector<cv::Mat> empty;
    for (int f = 0; f < 4; ++f) {
      cv::Mat noisy = plate.clone(), noise(plate.size(), CV_16SC3);
      cv::randn(noise, cv::Scalar::all(0), cv::Scalar::all(2.0));
      noisy.convertTo(noisy, CV_16SC3);
      cv::add(noisy, noise, noisy);
      noisy.convertTo(noisy, CV_8UC3);
      empty.push_back(noisy);
    }
    models.push_back(vision::BackgroundModel::learn(empty));
    // The frame: the plate with coloured blobs where the silhouette is and a shadow beside it.
    cv::Mat frame = plate.clone();
    const cv::Mat mask = blobMask(camera, balls, rng);
    frame.setTo(cv::Scalar(40, 200, 90), mask);
    cv::Mat shadow = cv::Mat::zeros(mask.size(), CV_8UC1);
    cv::rectangle(shadow, cv::Rect(0, camera.height * 3 / 4, camera.width, camera.height / 4), cv::Scalar(255), cv::FILLED);
    cv::Mat darker;
    frame.convertTo(darker, CV_8UC3, 0.6);
    darker.copyTo(frame, shadow & ~mask);
    images.push_back(frame);
  }
  CarveCpu cpu;
  CarveVulkan vulkan(sharedContext());
  cpu.configure(cameras, grid, &models);
  vulkan.configure(cameras, grid, &models);
  const CarveResult reference = cpu.carve(images);
  const CarveResult actual = vulkan.carve(images);
  EXPECT_GT(reference.voxels.size(), 50u);
  EXPECT_TRUE(testing::matchesReferenceSet<Voxel>(reference.voxels, actual.voxels, cellOf, sameColour, 0.005));
}

TEST_F(CarveParity, ACarveBiggerThanItsBuffersSaysSoOnBothBackends) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  const auto cameras = ringOfCameras(2, 64, 48, rng);
  CarveGrid grid = CarveGrid::fit(kVolume, 0.01);  // 200³ voxels, all foreground
  std::vector<cv::Mat> images, masks;
  for (const auto& camera : cameras) {
    images.push_back(cv::Mat(camera.height, camera.width, CV_8UC3, cv::Scalar(1, 2, 3)));
    masks.push_back(cv::Mat(camera.height, camera.width, CV_8UC1, cv::Scalar(255)));
  }
  CarveCpu cpu;
  CarveVulkan vulkan(sharedContext());
  cpu.configure(cameras, grid, nullptr);
  vulkan.configure(cameras, grid, nullptr);
  EXPECT_TRUE(cpu.carve(images, masks).overflow);
  EXPECT_TRUE(vulkan.carve(images, masks).overflow);
}

// The carvers' output order: sortByCell against std::sort on random distinct cells, each
// voxel's other words carried along.
TEST(Carve, VoxelsAreSortedByCell) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  std::set<std::uint32_t> cells;
  std::uniform_int_distribution<std::uint32_t> any_cell(0, (1u << (3 * CARVE_AXIS_BITS)) - 1);
  while (cells.size() < 5000) cells.insert(any_cell(rng));
  std::vector<Voxel> voxels;
  for (const std::uint32_t cell : cells) voxels.push_back({cell, cell * 2654435761u, cell ^ 0x5555u, ~cell});
  std::vector<Voxel> expected = voxels;  // std::set gave them in order
  std::shuffle(voxels.begin(), voxels.end(), rng);
  std::vector<Voxel> scratch(7, Voxel{1, 2, 3, 4}), none;  // a used scratch is overwritten
  sortByCell(none, scratch);
  EXPECT_TRUE(none.empty());
  sortByCell(voxels, scratch);
  ASSERT_EQ(voxels.size(), expected.size());
  for (std::size_t v = 0; v < voxels.size(); ++v) {
    EXPECT_EQ(voxels[v].cell, expected[v].cell);
    EXPECT_EQ(voxels[v].colour, expected[v].colour);
    EXPECT_EQ(voxels[v].reserved0, expected[v].reserved0);
    EXPECT_EQ(voxels[v].reserved1, expected[v].reserved1);
  }
}

// Only the pixels inside each camera's window (what the grid projects to) are classified; the
// window must hold every footprint, so classifying whole images changes no voxel.
TEST(Carve, TheClassifiedWindowsHoldEveryFootprint) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  cv::theRNG().state = seed;
  const auto cameras = ringOfCameras(4, 200, 150, rng);
  const std::vector<Ball> balls = randomBalls(rng);
  std::vector<cv::Mat> images, masks;
  for (const auto& camera : cameras) {
    images.push_back(noiseImage(camera.width, camera.height));
    // The blobs plus sparse speckle everywhere, outside the windows too.
    cv::Mat speckle(camera.height, camera.width, CV_8UC1);
    cv::randu(speckle, cv::Scalar(0), cv::Scalar(256));
    masks.push_back(blobMask(camera, balls, rng) | (speckle > 240));
  }
  CarveCpu windowed;
  windowed.configure(cameras, CarveGrid::fit(kVolume, 0.03), nullptr);
  const CarveResult reference = windowed.carve(images, masks);
  std::vector<CarveCamera> whole = windowed.cameras();
  std::uint32_t first_entry = 0;
  for (CarveCamera& camera : whole) {
    EXPECT_LT(camera.window.z * camera.window.w, camera.image.y * camera.image.z) << "the volume does not fill the image";
    camera.window = {0, 0, camera.image.y, camera.image.z};
    camera.image.w = first_entry;
    first_entry += CARVE_TABLE_ENTRIES(camera.window.z, camera.window.w);
  }
  CarveCpu unwindowed;
  unwindowed.setInputs(windowed.params(), whole, windowed.pixels(), windowed.background());
  const CarveResult actual = unwindowed.run();
  EXPECT_GT(reference.voxels.size(), 50u);
  ASSERT_EQ(reference.voxels.size(), actual.voxels.size());
  for (std::size_t v = 0; v < actual.voxels.size(); ++v) EXPECT_EQ(reference.voxels[v].cell, actual.voxels[v].cell);
}

TEST(Carve, BadInputsAreClearErrors) {
  std::mt19937_64 rng(1);
  const auto cameras = ringOfCameras(2, 64, 48, rng);
  CarveCpu cpu;
  EXPECT_THROW(cpu.configure({}, CarveGrid::fit(kVolume, 0.04), nullptr), Error);
  cpu.configure(cameras, CarveGrid::fit(kVolume, 0.04), nullptr);
  const cv::Mat image(48, 64, CV_8UC3), mask(48, 64, CV_8UC1, cv::Scalar(0));
  const cv::Mat wrong(40, 64, CV_8UC3);
  EXPECT_THROW(cpu.carve(std::vector<cv::Mat>{image}, std::vector<cv::Mat>{mask}), Error);               // one image, two cameras
  EXPECT_THROW(cpu.carve(std::vector<cv::Mat>{image, wrong}, std::vector<cv::Mat>{mask, mask}), Error);  // wrong size
  EXPECT_THROW(cpu.carve(std::vector<cv::Mat>{image, image}), Error);                                   // no silhouettes
  EXPECT_THROW(CarveGrid::fit(kVolume, 0.0), Error);
  EXPECT_THROW(CarveGrid::fit({{-5, -5, 0}, {5, 5, 3}}, 0.005), Error);  // 2000 voxels along x
}

// --- the hull of a rendered subject ----------------------------------------------------

struct HullScore {
  double recall = 0;     // share of the voxels inside the true body that the hull keeps
  double precision = 0;  // share of the hull's voxels inside the true body
  std::size_t hull = 0, body = 0;
  std::vector<Voxel> voxels;
};

// One rendered frame of the studio carved by `carver`, scored against the true body.
HullScore scoreStudioHull(int camera_count, std::uint64_t seed, VoxelCarver& carver) {
  const body::BodyModel& model = body::BodyModel::builtin();
  Eigen::VectorXd pose = model.restPose();
  pose.head<3>() = Eigen::Vector3d(0.1, -0.2, 0.98);
  pose[3] = 0.4;
  pose[model.poseIndex("l_upper_arm.elevate")] = 0.6;
  pose[model.poseIndex("r_upper_arm.elevate")] = -0.3;
  pose[model.poseIndex("l_thigh.flex")] = -0.4;
  pose[model.poseIndex("l_shin.flex")] = 0.5;
  const vision::CaptureVolume volume{{-1.2, -1.2, 0.0}, {1.2, 1.2, 2.2}};
  const io::Rig rig = io::Rig::load(camera_count == 8 ? "ring8" : "paper4");
  io::StudioOptions options;
  options.seed = seed;
  const io::Studio studio(model, io::SubjectSurface::builtin(model), io::fitRig(rig, volume, camera_count), options);
  std::vector<vision::BackgroundModel> backgrounds;
  std::vector<cv::Mat> images;
  for (int c = 0; c < camera_count; ++c) {
    std::vector<cv::Mat> empty;
    for (int b = 0; b < 5; ++b) empty.push_back(studio.renderBackground(c, -1 - b));
    backgrounds.push_back(vision::BackgroundModel::learn(empty));
    images.push_back(studio.renderFrame(c, 0, {pose}));
  }
  const CarveGrid grid = CarveGrid::fit(volume, 0.02);
  carver.configure(studio.cameras(), grid, &backgrounds);
  const CarveResult hull = carver.carve(images);
  const auto capsules = studio.place(pose);
  auto inside = [&](const Eigen::Vector3d& p) {
    for (const auto& capsule : capsules)
      if (io::capsuleDistance(capsule, p.cast<float>()) < 0) return true;
    return false;
  };
  HullScore score;
  std::set<std::uint32_t> kept;
  for (const Voxel& voxel : hull.voxels) {
    kept.insert(voxel.cell);
    score.precision += inside(grid.centre(voxel.cell));
  }
  score.hull = hull.voxels.size();
  score.voxels = hull.voxels;
  score.precision /= std::max<std::size_t>(score.hull, 1);
  const Eigen::Vector3i finest = grid.coarse * (1 << grid.levels);
  std::size_t found = 0;
  for (int z = 0; z < finest.z(); ++z)
    for (int y = 0; y < finest.y(); ++y)
      for (int x = 0; x < finest.x(); ++x) {
        const std::uint32_t cell = x | (y << CARVE_AXIS_BITS) | (z << (2 * CARVE_AXIS_BITS));
        if (!inside(grid.centre(cell))) continue;
        ++score.body;
        found += kept.count(cell);

      }
  score.recall = double(found) / std::max<std::size_t>(score.body, 1);
  return score;
}

TEST(CarveStudio, TheHullHoldsTheBodyAndMoreCamerasCarveItTighter) {
  PIROUETTE_FRESH_SEED(seed);
  CarveCpu carver;
  const HullScore four = scoreStudioHull(4, seed, carver), eight = scoreStudioHull(8, seed, carver);
  std::printf("hull vs true body, 2 cm voxels: 4 cameras recall %.4f precision %.3f (%zu hull, %zu body voxels); "
              "8 cameras recall %.4f precision %.3f (%zu hull)\n",
              four.recall, four.precision, four.hull, four.body, eight.recall, eight.precision, eight.hull);
  EXPECT_GT(four.body, 2000u);
  // The paper's rig keeps ≥ 97 % of the body (40 runs measured 99.0–99.3 %; one ctest run of
  // about 80 kept 97.8 %, PIROUETTE_TEST_SEED=16519015458476782081, why is not known). Every camera can carve a true voxel (centre inside the body) that paints mostly pixels
  // outside its silhouette's edge, so eight cameras keep a little less (measured 98.4–98.7 %).
  EXPECT_GE(four.recall, 0.97);
  EXPECT_GE(eight.recall, 0.95);
  // A visual hull is the body plus what no camera can rule out: fewer with more cameras.
  EXPECT_GT(eight.precision, four.precision);
  EXPECT_GT(four.precision, 0.3);
}

TEST_F(CarveParity, ARenderedStudioFrameGivesTheSameVoxels) {
  PIROUETTE_FRESH_SEED(seed);
  CarveCpu cpu;
  CarveVulkan vulkan(sharedContext());
  const HullScore reference = scoreStudioHull(4, seed, cpu), actual = scoreStudioHull(4, seed, vulkan);
  EXPECT_GT(reference.voxels.size(), 5000u);
  EXPECT_TRUE(testing::matchesReferenceSet<Voxel>(reference.voxels, actual.voxels, cellOf, sameColour, 0.005));
}

// --- the capture volume that follows the subject -------------------------------------------

// The subject travels across the biggest room the issue asks for, 6 m × 6 m × 2.5 m (one frame
// with the arms spread, one with nobody in the room): the box that follows it carves exactly the
// room's voxels inside the box, on both backends, and the box holds the whole body.
class CarveFollow : public testing::VulkanTest {};

TEST_F(CarveFollow, TheBoxThatFollowsTheSubjectHoldsTheBodyAndTheRoomsVoxels) {
  PIROUETTE_FRESH_SEED(seed);
  const body::BodyModel& model = body::BodyModel::builtin();
  const vision::CaptureVolume room{{-3.0, -3.0, 0.0}, {3.0, 3.0, 2.5}};
  io::StudioOptions studio_options;
  studio_options.seed = seed;
  const io::Studio studio(model, io::SubjectSurface::builtin(model), io::fitRig(io::Rig::load("paper4"), room, 4), studio_options);
  Observation observation;
  observation.volume = room;
  observation.grid = CarveGrid::fit(room, 0.02);
  for (int c = 0; c < 4; ++c) {
    std::vector<cv::Mat> empty;
    for (int b = 0; b < 5; ++b) empty.push_back(studio.renderBackground(c, -1 - b));
    observation.backgrounds.push_back(vision::BackgroundModel::learn(empty));
  }
  Observation following = observation;
  following.follow = 2.4;
  // Root x, y per frame, 0.28 m steps; NaN: the room is empty (the subject comes back 3 m
  // away). Frame 4 spreads the arms (1.7 m fingertip to fingertip).
  const std::vector<Eigen::Vector2d> path = {{-2.0, -1.9}, {-1.8, -1.7}, {-1.6, -1.5}, {-1.4, -1.3}, {-1.2, -1.1},
                                            {-1.0, -0.9}, {-0.8, -0.7}, {kNaN, kNaN}, {1.4, 1.5},   {1.6, 1.7}};
  CarveCpu cpu, cpu_following;
  CarveVulkan vulkan_following(sharedContext());
  HullCarver whole(cpu, studio.cameras(), observation), box(cpu_following, studio.cameras(), following),
      device_box(vulkan_following, studio.cameras(), following);
  int box_frames = 0;
  for (std::size_t frame = 0; frame < path.size(); ++frame) {
    const bool empty_room = std::isnan(path[frame].x());
    Eigen::VectorXd pose = model.restPose();
    pose.head<3>() = Eigen::Vector3d(path[frame].x(), path[frame].y(), 0.98);
    pose[3] = 0.3 * double(frame);
    pose[model.poseIndex("l_upper_arm.elevate")] = frame == 4 ? 1.5 : 0.3;
    pose[model.poseIndex("r_upper_arm.elevate")] = frame == 4 ? -1.5 : -0.3;
    std::vector<cv::Mat> images;
    for (int c = 0; c < 4; ++c) images.push_back(empty_room ? studio.renderBackground(c, int(frame)) : studio.renderFrame(c, int(frame), {pose}));
    const CarveResult reference = whole.carve(images);
    const int whole_before = box.wholeVolumeCarves();
    const CarveResult followed = box.carve(images), device = device_box.carve(images);
    box_frames += box.wholeVolumeCarves() == whole_before;
    ASSERT_FALSE(reference.overflow);
    // The room's voxels inside the box this frame was carved on.
    const CarveGrid& carved = box.lastGrid();
    const Eigen::Vector3i first = carved.first * (1 << carved.levels);
    const Eigen::Vector3i end = first + carved.coarse * (1 << carved.levels);
    std::vector<Voxel> inside_box;
    std::size_t body = 0, body_in_box = 0;
    const auto capsules = studio.place(pose);
    for (const Voxel& voxel : reference.voxels) {
      const Eigen::Vector3i cell(int(voxel.cell & CARVE_AXIS_MASK), int((voxel.cell >> CARVE_AXIS_BITS) & CARVE_AXIS_MASK),
                                 int(voxel.cell >> (2 * CARVE_AXIS_BITS)));
      const bool in_box = (cell.array() >= first.array()).all() && (cell.array() < end.array()).all();
      if (in_box) inside_box.push_back(voxel);
      const Eigen::Vector3f centre = observation.grid.centre(voxel.cell).cast<float>();
      const bool in_body = !empty_room && std::any_of(capsules.begin(), capsules.end(),
                                                      [&](const auto& capsule) { return io::capsuleDistance(capsule, centre) < 0; });
      body += in_body, body_in_box += in_body && in_box;
    }
    if (empty_room) {
      EXPECT_LT(reference.voxels.size(), 50u) << "frame " << frame << ": the empty room";
    } else {
      EXPECT_GT(body, 1500u) << "frame " << frame;
      EXPECT_EQ(body_in_box, body) << "frame " << frame << ": the box holds the whole body";
    }
    // The box projects the room's own lattice points: the same voxels and colours, exactly.
    EXPECT_TRUE(testing::matchesReferenceSet<Voxel>(inside_box, followed.voxels, cellOf, sameColour, 0.0)) << "frame " << frame;
    EXPECT_TRUE(testing::matchesReferenceSet<Voxel>(followed.voxels, device.voxels, cellOf, sameColour, 0.005)) << "frame " << frame;
  }
  // The box carves every frame but the first, the empty room and the frame after it.
  EXPECT_EQ(box_frames, int(path.size()) - 3);
  EXPECT_EQ(device_box.wholeVolumeCarves(), box.wholeVolumeCarves());
  EXPECT_EQ(box.lastGrid().coarse, Eigen::Vector3i(15, 15, observation.grid.coarse.z()));  // 2.4 m of 16 cm cells
}

// Whether a ray meets an axis-aligned box (slab test).
bool rayMeetsBox(const Eigen::Vector3d& from, const Eigen::Vector3d& direction, const Eigen::Vector3d& low,
                 const Eigen::Vector3d& high) {
  double near = 0.0, far = std::numeric_limits<double>::infinity();
  for (int axis = 0; axis < 3; ++axis) {
    const double t0 = (low[axis] - from[axis]) / direction[axis], t1 = (high[axis] - from[axis]) / direction[axis];
    near = std::max(near, std::min(t0, t1)), far = std::min(far, std::max(t0, t1));
  }
  return near <= far;
}

// The hull's silhouette is the set of pixels whose ray meets a voxel, checked ray by ray on a
// few random voxels big enough to cover many pixels each (a pinhole camera: the projected cube
// is then exactly its corners' convex hull). A pixel centre on an outline may go either way (0.5 %
// allowed); filling every pixel an outline touches (the former cv::fillConvexPoly halo, ~200
// mismatches) fails this.
TEST(Carve, TheHullSilhouetteIsThePixelsWhoseRaysMeetTheHull) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  const vision::Camera camera = vision::lookAtCamera("c", {3.0, -2.0, 1.6}, {0, 0, 1}, 320, 240, 0.9);
  CarveGrid grid = CarveGrid::fit(kVolume, 0.08);
  std::uniform_int_distribution<std::uint32_t> cell_x(0, 24), cell_z(0, 24);
  std::vector<Voxel> voxels;
  for (int v = 0; v < 12; ++v) voxels.push_back({cell_x(rng) | (cell_x(rng) << CARVE_AXIS_BITS) | (cell_z(rng) << (2 * CARVE_AXIS_BITS)), 0, 0, 0});
  const cv::Mat silhouette = hullSilhouette(grid, voxels, camera);
  int covered = 0, mismatched = 0;
  for (int y = 0; y < camera.height; ++y)
    for (int x = 0; x < camera.width; ++x) {
      bool meets = false;
      for (const Voxel& voxel : voxels) {
        const Eigen::Vector3d centre = grid.centre(voxel.cell), half = Eigen::Vector3d::Constant(0.5 * grid.voxel);
        meets = meets || rayMeetsBox(camera.centre(), camera.pixelRay({x, y}), centre - half, centre + half);
      }
      covered += meets;
      mismatched += meets != (silhouette.at<std::uint8_t>(y, x) != 0);
    }
  EXPECT_GT(covered, 500) << "the voxels are in view";
  EXPECT_LE(mismatched, covered / 200) << covered << " pixels' rays meet the voxels";
}

// The finest voxels kept are those of which at least half the pixels they paint (hullSilhouette's:
// pixel centres in the convex hull of the projected corners, cv::convexHull here) are foreground
// in every camera, checked cell by cell over the whole grid. Cells that paint no pixel in some
// camera are left out (then the footprint rectangle decides). The carve takes each outline as a
// parallelepiped's (perspective and lens distortion make the true one differ by a fraction of a
// pixel) and projects in float, so a pixel centre near an outline may go either way: 1 % of the
// cells that paint mostly foreground may disagree (measured 5–15 of 4500–7800, three seeds).
// Keeping the voxels whose footprint rectangle was half foreground (the rule before) fails
// this: 112–164 cells disagreed (three other seeds, 3300–6800 cells painting mostly foreground).
TEST(Carve, AVoxelIsKeptWhenMostOfThePixelsItPaintsAreForeground) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  cv::theRNG().state = seed;
  const auto cameras = ringOfCameras(4, 640, 480, rng);
  const CarveGrid grid = CarveGrid::fit(kVolume, 0.04);
  const RandomFrame frame = randomFrame(cameras, rng);
  const std::vector<cv::Mat>& masks = frame.masks;
  CarveCpu carver;
  carver.configure(cameras, grid, nullptr);
  std::set<std::uint32_t> kept;
  for (const Voxel& voxel : carver.carve(frame.images, masks).voxels) kept.insert(voxel.cell);
  // 0: paints mostly foreground in every camera, 1: not, 2: paints no pixel in some camera.
  auto verdict = [&](std::uint32_t cell) {
    const Eigen::Vector3d centre = grid.centre(cell);
    const double half = 0.5 * grid.voxel;
    bool mostly = true;
    for (std::size_t c = 0; c < cameras.size(); ++c) {
      std::vector<cv::Point2f> corners, outline;
      for (int corner = 0; corner < 8; ++corner) {
        const auto pixel = cameras[c].project(centre + half * Eigen::Vector3d((corner & 1) ? 1 : -1, (corner & 2) ? 1 : -1, (corner & 4) ? 1 : -1));
        corners.emplace_back(float(pixel->x()), float(pixel->y()));
      }
      cv::convexHull(corners, outline);
      const cv::Rect box = cv::boundingRect(outline) & cv::Rect(0, 0, cameras[c].width, cameras[c].height);
      int painted = 0, foreground = 0;
      for (int y = box.y; y < box.y + box.height; ++y)
        for (int x = box.x; x < box.x + box.width; ++x)
          if (cv::pointPolygonTest(outline, cv::Point2f(float(x), float(y)), false) >= 0)
            ++painted, foreground += masks[c].at<std::uint8_t>(y, x) != 0;
      if (painted == 0) return 2;
      mostly = mostly && 2 * foreground >= painted;
    }
    return mostly ? 0 : 1;
  };
  const Eigen::Vector3i finest = grid.coarse * (1 << grid.levels);
  int agreeing = 0, disagreeing = 0, mostly_foreground = 0;
  for (int z = 0; z < finest.z(); ++z)
    for (int y = 0; y < finest.y(); ++y)
      for (int x = 0; x < finest.x(); ++x) {
        const std::uint32_t cell = x | (y << CARVE_AXIS_BITS) | (z << (2 * CARVE_AXIS_BITS));
        const int v = verdict(cell);
        if (v == 2) continue;
        mostly_foreground += v == 0;
        ((v == 0) == (kept.count(cell) > 0) ? agreeing : disagreeing) += 1;
      }
  std::printf("%d cells paint mostly foreground, %zu kept; %d cells agree, %d disagree\n", mostly_foreground, kept.size(), agreeing,
              disagreeing);
  EXPECT_GT(mostly_foreground, 1000) << "the inputs leave something to compare";
  EXPECT_LE(disagreeing, mostly_foreground / 100);
}

// PARSEC bodytrack with its own FG masks: the hull projected back into the cameras overlaps the
// masks. At 2 cm the mean IoU is 0.801–0.802 (0.776–0.835 per camera); at 1 cm 0.83. What keeps
// it there is in the masks: specks of foreground no hull explains, holes, and limbs one mask has
// that another lacks (recall 0.86–0.92 per camera at both sizes). It was 0.798–0.800 at 2 cm
// when a voxel's majority was of its footprint rectangle rather than of the pixels it paints,
// and when the capture volume began at z = 0, under the feet in these calibrations.
TEST(CarveRealData, ParsecHullMatchesItsMasks) {
  const auto folder = testing::sharedDataDir() / "multiview" / "parsec-bodytrack" / "sequenceB_4";
  PIROUETTE_REQUIRE_SHARED_DATA(folder);
  const io::Sequence sequence = io::Sequence::open(folder);
  for (const double voxel : {0.02, 0.01}) {
    const Observation observation = observe(sequence, voxel);
    ASSERT_TRUE(observation.silhouettes);
    CarveCpu carver;
    HullCarver carving(carver, sequence.cameras(), observation);
    for (int frame = 0; frame < sequence.frameCount(); frame += voxel < 0.015 ? 3 : 1) {
      const CarveResult hull = carving.carveFrame(sequence, frame);
      ASSERT_FALSE(hull.overflow);
      double sum = 0.0;
      for (std::size_t c = 0; c < sequence.cameras().size(); ++c) {
        const cv::Mat projected = hullSilhouette(observation.grid, hull.voxels, sequence.cameras()[c]);
        const cv::Mat mask = sequence.mask(static_cast<int>(c), frame);
        const double iou = double(cv::countNonZero(projected & mask)) / cv::countNonZero(projected | mask);
        EXPECT_GE(iou, 0.75) << "voxel " << voxel << " frame " << frame << " camera " << c;
        sum += iou;
      }
      const double mean = sum / sequence.cameras().size();
      std::printf("PARSEC frame %d, %.0f cm voxels: mean mask IoU %.3f\n", frame, voxel * 100, mean);
      EXPECT_GE(mean, 0.8) << "voxel " << voxel << " frame " << frame;
    }
  }
}

// The Pose2Sim demo has no empty-scene frames: the hull comes from a temporal-median background.
// Measured against what the background model never saw: Pose2Sim's own triangulated keypoints
// (reference_3d, a few cm from the joints). The hull must sit on that skeleton — nearly every
// voxel within a limb's reach of a bone — and hold the parts that move in these 1.7 s (the
// median keeps what stays put, the torso and standing leg, as background: not asserted).
// The overlay (hull in red, skeleton in green) is saved for a look.
struct Bone {
  const char* from;
  const char* to;
};
constexpr Bone kPose2SimBones[] = {
    {"RHip", "RKnee"},      {"RKnee", "RAnkle"},      {"RAnkle", "RBigToe"}, {"RAnkle", "RHeel"},  {"LHip", "LKnee"},
    {"LKnee", "LAnkle"},    {"LAnkle", "LBigToe"},    {"LAnkle", "LHeel"},   {"RHip", "LHip"},     {"Neck", "RHip"},
    {"Neck", "LHip"},       {"Neck", "Head"},         {"Head", "Nose"},      {"Neck", "RShoulder"}, {"RShoulder", "RElbow"},
    {"RElbow", "RWrist"},   {"Neck", "LShoulder"},    {"LShoulder", "LElbow"}, {"LElbow", "LWrist"}};

double distanceToSegment(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  const Eigen::Vector3d ab = b - a;
  const double t = std::clamp((p - a).dot(ab) / std::max(ab.squaredNorm(), 1e-12), 0.0, 1.0);
  return (a + t * ab - p).norm();
}

TEST(CarveRealData, Pose2SimHullFromTheMedianBackgroundLandsOnThePerson) {
  const auto folder = testing::sharedDataDir() / "multiview" / "pose2sim_demo_balancing_1person";
  PIROUETTE_REQUIRE_SHARED_DATA(folder);
  const io::Sequence sequence = io::Sequence::open(folder);
  const Observation observation = observe(sequence, 0.02);
  ASSERT_FALSE(observation.silhouettes);
  constexpr int kFrame = 50;
  CarveCpu carver;
  const CarveResult hull = HullCarver(carver, sequence.cameras(), observation).carveFrame(sequence, kFrame);
  ASSERT_FALSE(hull.overflow);
  const auto keypoints = testing::trcKeypoints(folder / "reference_3d" / "S00_P00_T01_BalancingTrial_0-100.trc", kFrame + 1);
  ASSERT_EQ(keypoints.size(), 21u);
  auto at = [&](const char* name) {
    const cv::Point3d& p = keypoints.at(name);
    return Eigen::Vector3d(p.x, p.y, p.z);
  };
  auto toSkeleton = [&](const Eigen::Vector3d& p) {
    double best = 1e30;
    for (const Bone& bone : kPose2SimBones) best = std::min(best, distanceToSegment(p, at(bone.from), at(bone.to)));
    return best;
  };
  // Measured at frame 50: 552 voxels, all within 0.161 m of a bone (median 0.051 m). A thigh's
  // radius (~0.09 m), the keypoints' own error (a few cm) and half a voxel's diagonal make 0.2 m.
  EXPECT_GT(hull.voxels.size(), 200u);
  double farthest = 0.0;
  for (const Voxel& voxel : hull.voxels) farthest = std::max(farthest, toSkeleton(observation.grid.centre(voxel.cell)));
  EXPECT_LT(farthest, 0.2) << "a hull voxel off the person";
  // What moves at frame 50 — the swinging arms and the free (right) leg — is in the hull: a
  // voxel within 0.1 m of each of those keypoints (measured 0.008–0.076 m).
  for (const char* name : {"RWrist", "RElbow", "LWrist", "RKnee", "RAnkle"}) {
    double nearest = 1e30;
    for (const Voxel& voxel : hull.voxels) nearest = std::min(nearest, (observation.grid.centre(voxel.cell) - at(name)).norm());
    EXPECT_LT(nearest, 0.1) << name << ": the moving part is not in the hull";
  }
  std::printf("Pose2Sim frame %d, median background: %zu voxels, farthest from the skeleton %.3f m\n", kFrame, hull.voxels.size(), farthest);
  // The overlay: each camera's image, the hull's silhouette tinted red, the skeleton in green.
  std::vector<cv::Mat> tiles;
  for (std::size_t c = 0; c < sequence.cameras().size(); ++c) {
    const vision::Camera& camera = sequence.cameras()[c];
    cv::Mat image = sequence.image(static_cast<int>(c), kFrame), tinted = image.clone();
    tinted.setTo(cv::Scalar(0, 0, 255), hullSilhouette(observation.grid, hull.voxels, camera));
    cv::addWeighted(image, 0.5, tinted, 0.5, 0.0, image);
    for (const Bone& bone : kPose2SimBones) {
      const auto a = camera.project(at(bone.from)), b = camera.project(at(bone.to));
      if (a && b) cv::line(image, cv::Point(int(a->x()), int(a->y())), cv::Point(int(b->x()), int(b->y())), cv::Scalar(0, 255, 0), 4);
    }
    cv::resize(image, image, {}, 0.25, 0.25, cv::INTER_AREA);
    tiles.push_back(image);
  }
  cv::Mat sheet;
  cv::hconcat(tiles, sheet);
  const std::string overlay = ::testing::TempDir() + "pirouette_pose2sim_hull_overlay.png";
  ASSERT_TRUE(cv::imwrite(overlay, sheet)) << overlay;
  std::printf("overlay: %s\n", overlay.c_str());
}

}  // namespace
}  // namespace pirouette::carve
