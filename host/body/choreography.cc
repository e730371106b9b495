#include "body/choreography.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

#include <Eigen/Geometry>
#include <fmt/format.h>

#include "body/kinematics.h"
#include "core/embedded_assets.h"
#include "core/error.h"
#include "core/text_lines.h"

namespace pirouette::body {
namespace {

constexpr double kDegree = std::numbers::pi / 180.0;

// Root entries of the pose vector (body_model.h) as a phrase uses them.
constexpr int kLeft = 0, kBack = 1, kLift = 2, kTurn = 3, kPitch = 4, kRoll = 5;

// The training vocabulary, in assets/choreography/ (the CMake asset list names the same files).
constexpr std::array<std::string_view, 10> kTrainingPhrases = {
    "plie", "tendu", "port_de_bras", "arabesque", "pirouette", "jump", "walk", "turn", "reach", "wave"};
constexpr std::string_view kTestPhrase = "test";
// The seed of the test take's one variation. Training never dances the test phrase, so no
// training seed meets it; the value itself is arbitrary.
constexpr std::uint64_t kTestVariationSeed = 0x7e57;

// Where every phrase starts unless its `stance` says otherwise: arms low and a little away from
// the body, elbows soft — a person standing, not the model's T-pose rest.
constexpr std::pair<std::string_view, double> kNeutralStance[] = {
    {"l_upper_arm.elevate", 75}, {"r_upper_arm.elevate", -75}, {"l_forearm.flex", -15}, {"r_forearm.flex", 15}};

constexpr double kMinKeyGap = 0.05;       // s: closer keys would make the slopes explode
constexpr double kMaxPhraseSeconds = 600;
constexpr double kAreaHalfSize = 1.5;     // m: the root stays in [−1.5, 1.5]² when it can

// Variation ranges (per phrase in a take).
constexpr double kTempoMin = 0.8, kTempoMax = 1.25;
constexpr double kAmplitudeMin = 0.8, kAmplitudeMax = 1.1;
constexpr double kTravelMin = 0.85, kTravelMax = 1.15;
constexpr double kMaxHeadingChange = 45 * kDegree;

// --- parsing --------------------------------------------------------------------------------

// What a phrase entry sets: a pose entry, the factor from the file's unit and its allowed range.
struct Entry {
  int index = 0;
  double unit = 1.0;
  double min = 0.0, max = 0.0;  // in the file's unit
  bool carried = false;         // travel and turn: kept from the previous key when left out
};

std::optional<Entry> entryNamed(const BodyModel& model, std::string_view name) {
  if (name == "travel.forward") return Entry{kBack, -1.0, -3, 3, true};  // forward is −Y
  if (name == "travel.left") return Entry{kLeft, 1.0, -3, 3, true};
  if (name == "turn") return Entry{kTurn, kDegree, -1080, 1080, true};
  if (name == "lift") return Entry{kLift, 1.0, 0, 1, false};
  if (name == "root.pitch") return Entry{kPitch, kDegree, -60, 60, false};
  if (name == "root.roll") return Entry{kRoll, kDegree, -60, 60, false};
  const int index = model.poseIndex(name);
  if (index < kRootDofs) return std::nullopt;  // absent, or a root entry the generator sets
  const Dof& dof = model.dofs()[index - kRootDofs];
  return Entry{index, kDegree, dof.min / kDegree, dof.max / kDegree, false};
}

using Values = std::vector<std::optional<double>>;  // per pose entry, in pose units

struct DraftKey {
  double time = 0.0;
  Values values;
};

class PhraseParser {
 public:
  PhraseParser(std::string_view text, const std::string& source_name, const BodyModel& model)
      : file_(text, source_name), model_(model), stance_(model.poseSize()) {}

  Phrase parse() {
    file_.expectHeader("pirouette-phrase", 1);
    for (std::size_t i = 1; i < file_.lines().size(); ++i) parseLine(file_.lines()[i]);
    const int last_line = file_.lines().back().number;
    if (about_.empty()) throw fileError(file_.source(), last_line, "no 'about' line");
    if (keys_.size() < 2) throw fileError(file_.source(), last_line, "a phrase needs at least two keys");
    return resolve();
  }

