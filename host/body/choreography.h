#pragma once
// The built-in choreography: short keyframed phrases (assets/choreography/*.phrase) in the body
// model's joint space, and a generator that strings them into varied takes, so that a fresh
// machine has minutes of training motion and a separate test take with nothing downloaded.
//
// A phrase file (assets/choreography/plie.phrase is a commented example):
//   pirouette-phrase 1
//   about ONE LINE, SHOWN BY `pirouette choreo --list`
//   stance NAME VALUE …         optional, before the first key: this phrase's neutral stance,
//                               over the built-in one (arms low and a little away from the body)
//   key TIME [NAME VALUE …]     a keyframe TIME s into the phrase: the first at 0, then each
//                               at least 0.05 s after the one before
//   NAME VALUE [NAME VALUE …]   more values of the key (or stance) above
// NAME is a joint DOF as BodyModel::poseName spells it ("l_thigh.flex"), root.pitch or
// root.roll (degrees, inside the model's bounds; pitch and roll within ±60), or the root's
// motion since the phrase began, in the frame the dancer faced then: travel.forward and
// travel.left (m, within ±3), turn (degrees, + = to the dancer's left, counter-clockwise seen
// from above; within ±1080) and lift (m above floor contact, 0–1). An entry a key leaves out is
// the stance's, except travel and turn, which stay where the keys before left them.
//
// Signs on the default body model (the dancer faces −Y with the left side along +X; every one
// is checked by forward kinematics in tests/body/choreography_test.cc):
//   abdomen.flex, root.pitch   + bends / leans forward
//   root.roll                  + leans to the dancer's left
//   l_upper_arm.elevate        +90 arm down by the side, 0 out sideways (T-pose), −90 straight up
//   l_upper_arm.swing          − swings the arm forward, + back
//   l_forearm.flex             − bends the elbow;  l_forearm.twist turns the forearm about itself
//   l_thigh.flex               − leg forward (hip flexion), + leg back
//   l_thigh.abduct             − leg out to the side
//   l_shin.flex                + bends the knee;   l_shin.twist + turns the toes out
//   l_foot.flex                + points the foot, − pulls the toes up
//   r_…                        the mirror image: DOFs about the x axis (every flex but the
//                              forearm's, and forearm.twist) keep the sign, the others swap it.
#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"
#include "core/random.h"

namespace pirouette::body {

struct PhraseKey {
  double time = 0.0;  // s since the phrase's start
  // A pose of the model in the phrase's own frame, as if the dancer had started at the origin
  // facing −Y: root x, y = travel so far, root z = lift, root yaw = turn so far; root pitch,
  // roll and the joints as they are. Every entry is set (stance and carried travel filled in).
  Eigen::VectorXd pose;
};

struct Phrase {
  std::string name;   // the file's stem
  std::string about;
  Eigen::VectorXd stance;       // the neutral pose the keys deviate from (root entries 0)
  std::vector<PhraseKey> keys;  // ≥ 2, the first at time 0
  double seconds() const { return keys.back().time; }
};

// Throws Error "source:line: what is wrong" on malformed text; the name is source_name's stem.
Phrase parsePhrase(std::string_view text, const std::string& source_name, const BodyModel& model);
Phrase loadPhrase(const std::filesystem::path& path, const BodyModel& model);

// The training vocabulary (ballet-like and everyday phrases) and the held-out test phrase,
// parsed from the embedded assets against BodyModel::builtin().
const std::vector<Phrase>& builtinPhrases();
const Phrase& builtinTestPhrase();

// The pose's mirror image through the dancer's sagittal plane (world x → −x at yaw 0): left and
// right segments swapped, and every rotation about the y or z axis negated (the model's
// segment frames are world-aligned at rest, so reflecting x flips exactly those).
Eigen::VectorXd mirrorPose(const BodyModel& model, const Eigen::VectorXd& pose);

struct PhraseInTake {
  std::string name;
  double start = 0.0;      // s into the take
  double tempo = 1.0;      // 1.25: played in 0.8 of its authored time
  double amplitude = 1.0;  // scale of the joints' deviations from the stance
  double travel = 1.0;     // scale of its travel
  bool mirrored = false;
};

struct Take {
  std::string name;
  double fps = 30.0;
  std::vector<Eigen::VectorXd> poses;  // world poses, the lowest foot point on the floor (+ lift)
  std::vector<PhraseInTake> phrases;   // in the order they are danced
  double seconds() const { return static_cast<double>(poses.size()) / fps; }
};

// `phrases` danced one after another, each with its own variation drawn from rng (tempo
// ×0.8–1.25, amplitude ×0.8–1.1, travel ×0.85–1.15, mirrored half the time, heading turned by
// up to ±45° — or further, back towards the centre, when its travel would leave the 3 m × 3 m
// area around the origin, and with the travel shortened when no heading keeps it inside),
// joined by transitions in which the dancer turns on the spot. The
// keys are joined by one C¹ monotone cubic, so angles never overshoot them (nor the bounds the
// keys are clamped to). Cut at `seconds` when given; otherwise it ends with the last key.
Take generateTake(const BodyModel& model, std::span<const Phrase> phrases, double fps, Rng& rng,
                  std::optional<double> seconds = std::nullopt);

inline constexpr double kDefaultTrainingSeconds = 240.0;

struct TakeOptions {
  std::uint64_t seed = 1;
  double fps = 30.0;
  double training_seconds = kDefaultTrainingSeconds;
};

// A take by name, on BodyModel::builtin():
//   a built-in phrase's name   that phrase, varied by the seed
//   "training"                 every built-in phrase, in random rounds (each round all of them
//                              in a fresh order), varied by the seed, training_seconds long
//   "test"                     the test phrase, which training never contains, at one fixed
//                              variation whatever the seed
//   a path ending in .phrase   that file, varied by the seed (for authoring new phrases)
// Throws Error for anything else, naming the takes there are.
Take makeTake(std::string_view name, const TakeOptions& options);

struct TakeInfo {
  std::string name;
  std::string about;
  double seconds = 0.0;  // of the take makeTake gives for these options
};
std::vector<TakeInfo> listTakes(const TakeOptions& options);

}  // namespace pirouette::body
