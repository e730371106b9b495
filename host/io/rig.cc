#include "io/rig.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <numbers>

#include <fmt/format.h>

#include "core/embedded_assets.h"
#include "core/error.h"
#include "core/text_lines.h"

namespace pirouette::io {
namespace {

constexpr double kDegree = std::numbers::pi / 180.0;
constexpr int kMaxImageSide = 8192;

int imageSide(const TextLines& text, const TextLine& line, std::size_t field) {
  const double value = text.number(line, field);
  if (value != std::floor(value) || value < 16 || value > kMaxImageSide)
    text.fail(line, fmt::format("image sides are whole numbers of pixels in 16..{}", kMaxImageSide));
  return static_cast<int>(value);
}

}  // namespace

Rig Rig::parse(std::string_view source, const std::string& source_name) {
  const TextLines text(source, source_name);
  text.expectHeader("pirouette-rig", 1);
  Rig rig;
  rig.name = std::filesystem::path(source_name).stem().string();
  for (std::size_t i = 1; i < text.lines().size(); ++i) {
    const TextLine& line = text.lines()[i];
    const std::string_view keyword = line.fields.front();
    if (keyword == "size") {
      text.expectFieldCount(line, 3);
      rig.width = imageSide(text, line, 1);
      rig.height = imageSide(text, line, 2);
    } else if (keyword == "fov") {
      text.expectFieldCount(line, 2);
      const double degrees = text.number(line, 1);
      if (!(degrees >= 10 && degrees <= 150)) text.fail(line, "the field of view is 10..150 degrees");
      rig.horizontal_fov = degrees * kDegree;
    } else if (keyword == "distortion") {
      text.expectFieldCount(line, 3);
      rig.k1 = text.number(line, 1);
      rig.k2 = text.number(line, 2);
      if (std::abs(rig.k1) > 0.5 || std::abs(rig.k2) > 0.5) text.fail(line, "|k1| and |k2| are at most 0.5");
    } else if (keyword == "area") {
      text.expectFieldCount(line, 3);
      rig.min_area = {text.number(line, 1), text.number(line, 2)};
      if (!(rig.min_area.minCoeff() > 0 && rig.min_area.maxCoeff() <= 50)) text.fail(line, "the area is 0..50 m a side");
    } else if (keyword == "camera") {
      text.expectFieldCount(line, 4);
      const double height = text.number(line, 3);
      if (!(height > 0.1 && height < 20)) text.fail(line, "camera heights are 0.1..20 m");
      for (const RigCamera& other : rig.cameras)
        if (other.name == line.fields[1]) text.fail(line, fmt::format("camera '{}' is defined twice", other.name));
      rig.cameras.push_back({std::string(line.fields[1]), text.number(line, 2) * kDegree, height});
    } else {
      text.fail(line, fmt::format("unknown keyword '{}'", keyword));
    }
  }
  if (rig.cameras.empty()) throw Error(fmt::format("{}: the rig has no cameras", source_name));
  return rig;
}

std::vector<std::string> Rig::builtinNames() { return {"paper4", "ring8"}; }

Rig Rig::load(const std::string& name_or_path) {
  const auto names = builtinNames();
  if (std::find(names.begin(), names.end(), name_or_path) != names.end()) {
    const std::string asset = fmt::format("rigs/{}.rig", name_or_path);
    return parse(embeddedAsset(asset), "assets/" + asset);
  }
  if (!std::filesystem::exists(name_or_path))
    throw Error(fmt::format("no rig '{}': not a built-in ({}) and no such file", name_or_path, fmt::join(names, ", ")));
  return parse(readTextFile(name_or_path), name_or_path);
}

namespace {

bool seesWholeVolume(const vision::Camera& camera, const CaptureVolume& volume) {
  constexpr double kMargin = 0.04;
  for (int corner = 0; corner < 8; ++corner) {
    const Eigen::Vector3d point((corner & 1) ? volume.max.x() : volume.min.x(),
                                (corner & 2) ? volume.max.y() : volume.min.y(),
                                (corner & 4) ? volume.max.z() : volume.min.z());
    const auto pixel = camera.project(point);
    if (!pixel) return false;
    if (pixel->x() < kMargin * camera.width || pixel->x() > (1 - kMargin) * camera.width ||
        pixel->y() < kMargin * camera.height || pixel->y() > (1 - kMargin) * camera.height)
      return false;
  }
  return true;
}

}  // namespace

std::vector<vision::Camera> fitRig(const Rig& rig, const CaptureVolume& given, int count) {
  if (count < 1 || count > static_cast<int>(rig.cameras.size()))
    throw Error(fmt::format("rig {} has {} cameras; asked for {}", rig.name, rig.cameras.size(), count));
  CaptureVolume volume = given;
  const Eigen::Vector2d centre = 0.5 * (volume.min + volume.max).head<2>();
  for (int axis = 0; axis < 2; ++axis) {
    const double half = std::max(0.5 * (volume.max[axis] - volume.min[axis]), 0.5 * rig.min_area[axis]);
    volume.min[axis] = centre[axis] - half;
    volume.max[axis] = centre[axis] + half;
  }
  // Aim at the volume's middle height so the floor and the top get the same margin.
  const Eigen::Vector3d target(centre.x(), centre.y(), 0.5 * (volume.min.z() + volume.max.z()));
  std::vector<vision::Camera> cameras;
  for (int i = 0; i < count; ++i) {
    const RigCamera& placement = rig.cameras[i];
    const Eigen::Vector2d direction(std::cos(placement.azimuth), std::sin(placement.azimuth));
    auto placed = [&](double distance) {
      const Eigen::Vector2d xy = centre + distance * direction;
      vision::Camera camera = vision::lookAtCamera(placement.name, {xy.x(), xy.y(), placement.height}, target,
                                                   rig.width, rig.height, rig.horizontal_fov);
      camera.distortion = {rig.k1, rig.k2, 0.0, 0.0, 0.0};
      return camera;
    };
    // Bisection on the distance: near enough to be inside the volume fails, far enough works.
    double near = 0.0, far = 200.0;
    if (!seesWholeVolume(placed(far), volume)) throw Error(fmt::format("rig {}: camera {} cannot see the whole capture volume", rig.name, placement.name));
    for (int step = 0; step < 40; ++step) {
      const double middle = 0.5 * (near + far);
      (seesWholeVolume(placed(middle), volume) ? far : near) = middle;
    }
    cameras.push_back(placed(far));
  }
  return cameras;
}

}  // namespace pirouette::io