 private:
  void parseLine(const TextLine& line) {
    const std::string_view kind = line.fields[0];
    if (kind == "about") {
      if (!about_.empty()) file_.fail(line, "'about' given twice");
      if (line.fields.size() < 2) file_.fail(line, "'about' needs a description");
      for (std::size_t f = 1; f < line.fields.size(); ++f) {
        if (f > 1) about_ += ' ';
        about_ += line.fields[f];
      }
    } else if (kind == "stance") {
      if (!keys_.empty()) file_.fail(line, "'stance' must come before the first key");
      if (stance_given_) file_.fail(line, "'stance' given twice");
      stance_given_ = true;
      addValues(line, 1, stance_);
    } else if (kind == "key") {
      if (line.fields.size() < 2) file_.fail(line, "'key' needs a time (s)");
      addKey(line, file_.number(line, 1));
      addValues(line, 2, keys_.back().values);
    } else if (!keys_.empty()) {
      addValues(line, 0, keys_.back().values);
    } else if (stance_given_) {
      addValues(line, 0, stance_);
    } else {
      file_.fail(line, fmt::format("expected about, stance or key, found '{}'", kind));
    }
  }

  void addKey(const TextLine& line, double time) {
    if (keys_.empty() && time != 0.0) file_.fail(line, "the first key must be at time 0");
    if (time > kMaxPhraseSeconds) file_.fail(line, fmt::format("a phrase lasts at most {} s", kMaxPhraseSeconds));
    if (!keys_.empty() && !(time >= keys_.back().time + kMinKeyGap)) {
      file_.fail(line, fmt::format("a key must come at least {} s after the one before ({} s)", kMinKeyGap,
                                   keys_.back().time));
    }
    keys_.push_back({time, Values(model_.poseSize())});
  }

  void addValues(const TextLine& line, std::size_t first, Values& values) {
    if ((line.fields.size() - first) % 2 != 0) file_.fail(line, "values come in NAME VALUE pairs");
    const bool in_stance = &values == &stance_;
    const bool in_first_key = keys_.size() == 1 && &values == &keys_.front().values;
    for (std::size_t f = first; f < line.fields.size(); f += 2) {
      const std::string_view name = line.fields[f];
      const std::optional<Entry> entry = entryNamed(model_, name);
      if (!entry) {
        file_.fail(line, fmt::format("unknown entry '{}' (a joint DOF such as l_thigh.flex, root.pitch, root.roll, "
                                     "travel.forward, travel.left, turn or lift)", name));
      }
      if (in_stance && (entry->carried || entry->index == kLift)) {
        file_.fail(line, fmt::format("a stance cannot set '{}' (joint angles, root.pitch and root.roll only)", name));
      }
      const double value = file_.number(line, f + 1);
      if (entry->carried && in_first_key && value != 0.0) {
        file_.fail(line, fmt::format("the first key cannot set '{}': a phrase starts where the dancer stands", name));
      }
      constexpr double kRounding = 1e-9;  // the bounds went through a degree→radian round trip
      if (value < entry->min - kRounding || value > entry->max + kRounding) {
        file_.fail(line, fmt::format("{} {} is outside [{}, {}]", name, value, entry->min, entry->max));
      }
      if (values[entry->index]) file_.fail(line, fmt::format("'{}' given twice", name));
      values[entry->index] = value * entry->unit;
    }
  }

  Eigen::VectorXd stancePose() const {
    Eigen::VectorXd pose = model_.restPose();
    for (const auto& [name, degrees] : kNeutralStance) {
      if (const int index = model_.poseIndex(name); index >= 0) pose[index] = degrees * kDegree;
    }
    for (int i = 0; i < model_.poseSize(); ++i) {
      if (stance_[i]) pose[i] = *stance_[i];
    }
    return pose.cwiseMax(model_.lowerBounds()).cwiseMin(model_.upperBounds());
  }

  Phrase resolve() const {
    Phrase phrase;
    phrase.name = std::filesystem::path(file_.source()).stem().string();
    phrase.about = about_;
    phrase.stance = stancePose();
    Eigen::VectorXd carried = phrase.stance;  // travel and turn start at 0
    for (const DraftKey& draft : keys_) {
      PhraseKey key{draft.time, phrase.stance};
      for (const int i : {kLeft, kBack, kTurn}) key.pose[i] = carried[i];
      for (int i = 0; i < model_.poseSize(); ++i) {
        if (draft.values[i]) key.pose[i] = *draft.values[i];
      }
      carried = key.pose;
      phrase.keys.push_back(std::move(key));
    }
    return phrase;
  }

