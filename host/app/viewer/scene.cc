#include "app/viewer/scene.h"

#include <algorithm>
#include <cmath>
#include <numeric>

#include <fmt/format.h>
#include <opencv2/imgproc.hpp>

#include "core/error.h"
#include "vision/draw.h"

namespace pirouette::viewer {
namespace {

const cv::Scalar kPaneColour(38, 38, 38);
const cv::Scalar kGridColour(80, 80, 80);
const cv::Scalar kTextColour(230, 230, 230);
const cv::Scalar kFrustumColour(230, 190, 90);
const cv::Scalar kMaxErrorColour(0, 140, 255);
const cv::Scalar kMeanErrorColour(255, 180, 80);
const cv::Scalar kLostColour(60, 60, 220);
constexpr double kFov = 50 * M_PI / 180;
constexpr double kNear = 0.05;  // m: the 3-D view's near plane

void text(cv::Mat& image, const std::string& line, cv::Point at, double scale = 0.45, const cv::Scalar& colour = kTextColour) {
  cv::putText(image, line, at, cv::FONT_HERSHEY_SIMPLEX, scale, cv::Scalar(0, 0, 0), 3, cv::LINE_AA);
  cv::putText(image, line, at, cv::FONT_HERSHEY_SIMPLEX, scale, colour, 1, cv::LINE_AA);
}

// The 3-D pane's projection: pinhole, no distortion, lines clipped at the near plane.
struct Projector {
  const vision::Camera& camera;
  cv::Point offset;  // the pane's corner in the picture

