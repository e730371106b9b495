#include "io/studio.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>

#include "body/kinematics.h"
#include "core/embedded_assets.h"
#include "core/error.h"
#include "core/random.h"
#include "core/text_lines.h"
#include "vision/background.h"

namespace pirouette::io {
namespace {

constexpr float kNoHit = std::numeric_limits<float>::infinity();

std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

std::uint64_t hashOf(std::uint64_t a, std::uint64_t b, std::uint64_t c = 0, std::uint64_t d = 0) {
  return splitmix64(splitmix64(splitmix64(splitmix64(a) ^ b) ^ c) ^ d);
}

// Smooth value noise in [0, 1] on a unit lattice: texture for floors and walls.
float valueNoise(float x, float y, std::uint64_t seed) {
  const float fx = std::floor(x), fy = std::floor(y);
  const auto ix = static_cast<std::int64_t>(fx), iy = static_cast<std::int64_t>(fy);
  auto corner = [&](std::int64_t dx, std::int64_t dy) {
    return static_cast<float>(hashOf(seed, static_cast<std::uint64_t>(ix + dx), static_cast<std::uint64_t>(iy + dy)) >> 40) /
           static_cast<float>(1 << 24);
  };
  const float u = x - fx, v = y - fy;
  const float su = u * u * (3 - 2 * u), sv = v * v * (3 - 2 * v);
  const float bottom = corner(0, 0) + su * (corner(1, 0) - corner(0, 0));
  const float top = corner(0, 1) + su * (corner(1, 1) - corner(0, 1));
  return bottom + sv * (top - bottom);
}

// Entry distance of a ray into an axis-aligned box (slab test) and the face normal there.
bool intersectBox(const Eigen::Vector3f& lo, const Eigen::Vector3f& hi, const Eigen::Vector3f& origin,
                  const Eigen::Vector3f& ray, float& t, Eigen::Vector3f& normal) {
  float near = 0.0f, far = kNoHit;
  int near_axis = -1;
  for (int axis = 0; axis < 3; ++axis) {
    if (std::abs(ray[axis]) < 1e-12f) {
      if (origin[axis] < lo[axis] || origin[axis] > hi[axis]) return false;
      continue;
    }
    float t0 = (lo[axis] - origin[axis]) / ray[axis], t1 = (hi[axis] - origin[axis]) / ray[axis];
    if (t0 > t1) std::swap(t0, t1);
    if (t0 > near) {
      near = t0;
      near_axis = axis;
    }
    far = std::min(far, t1);
    if (near > far) return false;
  }
  if (near_axis < 0) return false;  // the origin is inside the box
  t = near;
  normal = Eigen::Vector3f::Zero();
  normal[near_axis] = ray[near_axis] > 0 ? -1.0f : 1.0f;
  return true;
}

}  // namespace

SubjectSurface SubjectSurface::parse(std::string_view source, const std::string& source_name,
                                     const body::BodyModel& model) {
  const TextLines text(source, source_name);
  text.expectHeader("pirouette-surfaces", 1);
  SubjectSurface surface;
  for (std::size_t i = 1; i < text.lines().size(); ++i) {
    const TextLine& line = text.lines()[i];
    const std::string_view keyword = line.fields.front();
    if (keyword == "material") {
      text.expectFieldCount(line, 5);
      Material material{std::string(line.fields[1]), {}};
      for (int c = 0; c < 3; ++c) {
        const double value = text.number(line, 2 + c);
        if (!(value >= 0 && value <= 1)) text.fail(line, "albedo components are 0..1");
        material.albedo[c] = static_cast<float>(value);
      }
      surface.materials.push_back(material);
    } else if (keyword == "capsule") {
      text.expectFieldCount(line, 11);
      SurfacePart part;
      part.segment = model.findSegment(line.fields[1]);
      if (part.segment < 0) text.fail(line, fmt::format("no segment '{}' in the body model", line.fields[1]));
      const auto material = std::find_if(surface.materials.begin(), surface.materials.end(),
                                         [&](const Material& m) { return m.name == line.fields[2]; });
      if (material == surface.materials.end()) text.fail(line, fmt::format("material '{}' is not defined above", line.fields[2]));
      part.material = static_cast<int>(material - surface.materials.begin());
      part.from = text.number(line, 3);
      part.to = text.number(line, 4);
      part.radius_from = text.number(line, 5);
      part.radius_to = text.number(line, 6);
      part.depth_ratio = text.number(line, 7);
      part.shift = {text.number(line, 8), text.number(line, 9), text.number(line, 10)};
      if (!(std::abs(part.from) <= 5 && std::abs(part.to) <= 5 && part.from < part.to))
        text.fail(line, "FROM < TO, both within ±5 bone lengths");
      if (!(part.radius_from > 0 && part.radius_from <= 1 && part.radius_to > 0 && part.radius_to <= 1))
        text.fail(line, "radii are 0..1 m");
      if (!(part.depth_ratio >= 0.1 && part.depth_ratio <= 10)) text.fail(line, "DEPTH is 0.1..10");
      if (part.shift.cwiseAbs().maxCoeff() > 1) text.fail(line, "shifts are within ±1 m");
      surface.parts.push_back(part);
    } else {
      text.fail(line, fmt::format("unknown keyword '{}'", keyword));
    }
  }
  if (surface.parts.empty()) throw Error(fmt::format("{}: no capsules", source_name));
  return surface;
}

SubjectSurface SubjectSurface::builtin(const body::BodyModel& model) {
  return parse(embeddedAsset("studio/subject.surfaces"), "assets/studio/subject.surfaces", model);
}

bool intersectCapsule(const PlacedCapsule& capsule, const Eigen::Vector3f& origin, const Eigen::Vector3f& direction,
                      RayHit& hit) {
  constexpr float kEpsilon = 1e-4f;
  // In the capsule frame the cross-section is round, the axis is +x from 0 to `length`; the
  // ray parameter is rescaled so the closed form of a round cone (two spheres and their
  // tangent cone, after Quílez) applies with a unit direction.
  const Eigen::Vector3f o = capsule.to_local * (origin - capsule.a);
  const Eigen::Vector3f scaled = capsule.to_local * direction;
  const float scale = scaled.norm();
  if (scale < 1e-12f) return false;
  const Eigen::Vector3f d = scaled / scale;
  const float length = (capsule.to_local * (capsule.b - capsule.a)).x();
  const Eigen::Vector3f axis(length, 0, 0);
  const float ra = capsule.radius_a, rb = capsule.radius_b;
  const Eigen::Vector3f ob = o - axis;
  const float rr = ra - rb, m0 = length * length, m1 = length * o.x(), m2 = length * d.x(), m3 = d.dot(o);
  const float m5 = o.squaredNorm(), m6 = ob.dot(d), m7 = ob.squaredNorm();
  float best = kNoHit;
  Eigen::Vector3f normal;
  const float d2 = m0 - rr * rr;
  if (d2 > 0) {  // the cone between the spheres exists
    const float k2 = d2 - m2 * m2, k1 = d2 * m3 - m1 * m2 + m2 * rr * ra;
    const float k0 = d2 * m5 - m1 * m1 + m1 * rr * ra * 2.0f - m0 * ra * ra;
    const float h = k1 * k1 - k0 * k2;
    if (h >= 0 && std::abs(k2) > 1e-12f) {
      const float t = (-std::sqrt(h) - k1) / k2;
      const float y = m1 - ra * rr + t * m2;
      if (y > 0 && y < d2 && t > kEpsilon) {
        best = t;
        normal = d2 * (o + t * d) - axis * y;
      }
    }
  }
  if (best == kNoHit) {
    const float h1 = m3 * m3 - m5 + ra * ra, h2 = m6 * m6 - m7 + rb * rb;
    if (h1 > 0) {
      const float t = -m3 - std::sqrt(h1);
      if (t > kEpsilon) {
        best = t;
        normal = o + t * d;
      }
    }
    if (h2 > 0) {
      const float t = -m6 - std::sqrt(h2);
      if (t > kEpsilon && t < best) {
        best = t;
        normal = ob + t * d;
      }
    }
  }
  if (best == kNoHit) return false;
  hit.t = best / scale;
  hit.normal = (capsule.to_local.transpose() * normal).normalized();
  return true;
}

float capsuleDistance(const PlacedCapsule& capsule, const Eigen::Vector3f& point) {
  // The round cone's exact distance (after Quílez), in the frame where it is round.
  const Eigen::Vector3f p = capsule.to_local * (point - capsule.a);
  const Eigen::Vector3f ba = capsule.to_local * (capsule.b - capsule.a);
  const float r1 = capsule.radius_a, r2 = capsule.radius_b;
  const float l2 = ba.squaredNorm(), rr = r1 - r2, a2 = l2 - rr * rr, il2 = 1.0f / l2;
  // One sphere inside the other (no cone between them): the union is the larger sphere.
  if (!(a2 > 0.0f)) return std::min(p.norm() - r1, (p - ba).norm() - r2);
  const float y = p.dot(ba), z = y - l2;
  const float x2 = (p * l2 - ba * y).squaredNorm(), y2 = y * y * l2, z2 = z * z * l2;
  const float k = (rr > 0 ? 1.0f : (rr < 0 ? -1.0f : 0.0f)) * rr * rr * x2;
  if ((z > 0 ? 1.0f : -1.0f) * a2 * z2 > k) return std::sqrt(x2 + z2) * il2 - r2;
  if ((y > 0 ? 1.0f : -1.0f) * a2 * y2 < k) return std::sqrt(x2 + y2) * il2 - r1;
  return (std::sqrt(x2 * a2 * il2) + y * rr) * il2 - r1;
}

bool camouflages(const Eigen::Vector3f& material, const Eigen::Vector3f& surface, ShadeRange surface_shades,
                 const Lighting& light, float noise_sigma) {
  const vision::BackgroundOptions test;  // the foreground test's defaults
  const float darkest = static_cast<float>(test.darkest_shadow);
  // The test's noise-scaled threshold plus one σ: a pixel whose residual is that large is called
  // foreground ~84 % of the time (the noise along the residual is one σ), which the carve's
  // majority rule (half of a voxel's pixels) needs; at the bare threshold only half would be.
  const float sigma = std::max(noise_sigma, static_cast<float>(test.min_sigma));
  const float tolerance = (vision::chiQuantile(test.detection_rate) + 1.0f) * sigma;
  const float m = material.norm(), c = surface.norm();
  if (m < 1e-6f || c < 1e-6f) return false;
  auto residual = [&](float shade, float cos) {  // grey levels, the seen material off a line
    return 255.0f * shade * m * std::sqrt(std::max(0.0f, 1.0f - cos * cos));
  };
  const float dimmest = light.ambient, brightest = light.ambient + light.key;
  if (residual(dimmest, material.sum() / (m * std::sqrt(3.0f))) < tolerance) return false;  // told apart by darkness only
  const float cos = material.dot(surface) / (m * c);
  if (cos <= 0.0f) return false;  // α < 0: never background
  // α = s_m·|m|·cos / (s_c·|c|); the residual grows with the material's shade s_m, so the worst
  // case is the dimmest s_m for which some surface shade s_c puts α inside [darkest, 1/darkest].
  const float shade = std::max(dimmest, darkest * surface_shades.lo * c / (m * cos));
  if (shade > brightest || shade * m * cos > surface_shades.hi * c / darkest) return false;
  return residual(shade, cos) < tolerance;
}

Studio::Studio(body::BodyModel subject, SubjectSurface surface, std::vector<vision::Camera> cameras,
               const StudioOptions& options)
    : subject_(std::move(subject)), surface_(std::move(surface)), cameras_(std::move(cameras)), options_(options) {
  if (cameras_.empty()) throw Error("the studio needs at least one camera");
  const double default_size = body::BodyModel::builtin().size();
  radius_scale_ = default_size > 0 ? subject_.size() / default_size : 1.0;
  buildRoom();
  views_.resize(cameras_.size());
  for (std::size_t c = 0; c < cameras_.size(); ++c) {
    const vision::Camera& camera = cameras_[c];
    View& view = views_[c];
    const std::size_t pixels = static_cast<std::size_t>(camera.width) * camera.height;
    view.rays.resize(pixels);
    view.plate.resize(pixels);
    view.depth.resize(pixels);
    view.floor.resize(pixels);
    const Eigen::Vector3f origin = camera.centre().cast<float>();
    for (int y = 0; y < camera.height; ++y)
      for (int x = 0; x < camera.width; ++x) {
        const std::size_t i = static_cast<std::size_t>(y) * camera.width + x;
        view.rays[i] = camera.pixelRay({x, y}).cast<float>();  // OpenCV: integer = pixel centre
        bool floor = false;
        view.plate[i] = roomColour(origin, view.rays[i], view.depth[i], floor);
        view.floor[i] = floor;
      }
  }
}

void Studio::buildRoom() {
  Eigen::Vector2f lo = Eigen::Vector2f::Constant(kNoHit), hi = -lo;
  float top = 0;
  for (const vision::Camera& camera : cameras_) {
    const Eigen::Vector3f centre = camera.centre().cast<float>();
    // Where the camera looks: its optical axis at 1 m above the floor (the middle of what a
    // rig films), so the room encloses the subject even when every camera is on one side.
    const Eigen::Vector3f axis = camera.R.row(2).transpose().cast<float>();
    const float reach = std::abs(axis.z()) > 1e-3f ? std::clamp((1.0f - centre.z()) / axis.z(), 0.0f, 20.0f) : 20.0f;
    const Eigen::Vector3f target = centre + reach * axis;
    lo = lo.cwiseMin(centre.head<2>()).cwiseMin(target.head<2>());
    hi = hi.cwiseMax(centre.head<2>()).cwiseMax(target.head<2>());
    top = std::max(top, centre.z());
  }
  // Walls 1.5 m beyond the outermost cameras and targets, so furniture (≤ 0.8 m deep) never
  // stands between a camera and the capture area.
  room_lo_ = lo - Eigen::Vector2f::Constant(1.5f);
  room_hi_ = hi + Eigen::Vector2f::Constant(1.5f);
  room_height_ = std::max(3.2f, top + 0.8f);
  Rng rng(hashOf(options_.seed, 0x500d));
  // Clutter is drawn at random, but never in colours the foreground test could take the subject
  // for (camouflage would be a test condition of its own, not an accident of the seed). Room
  // surfaces are lit from the darkest shelf band in ambient light (0.4 × ambient, mottled down
  // 15 %) to a top face in full light (ambient + key, mottled up 15 %).
  const ShadeRange room_shades{0.4f * 0.85f * light_.ambient, 1.15f * (light_.ambient + light_.key)};
  auto colour = [&](float lo_value, float hi_value) {
    Eigen::Vector3f drawn;
    for (int attempt = 0; attempt < 100; ++attempt) {
      drawn = Eigen::Vector3f(static_cast<float>(rng.uniform(lo_value, hi_value)), static_cast<float>(rng.uniform(lo_value, hi_value)),
                              static_cast<float>(rng.uniform(lo_value, hi_value)));
      const bool like_the_subject = std::any_of(surface_.materials.begin(), surface_.materials.end(), [&](const Material& m) {
        return camouflages(m.albedo, drawn, room_shades, light_, options_.noise_sigma);
      });
      if (!like_the_subject) break;
    }
    return drawn;
  };
  for (int wall = 0; wall < 4; ++wall) {
    wall_colours_.push_back(colour(0.45f, 0.85f));
    const int axis = wall / 2;       // 0: walls at x = const, 1: at y = const
    const bool high_side = wall % 2;
    const int along = 1 - axis;
    const float wall_at = high_side ? room_hi_[axis] : room_lo_[axis];
    const float inward = high_side ? -1.0f : 1.0f;
    const float start = room_lo_[along], end = room_hi_[along];
    // Furniture against the wall: cupboards, shelves, boxes.
    for (float cursor = start + static_cast<float>(rng.uniform(0.1, 0.8)); cursor < end - 0.5f;) {
      const float width = static_cast<float>(rng.uniform(0.4, 1.4)), depth = static_cast<float>(rng.uniform(0.3, 0.8));
      const float height = static_cast<float>(rng.uniform(0.4, 2.1));
      Box box;
      box.lo[along] = cursor;
      box.hi[along] = std::min(cursor + width, end);
      box.lo[axis] = std::min(wall_at, wall_at + inward * depth);
      box.hi[axis] = std::max(wall_at, wall_at + inward * depth);
      box.lo.z() = 0;
      box.hi.z() = height;
      box.colour = colour(0.2f, 0.9f);
      boxes_.push_back(box);
      cursor += width + static_cast<float>(rng.uniform(0.0, 1.2));
    }
    // Posters and pictures, above the furniture.
    for (int poster = 0; poster < 5; ++poster) {
      const float width = static_cast<float>(rng.uniform(0.3, 1.2)), height = static_cast<float>(rng.uniform(0.3, 1.0));
      const float centre = static_cast<float>(rng.uniform(start + 0.5, end - 0.5));
      const float z = static_cast<float>(rng.uniform(2.2, std::max(2.3, room_height_ - 0.6)));
      Box box;
      box.lo[along] = centre - 0.5f * width;
      box.hi[along] = centre + 0.5f * width;
      box.lo[axis] = std::min(wall_at, wall_at + inward * 0.02f);
      box.hi[axis] = std::max(wall_at, wall_at + inward * 0.02f);
      box.lo.z() = z - 0.5f * height;
      box.hi.z() = z + 0.5f * height;
      box.colour = colour(0.05f, 1.0f);
      posters_.push_back(box);
    }
  }
  // The skirting board is drawn like the clutter: it can stand behind the head in a camera that
  // looks down across the room.
  skirting_colour_ = colour(0.1f, 0.45f);
}

Eigen::Vector3f Studio::roomColour(const Eigen::Vector3f& origin, const Eigen::Vector3f& ray, float& depth,
                                   bool& floor) const {
  // The room's inside: the ray leaves through a wall, the floor or the ceiling.
  float t_exit = kNoHit;
  int exit_axis = 0;
  for (int axis = 0; axis < 3; ++axis) {
    if (std::abs(ray[axis]) < 1e-12f) continue;
    const float lo = axis < 2 ? room_lo_[axis] : 0.0f, hi = axis < 2 ? room_hi_[axis] : room_height_;
    const float t = ((ray[axis] > 0 ? hi : lo) - origin[axis]) / ray[axis];
    if (t < t_exit) {
      t_exit = t;
      exit_axis = axis;
    }
  }
  float t_object = kNoHit;
  Eigen::Vector3f object_normal = Eigen::Vector3f::UnitZ(), object_colour = Eigen::Vector3f::Zero();
  bool poster = false;
  for (const auto* list : {&boxes_, &posters_})
    for (const Box& box : *list) {
      float t;
      Eigen::Vector3f normal;
      if (intersectBox(box.lo, box.hi, origin, ray, t, normal) && t < t_object) {
        t_object = t;
        object_normal = normal;
        object_colour = box.colour;
        poster = list == &posters_;
      }
    }
  floor = false;
  Eigen::Vector3f albedo, normal;
  if (t_object < t_exit) {
    depth = t_object;
    const Eigen::Vector3f p = origin + t_object * ray;
    normal = object_normal;
    // Shelves: darker bands every 35 cm on furniture; posters get a light frame.
    const float band = std::fmod(p.z(), 0.35f);
    albedo = poster ? object_colour : (band < 0.025f ? 0.4f * object_colour : object_colour);
    albedo *= 0.9f + 0.2f * valueNoise(4 * (p.x() + p.y()), 4 * p.z(), options_.seed ^ 0xb0);
  } else {
    depth = t_exit;
    const Eigen::Vector3f p = origin + t_exit * ray;
    normal = Eigen::Vector3f::Zero();
    normal[exit_axis] = ray[exit_axis] > 0 ? -1.0f : 1.0f;
    if (exit_axis == 2 && ray.z() < 0) {  // floor: 60 cm grey-green tiles (not skin-like), grout, mottling
      floor = true;
      const float u = p.x() / 0.6f, v = p.y() / 0.6f;
      const bool grout = std::abs(u - std::round(u)) < 0.02f || std::abs(v - std::round(v)) < 0.02f;
      const bool dark_tile = (static_cast<int>(std::floor(u)) + static_cast<int>(std::floor(v))) & 1;
      albedo = grout ? Eigen::Vector3f(0.3f, 0.3f, 0.3f)
                     : (dark_tile ? Eigen::Vector3f(0.40f, 0.46f, 0.44f) : Eigen::Vector3f(0.52f, 0.58f, 0.55f));
      albedo *= 0.88f + 0.24f * valueNoise(3 * p.x(), 3 * p.y(), options_.seed ^ 0xf1);
    } else if (exit_axis == 2) {
      albedo = Eigen::Vector3f(0.85f, 0.85f, 0.82f);
    } else {
      const int wall = exit_axis * 2 + (ray[exit_axis] > 0 ? 1 : 0);
      const float along = p[1 - exit_axis];
      albedo = p.z() < 0.12f ? skirting_colour_ : wall_colours_[wall];
      albedo *= 0.85f + 0.3f * valueNoise(2 * along, 2 * p.z(), options_.seed ^ static_cast<std::uint64_t>(wall));
    }
  }
  return albedo.cwiseMin(1.0f) * light_.shade(normal);
}

std::vector<PlacedCapsule> Studio::place(const Eigen::VectorXd& pose) const {
  const std::vector<body::SegmentFrame> frames = body::forwardKinematics(subject_, pose);
  std::vector<PlacedCapsule> placed;
  placed.reserve(surface_.parts.size());
  for (const SurfacePart& part : surface_.parts) {
    const body::SegmentFrame& frame = frames[part.segment];
    const Eigen::Vector3d bone = subject_.segments()[part.segment].bone;
    const Eigen::Vector3d axis = bone.normalized();
    Eigen::Vector3d depth = std::abs(axis.y()) > 0.7 ? Eigen::Vector3d::UnitZ() : Eigen::Vector3d::UnitY();
    depth = (depth - depth.dot(axis) * axis).normalized();
    const Eigen::Vector3d width = depth.cross(axis);
    PlacedCapsule capsule;
    capsule.a = (frame.joint + frame.rotation * (part.from * bone + part.shift)).cast<float>();
    capsule.b = (frame.joint + frame.rotation * (part.to * bone + part.shift)).cast<float>();
    capsule.radius_a = static_cast<float>(part.radius_from * radius_scale_);
    capsule.radius_b = static_cast<float>(part.radius_to * radius_scale_);
    Eigen::Matrix3d local;
    local.row(0) = (frame.rotation * axis).transpose();
    local.row(1) = (frame.rotation * width).transpose();
    local.row(2) = (frame.rotation * depth).transpose() / part.depth_ratio;
    capsule.to_local = local.cast<float>();
    const float reach = std::max(capsule.radius_a, capsule.radius_b) * static_cast<float>(std::max(1.0, part.depth_ratio));
    capsule.lo = capsule.a.cwiseMin(capsule.b) - Eigen::Vector3f::Constant(reach);
    capsule.hi = capsule.a.cwiseMax(capsule.b) + Eigen::Vector3f::Constant(reach);
    capsule.material = part.material;
    placed.push_back(capsule);
  }
  return placed;
}

namespace {

struct PixelRect {
  int x0 = 0, y0 = 0, x1 = -1, y1 = -1;  // inclusive; empty when x1 < x0
  bool contains(int x, int y) const { return x >= x0 && x <= x1 && y >= y0 && y <= y1; }
  void add(const PixelRect& other) {
    if (other.x1 < other.x0) return;
    if (x1 < x0) {
      *this = other;
      return;
    }
    x0 = std::min(x0, other.x0), y0 = std::min(y0, other.y0), x1 = std::max(x1, other.x1), y1 = std::max(y1, other.y1);
  }
};

// The image rectangle covering a world box's projection (whole image if it reaches behind).
PixelRect projectBox(const vision::Camera& camera, const Eigen::Vector3f& lo, const Eigen::Vector3f& hi) {
  constexpr int kMargin = 2;  // pixels: distortion bends the box's edges between corners
  double x0 = kNoHit, y0 = kNoHit, x1 = -kNoHit, y1 = -kNoHit;
  for (int corner = 0; corner < 8; ++corner) {
    const Eigen::Vector3d point((corner & 1) ? hi.x() : lo.x(), (corner & 2) ? hi.y() : lo.y(), (corner & 4) ? hi.z() : lo.z());
    const auto pixel = camera.project(point);
    if (!pixel) return {0, 0, camera.width - 1, camera.height - 1};
    x0 = std::min(x0, pixel->x()), y0 = std::min(y0, pixel->y()), x1 = std::max(x1, pixel->x()), y1 = std::max(y1, pixel->y());
  }
  PixelRect rect{static_cast<int>(std::floor(x0)) - kMargin, static_cast<int>(std::floor(y0)) - kMargin,
                 static_cast<int>(std::ceil(x1)) + kMargin, static_cast<int>(std::ceil(y1)) + kMargin};
  rect.x0 = std::max(rect.x0, 0), rect.y0 = std::max(rect.y0, 0);
  rect.x1 = std::min(rect.x1, camera.width - 1), rect.y1 = std::min(rect.y1, camera.height - 1);
  return rect;
}

}  // namespace

void Studio::renderSubject(int camera_index, const std::vector<PlacedCapsule>& capsules,
                           std::vector<Eigen::Vector3f>& image, cv::Mat& mask) const {
  const vision::Camera& camera = cameras_[camera_index];
  const View& view = views_[camera_index];
  const Eigen::Vector3f origin = camera.centre().cast<float>();
  std::vector<PixelRect> body_rects, shadow_rects;
  PixelRect body, shadow;
  const Eigen::Vector3f to_light = light_.to_key;
  for (const PlacedCapsule& capsule : capsules) {
    body_rects.push_back(projectBox(camera, capsule.lo, capsule.hi));
    body.add(body_rects.back());
    // The capsule's shadow on the floor lies within its box's corners slid along the light.
    Eigen::Vector3f lo = Eigen::Vector3f::Constant(kNoHit), hi = -lo;
    for (int corner = 0; corner < 8; ++corner) {
      const Eigen::Vector3f point((corner & 1) ? capsule.hi.x() : capsule.lo.x(), (corner & 2) ? capsule.hi.y() : capsule.lo.y(),
                                  (corner & 4) ? capsule.hi.z() : capsule.lo.z());
      const Eigen::Vector3f on_floor = point - to_light * (std::max(point.z(), 0.0f) / to_light.z());
      lo = lo.cwiseMin(on_floor), hi = hi.cwiseMax(on_floor);
    }
    lo.z() = hi.z() = 0;
    shadow_rects.push_back(projectBox(camera, lo, hi));
    shadow.add(shadow_rects.back());
  }
  const std::size_t count = capsules.size();
  for (int y = body.y0; y <= body.y1; ++y)
    for (int x = body.x0; x <= body.x1; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * camera.width + x;
      RayHit nearest{view.depth[i], {}};
      int material = -1;
      for (std::size_t c = 0; c < count; ++c) {
        RayHit hit;
        if (body_rects[c].contains(x, y) && intersectCapsule(capsules[c], origin, view.rays[i], hit) && hit.t < nearest.t) {
          nearest = hit;
          material = capsules[c].material;
        }
      }
      if (material < 0) continue;
      image[i] = surface_.materials[material].albedo * light_.shade(nearest.normal);
      mask.at<std::uint8_t>(y, x) = 255;
    }
  const float shadowed = light_.ambient / light_.shade(Eigen::Vector3f::UnitZ());
  for (int y = shadow.y0; y <= shadow.y1; ++y)
    for (int x = shadow.x0; x <= shadow.x1; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * camera.width + x;
      if (!view.floor[i] || mask.at<std::uint8_t>(y, x)) continue;  // the subject covers it
      const Eigen::Vector3f floor_point = origin + view.depth[i] * view.rays[i];
      for (std::size_t c = 0; c < count; ++c) {
        RayHit hit;
        if (shadow_rects[c].contains(x, y) && intersectCapsule(capsules[c], floor_point, to_light, hit)) {
          image[i] *= shadowed;
          break;
        }
      }
    }
}

cv::Mat Studio::finish(int camera_index, int frame, const std::vector<Eigen::Vector3f>& image) const {
  const vision::Camera& camera = cameras_[camera_index];
  // Flicker is the lights' (the same in every camera); noise is each sensor's own.
  const auto draw = hashOf(options_.seed, 0xf11c, static_cast<std::uint64_t>(frame));
  const float gain = 1.0f + options_.flicker * (2.0f * static_cast<float>(draw >> 40) / static_cast<float>(1 << 24) - 1.0f);
  // Irwin–Hall: the sum of four uniform bytes is close to Gaussian and costs one hash for two
  // channels (mean 510, standard deviation 147.8).
  const float noise_scale = options_.noise_sigma / 147.8f;
  cv::Mat out(camera.height, camera.width, CV_8UC3);
  for (int y = 0; y < camera.height; ++y) {
    auto* row = out.ptr<std::uint8_t>(y);
    for (int x = 0; x < camera.width; ++x) {
      const std::size_t i = static_cast<std::size_t>(y) * camera.width + x;
      float noise[3] = {0, 0, 0};
      if (options_.noise_sigma > 0) {
        const std::uint64_t a = hashOf(options_.seed, static_cast<std::uint64_t>(frame), static_cast<std::uint64_t>(camera_index), i);
        const std::uint64_t b = splitmix64(a);
        auto sum4 = [](std::uint64_t bits) {
          return static_cast<float>((bits & 255) + ((bits >> 8) & 255) + ((bits >> 16) & 255) + ((bits >> 24) & 255)) - 510.0f;
        };
        noise[0] = sum4(a) * noise_scale, noise[1] = sum4(a >> 32) * noise_scale, noise[2] = sum4(b) * noise_scale;
      }
      for (int c = 0; c < 3; ++c) {  // RGB → BGR
        const float value = image[i][2 - c] * gain * 255.0f + noise[c];
        row[3 * x + c] = static_cast<std::uint8_t>(std::clamp(std::lround(value), 0L, 255L));
      }
    }
  }
  return out;
}

cv::Mat Studio::renderFrame(int camera_index, int frame, const std::vector<Eigen::VectorXd>& subframe_poses,
                            cv::Mat* mask) const {
  const vision::Camera& camera = cameras_[camera_index];
  if (subframe_poses.empty()) throw Error("renderFrame: no poses");
  const View& view = views_[camera_index];
  cv::Mat silhouette = cv::Mat::zeros(camera.height, camera.width, CV_8UC1);
  auto subframe = [&](const Eigen::VectorXd& pose) {
    std::vector<Eigen::Vector3f> image = view.plate;
    silhouette.setTo(0);
    renderSubject(camera_index, place(pose), image, silhouette);
    return image;
  };
  if (subframe_poses.size() == 1) {  // no motion blur: nothing to average
    const std::vector<Eigen::Vector3f> image = subframe(subframe_poses.front());
    if (mask) *mask = silhouette;
    return finish(camera_index, frame, image);
  }
  const std::size_t middle = subframe_poses.size() / 2;
  std::vector<Eigen::Vector3f> sum(view.plate.size(), Eigen::Vector3f::Zero());
  for (std::size_t s = 0; s < subframe_poses.size(); ++s) {
    const std::vector<Eigen::Vector3f> image = subframe(subframe_poses[s]);
    if (s == middle && mask) *mask = silhouette.clone();
    for (std::size_t i = 0; i < sum.size(); ++i) sum[i] += image[i];
  }
  for (Eigen::Vector3f& value : sum) value /= static_cast<float>(subframe_poses.size());
  return finish(camera_index, frame, sum);
}

cv::Mat Studio::renderBackground(int camera_index, int frame) const {
  return finish(camera_index, frame, views_[camera_index].plate);
}

}  // namespace pirouette::io
