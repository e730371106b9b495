#pragma once
// The viewer's picture, composed on the CPU with OpenCV (no window, no GPU): the camera images
// with the skeletons and blobs projected on them, a 3-D view of the frame (voxels, blobs, the
// skeletons, the camera frusta, the floor) drawn by a small software projection through a
// virtual vision::Camera, and a timeline with the error curve. The GLFW window (window.h) only
// shows these pixels, so a snapshot is the same picture with or without a display.
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "body/body_model.h"
#include "core/colour_blob.h"
#include "vision/camera.h"
#include "vision/capture_volume.h"

namespace pirouette::viewer {

// Colours (BGR) of what is drawn: the tests look for them.
inline const cv::Scalar kTrackedColour(255, 0, 255);  // the tracked skeleton: magenta
inline const cv::Scalar kTruthColour(0, 255, 0);      // the ground-truth skeleton: green

// What stays the same over a run.
struct SceneInfo {
  std::vector<vision::Camera> cameras;
  std::vector<std::string> joint_names;       // the order of FrameData's joints
  std::vector<std::pair<int, int>> bones;     // index pairs into joint_names
  vision::CaptureVolume volume;               // the floor grid and the 3-D view's target
  int frames = 0;                             // the timeline's length
  double fps = 30.0;
  std::string title;                          // e.g. the sequence's folder name
};

// The scene of a run whose joints are named as io::groundTruthPoints names them (what `track`
// writes): the bones come from `body`'s segment tree. For `track --view`.
SceneInfo makeSceneInfo(std::vector<vision::Camera> cameras, std::vector<std::string> joint_names, const body::BodyModel& body,
                        const vision::CaptureVolume& volume, int frames, double fps, std::string title);

// The timeline's data: what was tracked, what was lost, and the error curve when there is one.
struct Timeline {
  std::vector<int> tracked_frames;
  std::vector<int> lost_frames;
  std::vector<int> error_frames;  // frames of max_mm/mean_mm
  std::vector<double> max_mm, mean_mm;
};

// What one frame shows.
struct FrameData {
  int frame = 0;
  std::vector<cv::Mat> images;  // BGR, one per camera; an empty Mat shows a grey tile
  std::vector<Eigen::Vector3d> tracked, truth;  // joint_names order; empty: none
  std::vector<ColourBlob> blobs;                // model blobs at the tracked pose; empty: none
  std::vector<ColourBlob> observed;             // observed blobs G (3-D view, as outlines); empty: none
  std::vector<Eigen::Vector3f> voxels;          // voxel centres (m) …
  std::vector<Eigen::Vector3f> voxel_colours;   // … and colours, RGB in [0, 1]
  double voxel_size = 0.02;
  std::string status;  // one line for the timeline's caption (e.g. "lost", the frame's error)
};

// The 3-D view's orbit around a target, world Z up.
struct Orbit {
  double azimuth = -2.2;    // rad, of the eye around the target (0: on +X)
  double elevation = 0.45;  // rad above the horizontal, kept inside (−1.45, 1.45)
  double distance = 0;      // m; 0: fit the cameras (fitOrbit)
  Eigen::Vector3d target = Eigen::Vector3d::Zero();
};
// The default orbit: looking at the capture volume's centre from just far enough to see every
// camera in a pane of `pane` pixels.
Orbit fitOrbit(const SceneInfo& info, cv::Size pane = {512, 576});

// Which panes the picture has.
struct Panes {
  bool view3d = true;
  bool timeline = true;
};

// Where everything lies in a picture of `size`.
struct Layout {
  cv::Size size;
  std::vector<cv::Rect> tiles;      // per camera: where its image is drawn
  std::vector<double> tile_scale;   // per camera: tile pixels per camera pixel
  cv::Rect view3d;                  // empty when not shown
  cv::Rect timeline, bar;           // bar: the clickable strip of the timeline
};

// Throws Error for a size too small to hold the panes (or absurdly large).
void checkPictureSize(cv::Size size, Panes panes = {});
// Throws Error for a size checkPictureSize refuses.
Layout layoutFor(const SceneInfo& info, cv::Size size, Panes panes = {});

// The virtual camera of the 3-D pane (no distortion).
vision::Camera orbitCamera(const Orbit& orbit, const cv::Rect& pane);

// The whole picture, BGR, layout.size.
cv::Mat compose(const SceneInfo& info, const Timeline& timeline, const FrameData& frame, const Orbit& orbit, const Layout& layout);

// The frame under x on the timeline bar (clamped into the timeline).
int frameAt(const Layout& layout, const SceneInfo& info, int x);

// "x,y,wxh" of every tile, e.g. for a test or a script to find the cameras in a snapshot.
std::string describeTiles(const SceneInfo& info, const Layout& layout);

}  // namespace pirouette::viewer