  const TextLines file_;
  const BodyModel& model_;
  std::string about_;
  Values stance_;
  bool stance_given_ = false;
  std::vector<DraftKey> keys_;
};

std::string assetPath(std::string_view name) { return fmt::format("choreography/{}.phrase", name); }

Phrase builtinPhrase(std::string_view name) {
  return parsePhrase(embeddedAsset(assetPath(name)), "assets/" + assetPath(name), BodyModel::builtin());
}

// --- interpolation --------------------------------------------------------------------------

// Monotone cubic Hermite interpolation of keyed vectors, entry by entry (PCHIP: Fritsch–Carlson
// monotonicity, weighted harmonic-mean tangents): C¹, through every key, and within the two
// keys' values on every segment, so nothing overshoots — a repeated key is a hold, and angles
// keep to bounds the keys keep to. It starts and ends at rest.
class MonotoneSpline {
 public:
  MonotoneSpline(std::vector<double> times, std::vector<Eigen::VectorXd> values)
      : times_(std::move(times)), values_(std::move(values)), slopes_(values_.size()) {
    const std::size_t n = times_.size();
    slopes_.front() = slopes_.back() = Eigen::VectorXd::Zero(values_.front().size());
    for (std::size_t k = 1; k + 1 < n; ++k) {
      const double h0 = times_[k] - times_[k - 1], h1 = times_[k + 1] - times_[k];
      const Eigen::VectorXd d0 = (values_[k] - values_[k - 1]) / h0, d1 = (values_[k + 1] - values_[k]) / h1;
      slopes_[k] = Eigen::VectorXd::Zero(d0.size());
      for (Eigen::Index i = 0; i < d0.size(); ++i) {
        if (d0[i] * d1[i] <= 0) continue;  // a turning point (or a hold): flat
        const double w0 = 2 * h1 + h0, w1 = h1 + 2 * h0;
        slopes_[k][i] = (w0 + w1) / (w0 / d0[i] + w1 / d1[i]);  // weighted harmonic mean
      }
    }
  }

  Eigen::VectorXd at(double time) const {
    const std::size_t k = segmentAt(time);
    const double h = times_[k + 1] - times_[k];
    const double s = std::clamp((time - times_[k]) / h, 0.0, 1.0);
    const double s2 = s * s, s3 = s2 * s;
    return (2 * s3 - 3 * s2 + 1) * values_[k] + (s3 - 2 * s2 + s) * h * slopes_[k] + (3 * s2 - 2 * s3) * values_[k + 1] +
           (s3 - s2) * h * slopes_[k + 1];
  }

 private:
  std::size_t segmentAt(double time) const {
    const auto after = std::upper_bound(times_.begin(), times_.end(), time);
    const auto index = static_cast<std::size_t>(std::distance(times_.begin(), after));
    return std::clamp<std::size_t>(index, 1, times_.size() - 1) - 1;
  }

