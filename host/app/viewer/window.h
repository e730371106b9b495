#pragma once
// The viewer's GLFW window: it shows a picture composed on the CPU (scene.h) as one OpenGL
// texture drawn pixel for pixel, and reports the user's keys and mouse. Only this file and
// window.cc include GLFW/OpenGL (target pirouette_viewer_window, built when CMake finds glfw3).
//
// Viewer is the interactive part on top: the 3-D pane's orbit (drag to rotate, wheel to zoom,
// r to reset), and the navigation keys handed back to whoever feeds the frames — a recorded
// run's player (cmd_view.cc) or a live tracker, one show() per tracked frame:
//
//   viewer::Viewer view(viewer::makeSceneInfo(cameras, joint_names, subject, volume, frames, fps, "live"),
//                       {1280, 720}, "pirouette track");
//   viewer::Timeline timeline;
//   … per frame: viewer::FrameData data;  data.frame = f;  data.images = the frame set;
//                data.tracked = result.joints;  data.voxels/voxel_colours = the hull (optional);
//                timeline.tracked_frames.push_back(f);  if (result.lost) timeline.lost_frames.push_back(f);
//                if (view.show(data, timeline).quit) stop tracking;
#include <memory>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

#include "app/viewer/scene.h"

struct GLFWwindow;

namespace pirouette::viewer {

// Whether a window can be opened at all: a display is named (DISPLAY or WAYLAND_DISPLAY).
bool displayNamed();

class Window {
 public:
  // Throws Error when GLFW cannot start (no display) or the window cannot be made. A hidden
  // window is for snapshots (render()).
  Window(const std::string& title, cv::Size size, bool visible = true);
  ~Window();
  Window(const Window&) = delete;
  Window& operator=(const Window&) = delete;

  bool closing() const;
  cv::Size framebufferSize() const;
  // Draws `bgr` (CV_8UC3) over the whole framebuffer and swaps.
  void show(const cv::Mat& bgr);
  // Draws `bgr` the way show() does, into an off-screen framebuffer of the picture's size, and
  // reads the pixels back (BGR): what the window shows, independent of the screen.
  cv::Mat render(const cv::Mat& bgr);
  // Waits for events at most `seconds` (0: only what is pending) and dispatches them.
  void waitEvents(double seconds);

  // What happened since the last call (callbacks fill it).
  struct Input {
    int key = 0;           // the last GLFW key pressed (or repeated); 0: none
    bool shift = false;
    std::optional<cv::Point> click;      // a left press, in framebuffer pixels
    std::optional<cv::Point> drag;       // the pointer while the left button is held
    cv::Point2d drag_delta{0, 0};        // movement while held, framebuffer pixels
    double scroll = 0;                   // wheel steps (up positive)
    bool resized = false;
  };
  Input takeInput();

  struct State;  // what the GLFW callbacks update

 private:
  void draw(const cv::Mat& bgr, int width, int height);
  GLFWwindow* window_ = nullptr;
  unsigned texture_ = 0;
  std::unique_ptr<State> state_;
};

class Viewer {
 public:
  Viewer(SceneInfo info, cv::Size size, const std::string& title);

  // What the user asked of the frame feed.
  struct Command {
    bool quit = false;
    int step = 0;              // frames to move (←/→, shift: 10)
    std::optional<int> seek;   // a frame clicked on the timeline, Home, End
    bool toggle_play = false;  // space
  };

  // Shows the frame, then wait(seconds). A live tracker calls show(frame, timeline) once per
  // frame: the window stays responsive (orbit, resize) while it tracks.
  Command show(const FrameData& frame, const Timeline& timeline, double seconds = 0);
  // Handles the window for up to `seconds` (0: what is pending): orbit changes redraw at
  // once; it returns early with the first navigation command (or quit).
  Command wait(double seconds);

  const Layout& layout() const { return layout_; }

 private:
  void redraw();
  SceneInfo info_;
  FrameData frame_;
  Timeline timeline_;
  Window window_;
  Layout layout_;
  Orbit orbit_;
  bool dragging_3d_ = false;
};

}  // namespace pirouette::viewer
