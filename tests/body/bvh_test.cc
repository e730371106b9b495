#include "body/bvh.h"

#include <functional>
#include <random>

#include <gtest/gtest.h>

#include "core/error.h"
#include "core/text_lines.h"
#include "support/mutate.h"
#include "support/shared_data.h"
#include "support/test_seed.h"

namespace pirouette::body {
namespace {


const std::filesystem::path kMixed = testing::testDataDir() / "bvh" / "crlf_mixed_orders.bvh";

void expectNear(const Eigen::Vector3d& actual, const Eigen::Vector3d& expected, double tolerance = 1e-6) {
  EXPECT_LT((actual - expected).norm(), tolerance) << "actual " << actual.transpose() << ", expected "
                                                   << expected.transpose();
}

TEST(Bvh, ReadsCrlfTabsMixedChannelOrdersAndEndSites) {
  const BvhMotion motion = readBvh(kMixed);
  ASSERT_EQ(motion.joints.size(), 4u);
  EXPECT_EQ(motion.channel_count, 11);
  EXPECT_EQ(motion.frameCount(), 3);
  EXPECT_NEAR(motion.frame_time, 0.0333333, 1e-9);
  EXPECT_EQ(motion.joints[1].channels,
            (std::vector{BvhChannel::kXrotation, BvhChannel::kZrotation, BvhChannel::kYrotation}));
  EXPECT_TRUE(motion.joints[3].channels.empty());
  ASSERT_TRUE(motion.joints[2].end_site);
}

TEST(Bvh, ForwardKinematicsMatchesHandComputedPositions) {
  // Worked by hand from the format's definition (see crlf_mixed_orders.bvh): R = R(ch1)·R(ch2)…
  const BvhMotion motion = readBvh(kMixed);
  auto p = bvhJointPositions(motion, 1);
  expectNear(p[0], {1, 2, 3});
  expectNear(p[1], {1, 12, 3});
  expectNear(p[2], {6, 12, 3});
  expectNear(p[3], {1, 2, -1});
  expectNear(bvhEndSitePosition(motion, 1, 2), {6, 15, 3});
  expectNear(bvhEndSitePosition(motion, 1, 3), {1, 0, -1});
  p = bvhJointPositions(motion, 2);
  expectNear(p[1], {-11, 0.5, 2});
  expectNear(p[2], {-7.4644661, 0.5, 5.5355339});
  expectNear(bvhEndSitePosition(motion, 2, 2), {-9.5857864, 0.5, 7.6568542});
  expectNear(bvhEndSitePosition(motion, 2, 3), {1, 4.5, 2});
}

TEST(Bvh, FrameTimeOverrideAndLeadingFramesSkipped) {
  BvhReadOptions options;
  options.frame_time = 1.0 / 60.0;
  options.first_frame = 1;
  const BvhMotion motion = readBvh(kMixed, options);
  EXPECT_EQ(motion.frameCount(), 2);
  EXPECT_DOUBLE_EQ(motion.frame_time, 1.0 / 60.0);
  EXPECT_DOUBLE_EQ(motion.frame(0)[0], 1.0);  // was frame 1
}

TEST(Bvh, RoundTripKeepsJointPositions) {
  const BvhMotion original = readBvh(kMixed);
  const BvhMotion again = parseBvh(formatBvh(original), "round-trip");
  ASSERT_EQ(again.joints.size(), original.joints.size());
  for (int f = 0; f < original.frameCount(); ++f) {
    const auto a = bvhJointPositions(original, f);
    const auto b = bvhJointPositions(again, f);
    for (std::size_t j = 0; j < a.size(); ++j) expectNear(b[j], a[j], 1e-4);
  }
}

struct Malformed {
  const char* what;
  std::function<std::string(std::string)> edit;
  const char* message;  // expected part of the error
};

std::string replaceFirst(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  if (at == std::string::npos) throw std::logic_error("test edit does not apply: " + from);
  return text.replace(at, from.size(), to);
}

TEST(Bvh, MalformedFilesGiveFileLineErrors) {
  const std::string good = readTextFile(kMixed);
  const std::vector<Malformed> cases = {
      {"truncated", [](std::string t) { return t.substr(0, t.size() / 2); }, "test.bvh:"},
      {"truncated motion", [](std::string t) { return t.substr(0, t.rfind("-1 0.5")); }, "file ends after 2 of 3 frames"},
      {"wrong channel count", [](std::string t) { return replaceFirst(t, "CHANNELS 2 Zrotation Xrotation", "CHANNELS 3 Zrotation Xrotation"); }, "unknown channel"},
      {"too many values", [](std::string t) { return replaceFirst(t, "1 2 3 90", "1 2 3 4 90"); }, "frame 1 has 12 values, expected 11"},
      {"not a number", [](std::string t) { return replaceFirst(t, "1 2 3 90", "1 two 3 90"); }, "expected a channel value, found 'two'"},
      {"NaN", [](std::string t) { return replaceFirst(t, "1 2 3 90", "1 nan 3 90"); }, "not finite"},
      {"infinite offset", [](std::string t) { return replaceFirst(t, "OFFSET 0 10 0", "OFFSET 0 1e999 0"); }, "OFFSET"},
      {"huge frame count", [](std::string t) { return replaceFirst(t, "Frames:\t3", "Frames:\t99999999999"); }, "more than this reader accepts"},
      {"fractional frames", [](std::string t) { return replaceFirst(t, "Frames:\t3", "Frames:\t2.5"); }, "whole number"},
      {"bad channel count", [](std::string t) { return replaceFirst(t, "CHANNELS 0", "CHANNELS 9"); }, "channel count must be 0 to 6"},
      {"missing brace", [](std::string t) { return replaceFirst(t, "\tJOINT Side\r\n\t{", "\tJOINT Side\r\n"); }, "expected '{'"},
      {"duplicate joint", [](std::string t) { return replaceFirst(t, "JOINT Side", "JOINT Chain1"); }, "defined twice"},
      {"no MOTION", [](std::string t) { return replaceFirst(t, "MOTION", "MOTON"); }, "expected 'MOTION'"},
      {"zero frame time", [](std::string t) { return replaceFirst(t, "0.0333333", "0"); }, "frame time must be > 0"},
      {"trailing text", [](std::string t) { return t + "1 2 3\n"; }, "text after the last of 3 frames"},
      {"empty", [](std::string) { return std::string(); }, "expected 'HIERARCHY'"},
  };
  for (const auto& c : cases) {
    try {
      parseBvh(c.edit(good), "test.bvh");
      ADD_FAILURE() << c.what << ": no error";
    } catch (const Error& e) {
      const std::string message = e.what();
      EXPECT_EQ(message.rfind("test.bvh:", 0), 0u) << c.what << ": " << message;
      EXPECT_NE(message.find(c.message), std::string::npos) << c.what << ": " << message;
    }
  }
}

TEST(Bvh, ErrorsNameTheLineOfTheProblem) {
  const std::string good = readTextFile(kMixed);
  try {
    parseBvh(replaceFirst(good, "1 2 3 90", "1 two 3 90"), "test.bvh");
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind("test.bvh:34:", 0), 0u) << e.what();  // the second motion line
  }
}

TEST(Bvh, DeepNestingIsRefusedNotOverflowed) {
  std::string text = "HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 0\n";
  const int depth = 100000;
  for (int i = 1; i < depth; ++i) text += "JOINT j" + std::to_string(i) + "\n{\nOFFSET 0 0 1\nCHANNELS 0\n";
  EXPECT_THROW(parseBvh(text, "deep.bvh"), Error);
}

// The seeded random-mutation fuzz test (clang's libFuzzer is not in the default toolchain):
// every mutant of every corpus file either parses or throws pirouette::Error — nothing else,
// no crash, no hang. Run it under the asan preset to also catch memory errors.
TEST(BvhFuzz, MutatedCorpusNeverCrashes) {
  PIROUETTE_FRESH_SEED(seed);
  std::mt19937_64 rng(seed);
  std::vector<std::string> corpus;
  for (const auto& entry : std::filesystem::directory_iterator(testing::testDataDir() / "bvh")) {
    corpus.push_back(readTextFile(entry.path()));
  }
  ASSERT_FALSE(corpus.empty());
  const std::vector<std::string> tokens = {"{", "}", "JOINT", "End", "Site", "ROOT", "CHANNELS", "OFFSET", "MOTION",
                                           "Frames:", "Frame", "Time:", "nan", "1e308", "-0", "\r\n", "\t", "999999999"};
  int parsed = 0, rejected = 0;
  for (int i = 0; i < 3000; ++i) {
    const std::string text = testing::mutate(corpus[rng() % corpus.size()], tokens, rng);
    try {
      const BvhMotion motion = parseBvh(text, "mutant.bvh");
      for (int f = 0; f < std::min(motion.frameCount(), 3); ++f) bvhJointPositions(motion, f);
      ++parsed;
    } catch (const Error&) {
      ++rejected;
    }
  }
  EXPECT_GT(rejected, 0);
  RecordProperty("parsed", parsed);
}

TEST(BvhRealData, BonesKeepTheirLengthInEveryFrame) {
  // An invariant of rigid-body FK that the channel-by-channel evaluation must keep on real
  // CMU frames: every joint stays |offset| from its parent.
  const auto path = testing::sharedDataDir() / "mocap" / "train" / "135_03.bvh";
  PIROUETTE_REQUIRE_SHARED_DATA(path);
  const BvhMotion motion = readBvh(path);
  EXPECT_EQ(motion.joints.size(), 43u);
  EXPECT_EQ(motion.channel_count, 132);
  for (int f = 0; f < motion.frameCount(); f += 97) {
    const auto p = bvhJointPositions(motion, f);
    for (std::size_t j = 1; j < motion.joints.size(); ++j) {
      EXPECT_NEAR((p[j] - p[motion.joints[j].parent]).norm(), motion.joints[j].offset.norm(), 1e-9);
    }
  }
}

TEST(BvhRealData, ChannelByChannelMatchesQuaternionComposition) {
  // The same FK computed independently: quaternions composed per channel.
  const auto path = testing::sharedDataDir() / "mocap" / "train" / "60_01.bvh";
  PIROUETTE_REQUIRE_SHARED_DATA(path);
  const BvhMotion motion = readBvh(path);
  for (int f : {0, 10, 500, 2000}) {
    const auto values = motion.frame(f);
    std::vector<Eigen::Quaterniond> rotation(motion.joints.size());
    std::vector<Eigen::Vector3d> position(motion.joints.size());
    for (std::size_t j = 0; j < motion.joints.size(); ++j) {
      const BvhJoint& joint = motion.joints[j];
      Eigen::Quaterniond local = Eigen::Quaterniond::Identity();
      Eigen::Vector3d translation = joint.offset;
      for (std::size_t c = 0; c < joint.channels.size(); ++c) {
        const double v = values[joint.first_channel + c];
        const double radians = v * M_PI / 180.0;
        switch (joint.channels[c]) {
          case BvhChannel::kXposition: translation.x() += v; break;
          case BvhChannel::kYposition: translation.y() += v; break;
          case BvhChannel::kZposition: translation.z() += v; break;
          case BvhChannel::kXrotation: local = local * Eigen::Quaterniond(Eigen::AngleAxisd(radians, Eigen::Vector3d::UnitX())); break;
          case BvhChannel::kYrotation: local = local * Eigen::Quaterniond(Eigen::AngleAxisd(radians, Eigen::Vector3d::UnitY())); break;
          case BvhChannel::kZrotation: local = local * Eigen::Quaterniond(Eigen::AngleAxisd(radians, Eigen::Vector3d::UnitZ())); break;
        }
      }
      if (joint.parent < 0) {
        rotation[j] = local;
        position[j] = translation;
      } else {
        rotation[j] = rotation[joint.parent] * local;
        position[j] = position[joint.parent] + rotation[joint.parent] * translation;
      }
    }
    const auto p = bvhJointPositions(motion, f);
    for (std::size_t j = 0; j < p.size(); ++j) expectNear(p[j], position[j], 1e-9);
  }
}

}  // namespace
}  // namespace pirouette::body