  std::vector<double> times_;
  std::vector<Eigen::VectorXd> values_, slopes_;
};

// --- variation and placement ----------------------------------------------------------------

struct Variation {
  double tempo = 1.0, amplitude = 1.0, travel = 1.0, heading_change = 0.0;
  bool mirrored = false;
};

Variation drawVariation(Rng& rng) {
  Variation v;
  v.tempo = std::exp(rng.uniform(std::log(kTempoMin), std::log(kTempoMax)));  // as often faster as slower
  v.amplitude = rng.uniform(kAmplitudeMin, kAmplitudeMax);
  v.travel = rng.uniform(kTravelMin, kTravelMax);
  v.heading_change = rng.uniform(-kMaxHeadingChange, kMaxHeadingChange);
  v.mirrored = rng.uniform() < 0.5;
  return v;
}

// The phrase's keys with the variation applied, still in the phrase's own frame.
std::vector<PhraseKey> variedKeys(const BodyModel& model, const Phrase& phrase, const Variation& v) {
  const Eigen::VectorXd lower = model.lowerBounds(), upper = model.upperBounds();
  std::vector<PhraseKey> keys;
  for (const PhraseKey& key : phrase.keys) {
    Eigen::VectorXd pose = phrase.stance + v.amplitude * (key.pose - phrase.stance);  // lift too (stance: 0)
    pose[kTurn] = key.pose[kTurn];  // a pirouette stays a whole turn
    pose[kLeft] = v.travel * key.pose[kLeft];
    pose[kBack] = v.travel * key.pose[kBack];
    if (v.mirrored) pose = mirrorPose(model, pose);
    keys.push_back({key.time / v.tempo, pose.cwiseMax(lower).cwiseMin(upper)});
  }
  return keys;
}

struct Placement {
  Eigen::Vector2d position = Eigen::Vector2d::Zero();
  double heading = 0.0;  // yaw of the phrase's frame
};

Eigen::Vector2d worldPosition(const Placement& placement, const Eigen::VectorXd& local) {
  return Eigen::Rotation2Dd(placement.heading) * Eigen::Vector2d(local[kLeft], local[kBack]) + placement.position;
}

// How far (m) the keys' root positions reach outside the area. The spline stays between two
// keys' values on every segment, so keys inside the area keep the whole path inside it.
double areaOverflow(const std::vector<PhraseKey>& keys, const Placement& placement) {
  double overflow = 0.0;
  for (const PhraseKey& key : keys) {
    overflow = std::max(overflow, (worldPosition(placement, key.pose).cwiseAbs().array() - kAreaHalfSize).maxCoeff());
  }
  return overflow;
}

double wrapAngle(double angle) { return std::remainder(angle, 2 * std::numbers::pi); }

// The heading for the next phrase: the wished-for change of direction when the phrase's travel
// then stays inside the area, else the nearest change (in 15° steps) that keeps it inside —
// which turns the dancer back towards the centre — else the one that leaves it least.
double chooseHeading(const std::vector<PhraseKey>& keys, const Eigen::Vector2d& position, double yaw, double wished) {
  constexpr double kStep = 15 * kDegree;
  constexpr int kSteps = 12;  // ±180°
  double best = yaw + wished, least_overflow = INFINITY;
  for (int k = 0; k <= 2 * kSteps; ++k) {
    const int step = (k % 2 == 0 ? 1 : -1) * ((k + 1) / 2);  // 0, −1, 1, −2, 2, …
    const double heading = yaw + wrapAngle(wished + step * kStep);
    const double overflow = areaOverflow(keys, {position, heading});
    if (overflow <= 0) return heading;
    if (overflow < least_overflow) {
      least_overflow = overflow;
      best = heading;
    }
  }
  return best;
}

// The first phrase of a take starts where its travel is centred on the origin.
Eigen::Vector2d centredStart(const std::vector<PhraseKey>& keys, double heading) {
  Eigen::Vector2d low = Eigen::Vector2d::Constant(INFINITY), high = -low;
  for (const PhraseKey& key : keys) {
    const Eigen::Vector2d p = worldPosition({Eigen::Vector2d::Zero(), heading}, key.pose);
    low = low.cwiseMin(p);
    high = high.cwiseMax(p);
  }
  return -0.5 * (low + high);
}

// Time to turn on the spot between two phrases: a moment to settle, plus 1.2 s per half turn.
double transitionSeconds(double turn) { return 0.6 + 1.2 * std::abs(turn) / std::numbers::pi; }

// Every key of the take in world terms (root z still the lift), on one time line.
struct Timeline {
  std::vector<double> times;
  std::vector<Eigen::VectorXd> poses;