  std::optional<cv::Point2d> point(const Eigen::Vector3d& world) const {
    const Eigen::Vector3d c = camera.toCamera(world);
    if (c.z() < kNear) return std::nullopt;
    return pixel(c);
  }
  cv::Point2d pixel(const Eigen::Vector3d& c) const {
    const Eigen::Vector3d p = camera.K * (c / c.z());
    return {p.x() + offset.x, p.y() + offset.y};
  }
  void line(cv::Mat& image, const Eigen::Vector3d& a, const Eigen::Vector3d& b, const cv::Scalar& colour, int thickness = 1,
            int type = cv::LINE_AA) const {
    Eigen::Vector3d ca = camera.toCamera(a), cb = camera.toCamera(b);
    if (ca.z() < kNear && cb.z() < kNear) return;
    if (ca.z() < kNear) ca += (cb - ca) * ((kNear - ca.z()) / (cb.z() - ca.z()));
    if (cb.z() < kNear) cb += (ca - cb) * ((kNear - cb.z()) / (ca.z() - cb.z()));
    const cv::Point2d pa = pixel(ca), pb = pixel(cb);
    constexpr double kFar = 1e5;  // px: cv::line takes ints
    if (std::abs(pa.x) > kFar || std::abs(pa.y) > kFar || std::abs(pb.x) > kFar || std::abs(pb.y) > kFar) return;
    cv::line(image, pa, pb, colour, thickness, type);
  }
};

void drawSkeleton3d(cv::Mat& image, const Projector& view, const std::vector<Eigen::Vector3d>& joints,
                    const std::vector<std::pair<int, int>>& bones, const cv::Scalar& colour) {
  for (const auto& [a, b] : bones)
    if (a < int(joints.size()) && b < int(joints.size())) view.line(image, joints[a], joints[b], colour, 2, cv::LINE_8);
  for (const Eigen::Vector3d& joint : joints)
    if (const auto p = view.point(joint)) cv::circle(image, *p, 3, colour, cv::FILLED, cv::LINE_8);
}

void drawView3d(cv::Mat& picture, const SceneInfo& info, const FrameData& frame, const Orbit& orbit, const cv::Rect& pane) {
  cv::Mat image = picture(pane);
  image.setTo(kPaneColour);
  const vision::Camera camera = orbitCamera(orbit, pane);
  const Projector view{camera, {0, 0}};
  // The floor: a 0.5 m grid over the capture volume.
  const Eigen::Vector3d& lo = info.volume.min;
  const Eigen::Vector3d& hi = info.volume.max;
  const double x0 = std::floor(lo.x() * 2) / 2, x1 = std::ceil(hi.x() * 2) / 2;
  const double y0 = std::floor(lo.y() * 2) / 2, y1 = std::ceil(hi.y() * 2) / 2;
  for (double x = x0; x <= x1 + 1e-9; x += 0.5) view.line(image, {x, y0, 0}, {x, y1, 0}, kGridColour);
  for (double y = y0; y <= y1 + 1e-9; y += 0.5) view.line(image, {x0, y, 0}, {x1, y, 0}, kGridColour);
  view.line(image, {0, 0, 0}, {0.5, 0, 0}, cv::Scalar(60, 60, 230), 2);  // the world axes: X red,
  view.line(image, {0, 0, 0}, {0, 0.5, 0}, cv::Scalar(60, 200, 60), 2);  // Y green,
  view.line(image, {0, 0, 0}, {0, 0, 0.5}, cv::Scalar(230, 120, 60), 2); // Z blue
  // The cameras' frusta, 0.6 m deep.
  for (const vision::Camera& c : info.cameras) {
    const Eigen::Vector3d centre = c.centre();
    std::vector<Eigen::Vector3d> corners;
    for (const auto& [u, v] : {std::pair{0.0, 0.0}, {double(c.width), 0.0}, {double(c.width), double(c.height)}, {0.0, double(c.height)}})
      corners.push_back(centre + c.pixelRay({u, v}) * 0.6);
    for (int k = 0; k < 4; ++k) {
      view.line(image, centre, corners[k], kFrustumColour);
      view.line(image, corners[k], corners[(k + 1) % 4], kFrustumColour);
    }
    if (const auto p = view.point(centre); p && cv::Rect(0, 0, image.cols, image.rows).contains(*p))
      text(image, c.name, cv::Point(static_cast<int>(p->x) + 4, static_cast<int>(p->y) - 4), 0.4, kFrustumColour);
  }
  // The voxels, far ones first, each a square of its projected size.
  std::vector<std::pair<double, std::size_t>> order;
  order.reserve(frame.voxels.size());
  for (std::size_t i = 0; i < frame.voxels.size(); ++i) {
    const double z = camera.toCamera(frame.voxels[i].cast<double>()).z();
    if (z >= kNear) order.emplace_back(z, i);
  }
  std::sort(order.begin(), order.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  const double focal = camera.K(0, 0);
  for (const auto& [z, i] : order) {
    const cv::Point2d p = view.pixel(camera.toCamera(frame.voxels[i].cast<double>()));
    const int half = std::max(1, static_cast<int>(std::lround(0.5 * frame.voxel_size * focal / z)));
    const Eigen::Vector3f rgb = i < frame.voxel_colours.size() ? Eigen::Vector3f(frame.voxel_colours[i] * 255.0f)
                                                                : Eigen::Vector3f(160, 160, 160);
    const cv::Point centre(static_cast<int>(std::lround(p.x)), static_cast<int>(std::lround(p.y)));
    cv::rectangle(image, centre - cv::Point(half, half), centre + cv::Point(half - 1, half - 1), cv::Scalar(rgb.z(), rgb.y(), rgb.x()),
                  cv::FILLED);
  }
  vision::drawBlobs(image, camera, frame.blobs, 1.0, 0.35);
  for (const ColourBlob& blob : frame.observed) {  // the observed blobs: outlines in their colours
    const auto ellipse = vision::projectedEllipse(camera, blob.shape);
    if (!ellipse || ellipse->size.width > 1e4 || ellipse->size.height > 1e4) continue;
    const Eigen::Vector3d rgb = blob.colour_mean.cwiseMax(0).cwiseMin(1) * 255;
    cv::ellipse(image, *ellipse, cv::Scalar(rgb.z(), rgb.y(), rgb.x()), 1, cv::LINE_AA);
  }
  if (!frame.truth.empty()) drawSkeleton3d(image, view, frame.truth, info.bones, kTruthColour);
  if (!frame.tracked.empty()) drawSkeleton3d(image, view, frame.tracked, info.bones, kTrackedColour);
  text(image, "3-D  drag: rotate  wheel: zoom", {8, 18});
}

void drawCamera(cv::Mat& picture, const SceneInfo& info, const FrameData& frame, std::size_t c, const cv::Rect& tile, double scale) {
  const vision::Camera& camera = info.cameras[c];
  cv::Mat image;
  if (c < frame.images.size() && !frame.images[c].empty()) {
    cv::resize(frame.images[c], image, tile.size(), 0, 0, scale < 1 ? cv::INTER_AREA : cv::INTER_LINEAR);
  } else {
    image = cv::Mat(tile.size(), CV_8UC3, cv::Scalar(90, 90, 90));
  }
  if (!frame.blobs.empty()) vision::drawBlobs(image, camera, frame.blobs, scale, 0.45);
  if (!frame.truth.empty()) vision::drawSkeleton(image, camera, frame.truth, info.bones, kTruthColour, scale);
  if (!frame.tracked.empty()) vision::drawSkeleton(image, camera, frame.tracked, info.bones, kTrackedColour, scale);
  text(image, camera.name, {6, 18});
  image.copyTo(picture(tile));
}

double timelineX(const Layout& layout, const SceneInfo& info, double frame) {
  return layout.bar.x + (frame + 0.5) * layout.bar.width / std::max(1, info.frames);
}

void drawTimeline(cv::Mat& picture, const SceneInfo& info, const Timeline& timeline, const FrameData& frame, const Layout& layout) {
  picture(layout.timeline).setTo(cv::Scalar(24, 24, 24));
  const cv::Rect& bar = layout.bar;
  const int top = layout.timeline.y;
  std::string caption = fmt::format("{}  frame {} / {}  {:.2f} s", info.title, frame.frame, std::max(0, info.frames - 1), frame.frame / info.fps);
  if (!frame.status.empty()) caption += "   " + frame.status;
  text(picture, caption, {bar.x, top + 16});
  text(picture, "<- ->: step  shift: 10  space: play  click: seek  r: reset view  q: quit", {bar.x, top + 32}, 0.38,
       cv::Scalar(170, 170, 170));
  // The error curve, above the bar.
  const cv::Rect plot(bar.x, top + 40, bar.width, std::max(0, bar.y - top - 44));
  if (!timeline.max_mm.empty() && plot.height > 8) {
    double top_mm = 50;
    for (double v : timeline.max_mm)
      if (std::isfinite(v)) top_mm = std::max(top_mm, v);
    top_mm = std::ceil(top_mm / 50) * 50;
    const auto y = [&](double mm) { return plot.y + plot.height - mm / top_mm * plot.height; };
    cv::line(picture, {plot.x, plot.y}, {plot.x + plot.width, plot.y}, cv::Scalar(60, 60, 60));
    for (const auto* series : {&timeline.mean_mm, &timeline.max_mm}) {
      const cv::Scalar& colour = series == &timeline.max_mm ? kMaxErrorColour : kMeanErrorColour;
      for (std::size_t i = 1; i < series->size() && i < timeline.error_frames.size(); ++i) {
        const double a = (*series)[i - 1], b = (*series)[i];
        if (!std::isfinite(a) || !std::isfinite(b) || timeline.error_frames[i] != timeline.error_frames[i - 1] + 1) continue;
        cv::line(picture, cv::Point2d(timelineX(layout, info, timeline.error_frames[i - 1]), y(a)),
                 cv::Point2d(timelineX(layout, info, timeline.error_frames[i]), y(b)), colour, 1, cv::LINE_AA);
      }
    }
    text(picture, fmt::format("error {:.0f} mm", top_mm), {plot.x + plot.width - 110, plot.y + 12}, 0.38);
    text(picture, "max", {plot.x + plot.width - 110, plot.y + 26}, 0.38, kMaxErrorColour);
    text(picture, "mean", {plot.x + plot.width - 75, plot.y + 26}, 0.38, kMeanErrorColour);
  }
  // The bar: tracked frames lighter, lost frames red, the current frame white.
  picture(bar).setTo(cv::Scalar(70, 70, 70));
  const auto span = [&](int f, const cv::Scalar& colour) {
    const int x0 = static_cast<int>(std::floor(timelineX(layout, info, f - 0.5)));
    const int x1 = std::max(x0 + 1, static_cast<int>(std::floor(timelineX(layout, info, f + 0.5))));
    cv::rectangle(picture, cv::Point(x0, bar.y), cv::Point(x1 - 1, bar.y + bar.height - 1), colour, cv::FILLED);
  };
  for (int f : timeline.tracked_frames) span(f, cv::Scalar(150, 120, 60));
  for (int f : timeline.lost_frames) span(f, kLostColour);
  const int x = static_cast<int>(std::lround(timelineX(layout, info, frame.frame)));
  cv::line(picture, {x, plot.y}, {x, bar.y + bar.height - 1}, cv::Scalar(255, 255, 255), 2);
}

}  // namespace

SceneInfo makeSceneInfo(std::vector<vision::Camera> cameras, std::vector<std::string> joint_names, const body::BodyModel& body,
                        const vision::CaptureVolume& volume, int frames, double fps, std::string title) {
  SceneInfo info;
  info.cameras = std::move(cameras);
  info.bones = vision::skeletonBones(body, joint_names);
  info.joint_names = std::move(joint_names);
  info.volume = volume;
  info.frames = frames;
  info.fps = fps;
  info.title = std::move(title);
  return info;
}

Orbit fitOrbit(const SceneInfo& info, cv::Size pane) {
  Orbit orbit;
  orbit.target = (info.volume.min + info.volume.max) / 2;
  orbit.target.z() = std::min(orbit.target.z(), 1.0);
  double reach = info.volume.size().norm() / 2;
  for (const vision::Camera& camera : info.cameras) reach = std::max(reach, (camera.centre() - orbit.target).norm());
  // Out from the farthest camera until every camera is inside the pane, 8 % in from its edges.
  const cv::Rect rect(0, 0, std::max(16, pane.width), std::max(16, pane.height));
  const cv::Rect2d inner(0.08 * rect.width, 0.08 * rect.height, 0.84 * rect.width, 0.84 * rect.height);
  for (orbit.distance = std::max(1.0, reach * 1.1); orbit.distance < reach * 8; orbit.distance *= 1.1) {
    const vision::Camera view = orbitCamera(orbit, rect);
    const bool all_in = std::all_of(info.cameras.begin(), info.cameras.end(), [&](const vision::Camera& camera) {
      const Eigen::Vector3d c = view.toCamera(camera.centre());
      if (c.z() < kNear) return false;
      const Eigen::Vector3d p = view.K * (c / c.z());
      return inner.contains(cv::Point2d(p.x(), p.y()));
    });
    if (all_in) break;
  }
  return orbit;
}

vision::Camera orbitCamera(const Orbit& orbit, const cv::Rect& pane) {
  const double elevation = std::clamp(orbit.elevation, -1.45, 1.45);
  const double distance = orbit.distance > 0 ? orbit.distance : 5.0;
  const Eigen::Vector3d eye = orbit.target + distance * Eigen::Vector3d(std::cos(elevation) * std::cos(orbit.azimuth),
                                                                         std::cos(elevation) * std::sin(orbit.azimuth),
                                                                         std::sin(elevation));
  return vision::lookAtCamera("view", eye, orbit.target, std::max(1, pane.width), std::max(1, pane.height), kFov);
}

void checkPictureSize(cv::Size size, Panes panes) {
  const int min_w = panes.view3d ? 320 : 64, min_h = panes.timeline ? 200 : 48;
  if (size.width < min_w || size.height < min_h)
    throw Error(fmt::format("picture size {}x{} is too small (at least {}x{})", size.width, size.height, min_w, min_h));
  if (size.width > 8192 || size.height > 8192) throw Error(fmt::format("picture size {}x{} is too large (at most 8192x8192)", size.width, size.height));
}

Layout layoutFor(const SceneInfo& info, cv::Size size, Panes panes) {
  if (info.cameras.empty()) throw Error("the viewer needs at least one camera");
  checkPictureSize(size, panes);
  Layout layout;
  layout.size = size;
  const int timeline_h = panes.timeline ? std::clamp(size.height / 5, 80, 140) : 0;
  const int top_h = size.height - timeline_h;
  const int cameras_w = panes.view3d ? size.width * 3 / 5 : size.width;
  if (panes.view3d) layout.view3d = cv::Rect(cameras_w, 0, size.width - cameras_w, top_h);
  if (panes.timeline) {
    layout.timeline = cv::Rect(0, top_h, size.width, timeline_h);
    layout.bar = cv::Rect(10, size.height - 18, size.width - 20, 12);
  }
  // The cameras in the grid that shows them largest.
  const int n = static_cast<int>(info.cameras.size());
  int best_cols = 1;
  double best_scale = 0;
  for (int cols = 1; cols <= n; ++cols) {
    const int rows = (n + cols - 1) / cols;
    double scale = 1e9;
    for (const vision::Camera& camera : info.cameras)
      scale = std::min(scale, std::min(double(cameras_w / cols) / camera.width, double(top_h / rows) / camera.height));
    if (scale > best_scale + 1e-9) best_scale = scale, best_cols = cols;
  }
  const int cols = best_cols, rows = (n + cols - 1) / cols;
  const int cell_w = cameras_w / cols, cell_h = top_h / rows;
  for (int c = 0; c < n; ++c) {
    const vision::Camera& camera = info.cameras[c];
    const double scale = std::min(double(cell_w) / camera.width, double(cell_h) / camera.height);
    const int w = std::max(1, static_cast<int>(camera.width * scale)), h = std::max(1, static_cast<int>(camera.height * scale));
    const int x = (c % cols) * cell_w + (cell_w - w) / 2, y = (c / cols) * cell_h + (cell_h - h) / 2;
    layout.tiles.emplace_back(x, y, w, h);
    // The scale the tile really has (sizes are rounded down to whole pixels).
    layout.tile_scale.push_back(double(w) / camera.width);
  }
  return layout;
}

cv::Mat compose(const SceneInfo& info, const Timeline& timeline, const FrameData& frame, const Orbit& orbit, const Layout& layout) {
  cv::Mat picture(layout.size, CV_8UC3, cv::Scalar(16, 16, 16));
  for (std::size_t c = 0; c < info.cameras.size() && c < layout.tiles.size(); ++c)
    drawCamera(picture, info, frame, c, layout.tiles[c], layout.tile_scale[c]);
  if (layout.view3d.area() > 0) drawView3d(picture, info, frame, orbit, layout.view3d);
  if (layout.timeline.area() > 0) {
    drawTimeline(picture, info, timeline, frame, layout);
  } else {  // the overlay video: the frame number in the bottom corner
    text(picture, fmt::format("frame {}{}{}", frame.frame, frame.status.empty() ? "" : "  ", frame.status), {6, layout.size.height - 8});
  }
  return picture;
}

int frameAt(const Layout& layout, const SceneInfo& info, int x) {
  if (info.frames <= 0 || layout.bar.width <= 0) return 0;
  const int frame = static_cast<int>(std::floor(double(x - layout.bar.x) / layout.bar.width * info.frames));
  return std::clamp(frame, 0, info.frames - 1);
}

std::string describeTiles(const SceneInfo& info, const Layout& layout) {
  std::string out;
  for (std::size_t c = 0; c < layout.tiles.size(); ++c) {
    const cv::Rect& t = layout.tiles[c];
    out += fmt::format("{}{}@{},{},{}x{}", out.empty() ? "" : ";", info.cameras[c].name, t.x, t.y, t.width, t.height);
  }
  return out;
}

}  // namespace pirouette::viewer
