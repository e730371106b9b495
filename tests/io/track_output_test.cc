// The tracker's outputs: track.jsonl and joints3d.csv read back as written, poses.bvh checked
// against independent truth (the BVH's own channel-by-channel kinematics must put the joints
// where the body model's did), output folders refused as the renderer refuses them, and the
// readers' errors — named file:line, one line, never a crash on mutated input.
#include "io/track_output.h"

#include <filesystem>
#include <fstream>
#include <random>
#include <unistd.h>

#include <gtest/gtest.h>

#include "body/bvh.h"
#include "body/kinematics.h"
#include "core/error.h"
#include "core/random.h"
#include "core/text_lines.h"
#include "io/render_sequence.h"
#include "support/error_of.h"
#include "support/mutate.h"
#include "support/test_seed.h"

namespace pirouette::io {
namespace {

namespace fs = std::filesystem;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

using testing::errorOf;

class TempDir {
 public:
  explicit TempDir(const std::string& name)
      : path_(fs::temp_directory_path() / ("pirouette_" + name + "_" + std::to_string(::getpid()))) {
    fs::remove_all(path_);
  }
  ~TempDir() { fs::remove_all(path_); }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

// A subject unlike the default model (so the BVH must carry its proportions) in random poses.
body::BodyModel subject() {
  body::BodyModel model = body::BodyModel::builtin();
  for (std::size_t s = 0; s < model.segments().size(); ++s) {
    const body::Segment& segment = model.segments()[s];
    model.setSegmentGeometry(static_cast<int>(s), 1.1 * segment.joint_offset, 0.9 * segment.bone);
  }
  return model;
}

Eigen::VectorXd randomPose(const body::BodyModel& model, Rng& rng) {
  Eigen::VectorXd pose = model.restPose();
  pose.head<3>() = Eigen::Vector3d(rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(0.5, 1.2));
  pose[3] = rng.uniform(-M_PI, M_PI);
  pose[4] = rng.uniform(-0.5, 0.5);
  pose[5] = rng.uniform(-0.5, 0.5);
  for (std::size_t d = 0; d < model.dofs().size(); ++d)
    pose[body::kRootDofs + d] = rng.uniform(model.dofs()[d].min, model.dofs()[d].max);
  return pose;
}

std::vector<std::string> pointNames(const body::BodyModel& model) {
  std::vector<std::string> names;
  for (const auto& [name, point] : groundTruthPoints(model)) names.push_back(name);
  return names;
}

// Frame `index` with every field set, some to "not measured".
TrackFrame trackFrame(const body::BodyModel& model, int index, Rng& rng) {
  TrackFrame frame;
  frame.frame = index;
  frame.pose = randomPose(model, rng);
  const auto segments = body::forwardKinematics(model, frame.pose);
  for (const auto& [name, point] : groundTruthPoints(model)) frame.joints.push_back(body::pointPosition(segments, point));
  frame.cluster = index % 3 == 0 ? -1 : 7 * index;
  frame.vlmm_state = 100 + index;
  frame.log_likelihood = index == 1 ? kNaN : rng.uniform(-8, -1);
  frame.fit_gain = rng.uniform(0, 4);
  frame.divergence = index == 0 ? kNaN : rng.uniform(0, 5);
  frame.lost = index == 2;
  frame.recovered = index == 3;
  frame.effective_particles = rng.uniform(1, 1000);
  frame.particle_evaluations = 1000LL * index + 5'000'000'000LL;  // beyond 32 bits
  frame.voxels = 4321 + index;
  frame.timings = {{"carve", rng.uniform(0, 5)}, {"blob_em", rng.uniform(0, 5)}, {"particles", index == 1 ? kNaN : 1.5}};
  frame.frame_ms = rng.uniform(5, 30);
  return frame;
}

// NaN equals NaN here: "not measured" must come back as "not measured".
void expectSame(double actual, double expected, const char* what) {
  if (std::isnan(expected)) {
    EXPECT_TRUE(std::isnan(actual)) << what;
  } else {
    EXPECT_EQ(actual, expected) << what;
  }
}

void expectSameFrame(const TrackFrame& actual, const TrackFrame& expected) {
  SCOPED_TRACE("frame " + std::to_string(expected.frame));
  EXPECT_EQ(actual.frame, expected.frame);
  EXPECT_EQ(actual.pose, expected.pose);  // exact: JSON numbers are written to round-trip
  ASSERT_EQ(actual.joints.size(), expected.joints.size());
  for (std::size_t i = 0; i < expected.joints.size(); ++i) EXPECT_EQ(actual.joints[i], expected.joints[i]);
  EXPECT_EQ(actual.cluster, expected.cluster);
  EXPECT_EQ(actual.vlmm_state, expected.vlmm_state);
  expectSame(actual.log_likelihood, expected.log_likelihood, "log_likelihood");
  expectSame(actual.fit_gain, expected.fit_gain, "fit_gain");
  expectSame(actual.divergence, expected.divergence, "divergence");
  EXPECT_EQ(actual.lost, expected.lost);
  EXPECT_EQ(actual.recovered, expected.recovered);
  expectSame(actual.effective_particles, expected.effective_particles, "effective_particles");
  EXPECT_EQ(actual.particle_evaluations, expected.particle_evaluations);
  EXPECT_EQ(actual.voxels, expected.voxels);
  ASSERT_EQ(actual.timings.size(), expected.timings.size());
  for (std::size_t i = 0; i < expected.timings.size(); ++i) {
    EXPECT_EQ(actual.timings[i].name, expected.timings[i].name);
    expectSame(actual.timings[i].ms, expected.timings[i].ms, "timing");
  }
  expectSame(actual.frame_ms, expected.frame_ms, "frame_ms");
}

TrackRun testRun() {
  TrackRun run;
  run.filter = "vlmm";
  run.fps = 25.0;
  run.provenance = {{"sequence", "seq/"}, {"seed", 42}};
  return run;
}

TEST(TrackWriter, WhatIsWrittenReadsBack) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const TempDir dir("track_roundtrip");
  const body::BodyModel model = subject();
  const auto names = pointNames(model);
  std::vector<TrackFrame> frames;
  TrackWriter writer(dir.path(), model, names, testRun());
  for (const int index : {0, 1, 2, 3, 5}) {  // frame 4 skipped: frames need not be contiguous
    frames.push_back(trackFrame(model, index, rng));
    writer.write(frames.back());
  }
  writer.finish();