  double end() const { return times.back(); }
  const Eigen::VectorXd& last() const { return poses.back(); }
};

struct PlacedPhrase {
  std::vector<PhraseKey> keys;  // varied, in the phrase's frame
  Placement placement;
  double start = 0.0;  // s into the take
};

// Where the next phrase is danced and which way it faces: a take's first phrase centred on the
// origin; each later one from where the last ended, facing the heading chooseHeading picks,
// after a turn on the spot. When no heading keeps its travel inside the area, the travel is
// shortened (in v) until one does.
PlacedPhrase placePhrase(const BodyModel& model, const Phrase& phrase, Variation& v, const Timeline& timeline) {
  constexpr double kShorten = 0.9, kShortest = 0.01;
  const bool first = timeline.times.empty();
  PlacedPhrase placed;
  for (;;) {
    placed.keys = variedKeys(model, phrase, v);
    if (first) {
      placed.placement.heading = v.heading_change;
      placed.placement.position = centredStart(placed.keys, v.heading_change);
    } else {
      placed.placement.position = timeline.last().head<2>();
      placed.placement.heading = chooseHeading(placed.keys, placed.placement.position, timeline.last()[kTurn], v.heading_change);
    }
    if (areaOverflow(placed.keys, placed.placement) <= 0 || v.travel < kShortest) break;
    v.travel *= kShorten;
  }
  if (!first) placed.start = timeline.end() + transitionSeconds(placed.placement.heading - timeline.last()[kTurn]);
  return placed;
}

// --- the take -------------------------------------------------------------------------------

void appendPhrase(Timeline& timeline, const PlacedPhrase& placed) {
  for (const PhraseKey& key : placed.keys) {
    Eigen::VectorXd pose = key.pose;
    pose.head<2>() = worldPosition(placed.placement, key.pose);
    pose[kTurn] += placed.placement.heading;
    timeline.times.push_back(placed.start + key.time);
    timeline.poses.push_back(std::move(pose));
  }
}

// Puts the lowest foot point (ankles and toes) at the floor plus the lift held in root z.
class FloorContact {
 public:
  explicit FloorContact(const BodyModel& model)
      : model_(model),
        feet_{model.point("l_foot"), model.point("l_foot.end"), model.point("r_foot"), model.point("r_foot.end")} {}

  void stand(Eigen::VectorXd& pose) const {
    const double lift = pose[kLift];
    pose[kLift] = 0.0;
    const auto frames = forwardKinematics(model_, pose);
    double lowest = INFINITY;
    for (const ModelPoint& foot : feet_) lowest = std::min(lowest, pointPosition(frames, foot).z());
    pose[kLift] = lift - lowest;
  }

