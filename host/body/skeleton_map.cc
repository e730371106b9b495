#include "body/skeleton_map.h"

#include <cmath>
#include <limits>

#include <fmt/format.h>

#include "core/embedded_assets.h"
#include "core/error.h"
#include "core/text_lines.h"

namespace pirouette::body {
namespace {

struct Unit {
  const char* name;
  double metres;
};
constexpr Unit kUnits[] = {{"m", 1.0}, {"cm", 0.01}, {"mm", 0.001}, {"inch", 0.0254}, {"ft", 0.3048},
                           {"cmu", 0.0254 / 0.45}};
constexpr double kTypicalRestHeight = 1.6;  // m

Eigen::Vector3d signedAxis(const TextLines& file, const TextLine& line, std::string_view name) {
  const bool negative = name.starts_with('-');
  const std::string_view axis = negative || name.starts_with('+') ? name.substr(1) : name;
  Eigen::Vector3d v = Eigen::Vector3d::Zero();
  if (axis == "x") v.x() = 1;
  else if (axis == "y") v.y() = 1;
  else if (axis == "z") v.z() = 1;
  else file.fail(line, fmt::format("axis must be [+-]x, y or z, found '{}'", name));
  return negative ? -v : v;
}

}  // namespace

SkeletonMap SkeletonMap::parse(std::string_view text, const std::string& source_name) {
  const TextLines file(text, source_name);
  file.expectHeader("pirouette-skeleton", 1);
  SkeletonMap map;
  bool has_axes = false;
  for (std::size_t i = 1; i < file.lines().size(); ++i) {
    const TextLine& line = file.lines()[i];
    const std::string_view kind = line.fields[0];
    if (kind == "name") {
      file.expectFieldCount(line, 2);
      map.name = std::string(line.fields[1]);
    } else if (kind == "detect") {
      if (line.fields.size() < 2) file.fail(line, "'detect' needs at least one joint name");
      for (std::size_t f = 1; f < line.fields.size(); ++f) map.detect.emplace_back(line.fields[f]);
    } else if (kind == "axes") {
      file.expectFieldCount(line, 4);
      for (int row = 0; row < 3; ++row) map.axes.row(row) = signedAxis(file, line, line.fields[row + 1]).transpose();
      if (std::abs(map.axes.determinant() - 1.0) > 1e-9) file.fail(line, "axes must form a rotation (right-handed)");
      has_axes = true;
    } else if (kind == "point") {
      if (line.fields.size() != 3 && !(line.fields.size() == 4 && line.fields[3] == "end")) {
        file.fail(line, "expected 'point MODEL_POINT BVH_JOINT [end]'");
      }
      map.points.push_back({std::string(line.fields[1]), std::string(line.fields[2]), line.fields.size() == 4});
    } else {
      file.fail(line, fmt::format("unknown entry '{}' (expected name, detect, axes or point)", kind));
    }
  }
  if (map.name.empty()) throw fileError(source_name, 1, "no 'name' line");
  if (!has_axes) throw fileError(source_name, 1, "no 'axes' line");
  if (map.points.empty()) throw fileError(source_name, 1, "no 'point' lines");
  return map;
}

SkeletonMap SkeletonMap::load(const std::filesystem::path& path) {
  return parse(readTextFile(path), path.string());
}

const std::vector<SkeletonMap>& SkeletonMap::builtins() {
  static const std::vector<SkeletonMap> maps = [] {
    std::vector<SkeletonMap> all;
    for (const char* file :
         {"skeletons/cmu-daz.skeleton", "skeletons/cmu-motionbuilder.skeleton", "skeletons/pirouette.skeleton"}) {
      all.push_back(parse(embeddedAsset(file), std::string("assets/") + file));
    }
    return all;
  }();
  return maps;
}

const SkeletonMap& SkeletonMap::detectFor(const BvhMotion& motion) {
  std::string tried;
  for (const SkeletonMap& map : builtins()) {
    bool all = true;
    for (const std::string& joint : map.detect) all = all && motion.findJoint(joint) >= 0;
    if (all) return map;
    tried += (tried.empty() ? "" : ", ") + map.name;
  }
  throw Error(fmt::format("the skeleton matches no known convention (tried {}); pass a skeleton map", tried));
}

const SkeletonMap& SkeletonMap::named(std::string_view name) {
  for (const SkeletonMap& map : builtins()) {
    if (map.name == name) return map;
  }
  throw Error(fmt::format("no built-in skeleton convention named '{}'", name));
}

double parseUnits(std::string_view text) {
  for (const Unit& unit : kUnits) {
    if (text == unit.name) return unit.metres;
  }
  double value = 0.0;
  try {
    std::size_t used = 0;
    value = std::stod(std::string(text), &used);
    if (used != text.size()) value = 0.0;
  } catch (const std::exception&) {
  }
  if (!(value > 0) || !std::isfinite(value)) {
    throw Error(fmt::format("unknown units '{}' (m, cm, mm, inch, ft, cmu, or metres per unit)", text));
  }
  return value;
}

std::string unitName(double metres_per_unit) {
  for (const Unit& unit : kUnits) {
    if (std::abs(unit.metres - metres_per_unit) < 1e-12) return unit.name;
  }
  return fmt::format("{:g} m", metres_per_unit);
}

double detectUnits(const BvhMotion& motion, const SkeletonMap& map) {
  const auto rest = bvhRestTransforms(motion);
  double low = std::numeric_limits<double>::infinity(), high = -low;
  for (std::size_t j = 0; j < rest.size(); ++j) {
    std::vector<Eigen::Vector3d> points = {rest[j].translation()};
    if (motion.joints[j].end_site) points.push_back(rest[j] * *motion.joints[j].end_site);
    for (const auto& p : points) {
      const double up = (map.axes * p).z();
      low = std::min(low, up);
      high = std::max(high, up);
    }
  }
  const double height = high - low;
  if (!(height > 0)) throw Error("the rest skeleton has no height; give the units");
  const Unit* best = &kUnits[0];
  for (const Unit& unit : kUnits) {
    if (std::abs(std::log(height * unit.metres / kTypicalRestHeight)) <
        std::abs(std::log(height * best->metres / kTypicalRestHeight))) {
      best = &unit;
    }
  }
  return best->metres;
}

}  // namespace pirouette::body