  const std::vector<TrackFrame> back = readTrack(dir.path() / "track.jsonl");
  ASSERT_EQ(back.size(), frames.size());
  for (std::size_t f = 0; f < frames.size(); ++f) expectSameFrame(back[f], frames[f]);

  const JointTable table = readJoints(dir.path() / "joints3d.csv");
  EXPECT_EQ(table.names, names);
  ASSERT_EQ(table.frames.size(), frames.size());
  for (const TrackFrame& frame : frames)
    for (std::size_t i = 0; i < names.size(); ++i)
      EXPECT_LT((table.frames.at(frame.frame).at(names[i]) - frame.joints[i]).norm(), 1e-6);  // 6 decimals
  EXPECT_EQ(readTextFile(dir.path() / "joints3d.csv").rfind("frame,joint,x,y,z\n0,pelvis,", 0), 0u);

  const auto run = nlohmann::json::parse(readTextFile(dir.path() / "run.json"));
  EXPECT_EQ(run["format"], "pirouette-track 1");
  EXPECT_EQ(run["filter"], "vlmm");
  EXPECT_EQ(run["frames"], 5);
  // poses.bvh keeps the time axis: frame 4, never tracked, holds frame 3's pose.
  const body::BvhMotion bvh = body::readBvh(dir.path() / "poses.bvh");
  ASSERT_EQ(bvh.frameCount(), 6);
  for (int c = 0; c < bvh.channel_count; ++c) EXPECT_EQ(bvh.frame(4)[c], bvh.frame(3)[c]) << "channel " << c;
  EXPECT_EQ(run["finished"], true);
  EXPECT_EQ(run["provenance"]["seed"], 42);
  EXPECT_EQ(run["joints"].get<std::vector<std::string>>(), names);
  EXPECT_EQ(run["pose"].size(), 25u);
}

TEST(TrackWriter, TheBvhsOwnKinematicsPutsTheJointsWhereTheModelDid) {
  // Independent truth: poses.bvh is read with the BVH reader and evaluated channel by channel
  // (bvh.h), then taken from its documented axes (Y up, cm) to the world (Z up, m).
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const TempDir dir("track_bvh");
  const body::BodyModel model = subject();
  const auto names = pointNames(model);
  std::vector<TrackFrame> frames;
  TrackWriter writer(dir.path(), model, names, testRun());
  for (int index = 0; index < 6; ++index) {
    frames.push_back(trackFrame(model, index, rng));
    writer.write(frames.back());
  }
  writer.finish();

  const body::BvhMotion bvh = body::readBvh(dir.path() / "poses.bvh");
  ASSERT_EQ(bvh.frameCount(), 6);
  EXPECT_NEAR(bvh.frame_time, 1.0 / 25.0, 1e-6);
  const Eigen::Matrix3d world_from_file = (Eigen::Matrix3d() << 1, 0, 0, 0, 0, -1, 0, 1, 0).finished() * 0.01;
  double worst = 0.0;
  for (int f = 0; f < bvh.frameCount(); ++f) {
    const auto joints = body::bvhJointPositions(bvh, f);
    for (std::size_t i = 0; i < names.size(); ++i) {
      const bool end = names[i].ends_with(".end");
      const int joint = bvh.findJoint(end ? names[i].substr(0, names[i].size() - 4) : names[i]);
      ASSERT_GE(joint, 0) << names[i];
      const Eigen::Vector3d file = end ? body::bvhEndSitePosition(bvh, f, joint) : joints[joint];
      worst = std::max(worst, (world_from_file * file - frames[f].joints[i]).norm());
    }
  }
  EXPECT_LT(worst, 1e-3);
}

TEST(TrackWriter, EveryFrameIsOnDiskBeforeTheRunEnds) {
  Rng rng(1);
  const TempDir dir("track_live");
  const body::BodyModel& model = body::BodyModel::builtin();
  TrackWriter writer(dir.path(), model, pointNames(model), testRun());
  writer.write(trackFrame(model, 0, rng));
  writer.write(trackFrame(model, 1, rng));
  EXPECT_EQ(readTrack(dir.path() / "track.jsonl").size(), 2u);
  EXPECT_EQ(readJoints(dir.path() / "joints3d.csv").frames.size(), 2u);
  EXPECT_EQ(nlohmann::json::parse(readTextFile(dir.path() / "run.json"))["finished"], false);
  EXPECT_FALSE(fs::exists(dir.path() / "poses.bvh"));
}

TEST(TrackWriter, RefusesANonEmptyFolderUnlessForcedAndThenReplacesOnlyItsOwnFiles) {
  Rng rng(2);
  const TempDir dir("track_refuse");
  const body::BodyModel& model = body::BodyModel::builtin();
  fs::create_directories(dir.path());
  std::ofstream(dir.path() / "notes.txt") << "mine\n";
  std::ofstream(dir.path() / "report.json") << "{\"stale\": true}\n";
  const std::string message = errorOf([&] { TrackWriter(dir.path(), model, pointNames(model), testRun()); });
  EXPECT_NE(message.find("exists and is not empty (use --force"), std::string::npos) << message;
  {
    TrackWriter writer(dir.path(), model, pointNames(model), testRun(), /*force=*/true);
    writer.write(trackFrame(model, 0, rng));
    writer.finish();
  }
  EXPECT_TRUE(fs::exists(dir.path() / "notes.txt"));
  EXPECT_FALSE(fs::exists(dir.path() / "report.json"));  // it scored another run
  EXPECT_EQ(readTrack(dir.path() / "track.jsonl").size(), 1u);

  std::ofstream(dir.path().string() + ".file") << "x";
  EXPECT_NE(errorOf([&] { TrackWriter(dir.path().string() + ".file", model, pointNames(model), testRun(), true); })
                .find("exists and is not a folder"),
            std::string::npos);
  fs::remove(dir.path().string() + ".file");
}

TEST(TrackWriter, RefusesFramesItCouldNotWriteTruthfully) {
  Rng rng(3);
  const TempDir dir("track_bad_frames");
  const body::BodyModel& model = body::BodyModel::builtin();
  TrackWriter writer(dir.path(), model, pointNames(model), testRun());
  writer.write(trackFrame(model, 4, rng));
  EXPECT_NE(errorOf([&] { writer.write(trackFrame(model, 4, rng)); }).find("frame 4 after frame 4"), std::string::npos);
  TrackFrame short_pose = trackFrame(model, 5, rng);
  short_pose.pose.conservativeResize(24);
  EXPECT_NE(errorOf([&] { writer.write(short_pose); }).find("25 finite numbers"), std::string::npos);
  TrackFrame nan_joint = trackFrame(model, 5, rng);
  nan_joint.joints[3].x() = kNaN;
  EXPECT_NE(errorOf([&] { writer.write(nan_joint); }).find("finite joints"), std::string::npos);
  EXPECT_EQ(readTrack(dir.path() / "track.jsonl").size(), 1u);
}

// A valid two-joint track line for frame `frame`.
std::string goodLine(int frame) {
  return "{\"frame\":" + std::to_string(frame) +
         ",\"pose\":[0,1,2],\"joints\":{\"a\":[0,0,1],\"b\":[1,2,3]},\"lost\":false,\"timings\":{\"carve\":1.5},\"frame_ms\":null}";
}

TEST(ReadTrack, MalformedLinesNameTheFileAndLine) {
  const std::pair<std::string, std::string> cases[] = {
      {"{\"frame\":1,", "not valid JSON (at column"},
      {"[1,2,3]", "not a JSON object"},
      {"{\"pose\":[0,1,2],\"joints\":{\"a\":[0,0,1],\"b\":[1,2,3]}}", "no 'frame'"},
      {"{\"frame\":1.5,\"pose\":[0,1,2],\"joints\":{}}", "'frame' is not an integer: 1.5"},
      {"{\"frame\":-3,\"pose\":[0,1,2],\"joints\":{}}", "'frame' is negative"},
      {"{\"frame\":99999999999,\"pose\":[0,1,2],\"joints\":{}}", "'frame' is out of range"},
      {goodLine(0), "frame 0 after frame 0: frames must increase"},
      {"{\"frame\":1,\"pose\":[0,\"x\",2],\"joints\":{\"a\":[0,0,1],\"b\":[1,2,3]}}", "'pose'[1] is not a number: \"x\""},
      {"{\"frame\":1,\"pose\":[0,1],\"joints\":{\"a\":[0,0,1],\"b\":[1,2,3]}}", "'pose' has 2 values, the first line's 3"},
      {"{\"frame\":1,\"pose\":[0,1,2],\"joints\":{\"a\":[0,0,1]}}", "joint \"b\" is missing (the first line has it)"},
      {"{\"frame\":1,\"pose\":[0,1,2],\"joints\":{\"a\":[0,0,1],\"b\":[1,2,3],\"c\\n\":[1,2,3]}}", "joint \"c\\n\" is not in the first line"},
      {"{\"frame\":1,\"pose\":[0,1,2],\"joints\":{\"a\":[0,0],\"b\":[1,2,3]}}", "joint \"a\" is not [x, y, z]: an array of 2"},
      {"{\"frame\":1,\"pose\":" + std::string(100000, '[') + std::string(100000, ']') + "}", "'pose'[0] is not a number: an array of 1"},
      {"{\"frame\":1,\"pose\":[0,1,2],\"joints\":{\"a\":[0,0,1],\"b\":[1,2,3]},\"lost\":1}", "'lost' is not true or false: 1"},
      {"{\"frame\":1,\"pose\":[0,1,2],\"joints\":{\"a\":[0,0,1],\"b\":[1,2,3]},\"timings\":{\"carve\":\"fast\"}}",
       "timing \"carve\" is not a number: \"fast\""},
      {"{\"frame\":1,\"pose\":[0,1,2],\"joints\":{\"a\":[0,0,1],\"b\":[1,2,3]},\"frame_ms\":\"" + std::string(200, 'x') + "\"}",
       "'frame_ms' is not a number: \"xxx"},
      {"{\"frame\":1,\"pose\":[0,1,2],\"joints\":{\"a\":[0,0,1],\"b\":[1,2,3]},\"frame_ms\":1e999}", "a number too large for a double"},
  };
  for (const auto& [line, expected] : cases) {
    const std::string message = errorOf([&] { parseTrack(goodLine(0) + "\n\n" + line + "\n", "run/track.jsonl"); });
    EXPECT_EQ(message.rfind("run/track.jsonl:3: ", 0), 0u) << line << "\n" << message;
    EXPECT_NE(message.find(expected), std::string::npos) << line << "\n" << message;
    EXPECT_EQ(message.find('\n'), std::string::npos) << message;
    EXPECT_LT(message.size(), 160u) << message;
  }
  // CRLF and a missing final newline are fine; unknown fields are ignored.
  EXPECT_EQ(parseTrack(goodLine(0) + "\r\n" + goodLine(1).insert(1, "\"future\":[1],"), "t.jsonl").size(), 2u);
}

TEST(ReadJoints, MalformedRowsNameTheFileAndLine) {
  const std::string header = "frame,joint,x,y,z\n";
  const std::pair<std::string, std::string> cases[] = {
      {"", "gt.csv:1: empty: expected the header"},
      {"frame,joint,x,y\n", "gt.csv:1: expected the header 'frame,joint,x,y,z'"},
      {header + "0,pelvis,1,2\n", "gt.csv:2: expected 5 fields"},
      {header + "0,pelvis,1,2,3\nx,head,1,2,3\n", "gt.csv:3: frame: expected a number, found \"x\""},
      {header + "-1,pelvis,1,2,3\n", "gt.csv:2: frame: negative"},
      {header + "0,,1,2,3\n", "gt.csv:2: joint: empty name"},
      {header + "0,pelvis,1,2,3e\n", "gt.csv:2: z: expected a number"},
      {header + "0,pelvis,nan,2,3\n", "gt.csv:2: x: not a finite number"},
      {header + "0,pelvis,1,2,3\n0,pelvis,1,2,3\n", "gt.csv:3: frame 0: joint \"pelvis\" given twice"},
  };
  for (const auto& [text, expected] : cases) {
    const std::string message = errorOf([&] { parseJoints(text, "gt.csv"); });
    EXPECT_EQ(message.rfind(expected, 0), 0u) << text << "\n" << message;
  }
  const JointTable table = parseJoints("frame,joint,x,y,z\r\n3, head ,1.5,-2,0.25\r\n\r\n", "gt.csv");
  EXPECT_EQ(table.frames.at(3).at("head"), Eigen::Vector3d(1.5, -2, 0.25));
}

// The renderer's groundtruth/poses.csv: the header names every pose value of the body model.
std::string posesText(const body::BodyModel& model, const std::vector<Eigen::VectorXd>& poses) {
  std::string text = "frame";
  for (int i = 0; i < model.poseSize(); ++i) text += "," + model.poseName(i);
  text += "\n";
  for (std::size_t f = 0; f < poses.size(); ++f) {
    text += std::to_string(f);
    for (int i = 0; i < poses[f].size(); ++i) text += fmt::format(",{:.17g}", poses[f][i]);
    text += "\n";
  }
  return text;
}

TEST(ReadPoses, ReadsTheRenderersPosesAndNamesTheLineOfWhatIsWrong) {
  PIROUETTE_FRESH_SEED(seed);
  Rng rng(seed);
  const body::BodyModel& model = body::BodyModel::builtin();
  std::vector<Eigen::VectorXd> poses;
  for (int f = 0; f < 3; ++f) poses.push_back(trackFrame(model, f, rng).pose);
  const std::string good = posesText(model, poses);
  const auto read = parsePoses(good, "poses.csv", model);
  ASSERT_EQ(read.size(), 3u);
  for (int f = 0; f < 3; ++f) EXPECT_EQ(read.at(f), poses[f]) << f;
  const std::string header = good.substr(0, good.find('\n') + 1);
  const std::string row = good.substr(header.size(), good.find('\n', header.size()) + 1 - header.size());
  const std::pair<std::string, std::string> cases[] = {
      {"", "poses.csv:1: empty"},
      {"frame,joint,x,y,z\n", "poses.csv:1: expected the header of this body model's 25 pose values"},
      {header + "0,1,2\n", "poses.csv:2: expected 26 fields"},
      {header + row + row, "poses.csv:3: frame 0 given twice"},
      {header + "-1" + row.substr(1), "poses.csv:2: frame: negative"},
      {header + row.substr(0, row.rfind(',')) + ",nan\n", "poses.csv:2: r_foot."},
  };
  for (const auto& [text, expected] : cases) {
    const std::string message = errorOf([&] { parsePoses(text, "poses.csv", model); });
    EXPECT_EQ(message.rfind(expected, 0), 0u) << text << "\n" << message;
  }
}

// Seeded random mutation (tests/support/mutate.h): every mutant reads or throws Error.
TEST(TrackFuzz, MutatedFilesNeverCrash) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  Rng poses(seed);
  const body::BodyModel& model = body::BodyModel::builtin();
  std::string track, joints = "frame,joint,x,y,z\n";
  std::vector<Eigen::VectorXd> pose_rows;
  std::vector<std::string> names = pointNames(model);
  for (int f = 0; f < 3; ++f) {
    TrackFrame frame = trackFrame(model, f, poses);
    track += goodLine(f) + "\n";
    joints += jointRows(f, names, frame.joints);
    pose_rows.push_back(frame.pose);
  }
  const std::string pose_table = posesText(model, pose_rows);
  const std::vector<std::string> tokens = {"{", "}", "[", "]", ",", ":", "\"", "null", "true", "nan", "1e999", "-1",
                                           "\"frame\"", "\"joints\"", "\"pose\"", "\n", "\r\n", "\\u0000", "18446744073709551616"};
  int rejected = 0;
  for (int i = 0; i < 3000; ++i) {
    try {
      if (i % 3 == 0) {
        parseTrack(testing::mutate(track, tokens, rng), "mutant.jsonl");
      } else if (i % 3 == 1) {
        parseJoints(testing::mutate(joints, tokens, rng), "mutant.csv");
      } else {
        parsePoses(testing::mutate(pose_table, tokens, rng), "mutant.csv", model);
      }
    } catch (const Error& e) {
      ++rejected;
      EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << e.what();
    }
  }
  EXPECT_GT(rejected, 0);
}

}  // namespace
}  // namespace pirouette::io