 private:
  const BodyModel& model_;
  std::array<ModelPoint, 4> feet_;
};

std::vector<Eigen::VectorXd> sampleFrames(const BodyModel& model, const Timeline& timeline, double fps, int frames) {
  const MonotoneSpline spline(timeline.times, timeline.poses);
  const FloorContact floor(model);
  std::vector<Eigen::VectorXd> poses;
  poses.reserve(frames);
  for (int f = 0; f < frames; ++f) {
    Eigen::VectorXd pose = spline.at(f / fps);
    floor.stand(pose);
    poses.push_back(std::move(pose));
  }
  return poses;
}

// Rounds of every training phrase, each round in a fresh order, enough to fill `seconds` even
// when every phrase is danced at the fastest tempo.
std::vector<Phrase> trainingOrder(double seconds, Rng& rng) {
  std::vector<Phrase> order;
  for (double authored = 0.0; authored < kTempoMax * seconds;) {
    std::vector<Phrase> round = builtinPhrases();
    for (std::size_t i = round.size() - 1; i > 0; --i) {  // Fisher–Yates, on our own Rng
      const auto j = std::min(i, static_cast<std::size_t>(rng.uniform(0.0, static_cast<double>(i + 1))));
      std::swap(round[i], round[j]);
    }
    for (Phrase& phrase : round) {
      authored += phrase.seconds();
      order.push_back(std::move(phrase));
    }
  }
  return order;
}

std::string takeNames() {
  std::string names;
  for (const Phrase& phrase : builtinPhrases()) names += phrase.name + ", ";
  return names + "training, test";
}

}  // namespace

Phrase parsePhrase(std::string_view text, const std::string& source_name, const BodyModel& model) {
  return PhraseParser(text, source_name, model).parse();
}

Phrase loadPhrase(const std::filesystem::path& path, const BodyModel& model) {
  return parsePhrase(readTextFile(path), path.string(), model);
}

const std::vector<Phrase>& builtinPhrases() {
  static const std::vector<Phrase> phrases = [] {
    std::vector<Phrase> parsed;
    for (const std::string_view name : kTrainingPhrases) parsed.push_back(builtinPhrase(name));
    return parsed;
  }();
  return phrases;
}

const Phrase& builtinTestPhrase() {
  static const Phrase phrase = builtinPhrase(kTestPhrase);
  return phrase;
}

Eigen::VectorXd mirrorPose(const BodyModel& model, const Eigen::VectorXd& pose) {
  Eigen::VectorXd mirrored = pose;
  mirrored[kLeft] = -pose[kLeft];
  mirrored[kTurn] = -pose[kTurn];  // yaw is about z
  mirrored[kRoll] = -pose[kRoll];  // roll is about y; pitch, about x, keeps its sign
  const auto& segments = model.segments();
  for (std::size_t d = 0; d < model.dofs().size(); ++d) {
    const Dof& dof = model.dofs()[d];
    std::string partner = segments[dof.segment].name;
    if (partner.starts_with("l_")) {
      partner[0] = 'r';
    } else if (partner.starts_with("r_")) {
      partner[0] = 'l';
    }
    const int target = model.poseIndex(partner + "." + dof.name);
    if (target < 0) throw Error(fmt::format("the model has no mirror image of '{}'", model.poseName(kRootDofs + static_cast<int>(d))));
    const double sign = dof.axis.isApprox(Eigen::Vector3d::UnitX()) ? 1.0 : -1.0;
    mirrored[target] = sign * pose[kRootDofs + static_cast<int>(d)];
  }
  return mirrored;
}

Take generateTake(const BodyModel& model, std::span<const Phrase> phrases, double fps, Rng& rng,
                  std::optional<double> seconds) {
  if (phrases.empty()) throw Error("a take needs at least one phrase");
  if (!(fps > 0)) throw Error(fmt::format("frame rate {} is not positive", fps));
  if (seconds && !(*seconds > 0)) throw Error(fmt::format("take length {} s is not positive", *seconds));
  Take take;
  take.fps = fps;
  Timeline timeline;
  for (const Phrase& phrase : phrases) {
    Variation v = drawVariation(rng);
    const PlacedPhrase placed = placePhrase(model, phrase, v, timeline);
    if (seconds && placed.start >= *seconds) break;
    appendPhrase(timeline, placed);
    take.phrases.push_back({phrase.name, placed.start, v.tempo, v.amplitude, v.travel, v.mirrored});
  }
  const int frames = seconds ? std::max(1, static_cast<int>(std::lround(*seconds * fps)))
                             : static_cast<int>(std::floor(timeline.end() * fps + 1e-9)) + 1;
  take.poses = sampleFrames(model, timeline, fps, frames);
  return take;
}

Take makeTake(std::string_view name, const TakeOptions& options) {
  const BodyModel& model = BodyModel::builtin();
  Rng rng(options.seed);
  Take take;
  if (name == "training") {
    if (!(options.training_seconds > 0 && options.training_seconds <= 24 * 3600)) {
      throw Error(fmt::format("training duration {} s is not in (0, 24 h]", options.training_seconds));
    }
    const std::vector<Phrase> order = trainingOrder(options.training_seconds, rng);
    take = generateTake(model, order, options.fps, rng, options.training_seconds);
  } else if (name == kTestPhrase) {
    Rng fixed(kTestVariationSeed);
    take = generateTake(model, std::span(&builtinTestPhrase(), 1), options.fps, fixed);
  } else if (name.ends_with(".phrase")) {
    const Phrase phrase = loadPhrase(std::string(name), model);
    take = generateTake(model, std::span(&phrase, 1), options.fps, rng);
  } else {
    const auto& phrases = builtinPhrases();
    const auto found = std::find_if(phrases.begin(), phrases.end(), [&](const Phrase& p) { return p.name == name; });
    if (found == phrases.end()) throw Error(fmt::format("no take '{}' (there are: {}, or a .phrase file)", name, takeNames()));
    take = generateTake(model, std::span(&*found, 1), options.fps, rng);
  }
  take.name = std::string(name);
  return take;
}

std::vector<TakeInfo> listTakes(const TakeOptions& options) {
  std::vector<TakeInfo> takes;
  for (const Phrase& phrase : builtinPhrases()) takes.push_back({phrase.name, phrase.about, makeTake(phrase.name, options).seconds()});
  takes.push_back({"training",
                   fmt::format("all {} phrases in random rounds, each varied in tempo, amplitude, side and path",
                               builtinPhrases().size()),
                   makeTake("training", options).seconds()});
  takes.push_back({"test", builtinTestPhrase().about + " (not in training; fixed, whatever the seed)",
                   makeTake("test", options).seconds()});
  return takes;
}

}  // namespace pirouette::body
