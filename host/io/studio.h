#pragma once
// The synthetic studio (issue 5): a subject made of closed surfaces (assets/studio/
// subject.surfaces — tapered capsules, not the tracker's blobs) in a cluttered room, lit by a
// key light and ambient, ray cast on the CPU into calibrated cameras. The room (floor, walls,
// furniture, posters) is static, so each camera's background plate is rendered once; per
// frame only the pixels inside the subject's and its shadow's projected bounds are cast.
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <opencv2/core.hpp>

#include "body/body_model.h"
#include "vision/camera.h"

namespace pirouette::io {

struct Material {
  std::string name;
  Eigen::Vector3f albedo = Eigen::Vector3f::Ones();  // linear RGB, 0..1
};

// One part of the subject's surface, attached to a segment (see subject.surfaces).
struct SurfacePart {
  int segment = 0;
  int material = 0;
  double from = 0.0, to = 1.0;              // along the bone, fractions of its length
  double radius_from = 0.05, radius_to = 0.05;  // m, for the default model's proportions
  double depth_ratio = 1.0;
  Eigen::Vector3d shift = Eigen::Vector3d::Zero();  // segment frame, m
};

struct SubjectSurface {
  std::vector<Material> materials;
  std::vector<SurfacePart> parts;

  // Throws Error "file:line: what is wrong"; segment names are checked against `model`.
  static SubjectSurface parse(std::string_view text, const std::string& source_name, const body::BodyModel& model);
  static SubjectSurface builtin(const body::BodyModel& model);  // assets/studio/subject.surfaces
};

// A tapered capsule placed in the world for one pose, in the form the ray caster wants.
struct PlacedCapsule {
  Eigen::Vector3f a, b;          // axis end points (world)
  float radius_a = 0, radius_b = 0;
  Eigen::Matrix3f to_local;      // world → capsule frame (rows: axis, width, depth/ratio)
  Eigen::Vector3f lo, hi;        // world bounding box
  int material = 0;
};

struct RayHit {
  float t = 0;
  Eigen::Vector3f normal = Eigen::Vector3f::Zero();  // world, unit
};

// Nearest intersection with t > 1e-4 along origin + t·direction (direction need not be unit).
bool intersectCapsule(const PlacedCapsule& capsule, const Eigen::Vector3f& origin, const Eigen::Vector3f& direction,
                      RayHit& hit);

// Signed distance from p to the capsule's surface, negative inside (in the capsule's scaled
// frame: metres along its width, depth scaled by its ratio). For inside/outside questions.
float capsuleDistance(const PlacedCapsule& capsule, const Eigen::Vector3f& p);

struct Lighting {
  Eigen::Vector3f to_key = Eigen::Vector3f(0.35f, -0.45f, 0.82f).normalized();  // towards the key light
  float key = 0.72f;
  float ambient = 0.38f;
  float shade(const Eigen::Vector3f& normal) const { return ambient + key * std::max(0.0f, normal.dot(to_key)); }
};

// The factors (shading × texture) by which a room surface's albedo becomes its lit colour.
struct ShadeRange {
  float lo = 0.0f, hi = 1.0f;
};

// Whether the shadow-tolerant foreground test (vision/background.h, default options) can take
// a subject material of albedo `material`, lit anywhere from the ambient light alone to ambient
// + key, for a shadow or highlight of a room surface of albedo `surface` lit by a factor in
// `surface_shades`, under sensor noise `noise_sigma` (grey levels). The test measures how far the
// seen colour I lies off the line through the background's E, in noise σ: so a dark material is
// confused with surfaces much further from its hue than a bright one. A material whose darkest
// shade lies that close to grey is left out (false): the test tells it from any neutral surface
// by darkness alone, and no choice of room colour can change that (the studio's black shoes).
bool camouflages(const Eigen::Vector3f& material, const Eigen::Vector3f& surface, ShadeRange surface_shades,
                 const Lighting& light, float noise_sigma);

struct StudioOptions {
  std::uint64_t seed = 1;
  float noise_sigma = 2.0f;   // sensor noise, grey levels (0..255 scale) per channel
  float flicker = 0.0f;       // per-frame brightness gain drawn from 1 ± flicker
  int motion_blur_samples = 1;  // sub-frames averaged over half a frame's time
};

// The world: room, light, subject; and per camera the rays and background plate.
class Studio {
 public:
  // The room is sized to enclose every camera; its clutter is drawn from options.seed.
  Studio(body::BodyModel subject, SubjectSurface surface, std::vector<vision::Camera> cameras,
         const StudioOptions& options);

  const std::vector<vision::Camera>& cameras() const { return cameras_; }
  const body::BodyModel& subject() const { return subject_; }

  // The subject's surface for one pose, radii scaled to the subject's size.
  std::vector<PlacedCapsule> place(const Eigen::VectorXd& pose) const;

  // Camera `camera`'s image of frame `frame`: the average of the sub-frame poses given (one for
  // no motion blur), with shadows, flicker and noise. BGR, 8 bit. `mask` (optional) gets the
  // subject's silhouette at the middle sub-frame (255 = subject).
  cv::Mat renderFrame(int camera, int frame, const std::vector<Eigen::VectorXd>& subframe_poses,
                      cv::Mat* mask = nullptr) const;
  // An empty-scene frame (background plate with this frame's flicker and noise).
  cv::Mat renderBackground(int camera, int frame) const;

 private:
  struct View {
    std::vector<Eigen::Vector3f> rays;   // per pixel, world direction (unit)
    std::vector<Eigen::Vector3f> plate;  // per pixel, lit room colour (0..1)
    std::vector<float> depth;            // per pixel, distance to the room
    std::vector<std::uint8_t> floor;     // per pixel, 1 where the ray meets the floor
  };
  struct Box {
    Eigen::Vector3f lo, hi, colour;
  };

  void buildRoom();
  Eigen::Vector3f roomColour(const Eigen::Vector3f& origin, const Eigen::Vector3f& ray, float& depth, bool& floor) const;
  void renderSubject(int camera, const std::vector<PlacedCapsule>& capsules, std::vector<Eigen::Vector3f>& image,
                     cv::Mat& mask) const;
  cv::Mat finish(int camera, int frame, const std::vector<Eigen::Vector3f>& image) const;

  body::BodyModel subject_;
  SubjectSurface surface_;
  std::vector<vision::Camera> cameras_;
  StudioOptions options_;
  Lighting light_;
  double radius_scale_ = 1.0;
  Eigen::Vector2f room_lo_, room_hi_;
  float room_height_ = 3.2f;
  std::vector<Box> boxes_;
  std::vector<Box> posters_;  // flat boxes on the walls
  std::vector<Eigen::Vector3f> wall_colours_;
  Eigen::Vector3f skirting_colour_ = Eigen::Vector3f::Constant(0.25f);
  std::vector<View> views_;
};

}  // namespace pirouette::io
