#include "app/viewer/window.h"

#include <algorithm>
#include <cmath>
#include <cstdlib>

#define GLFW_INCLUDE_GLEXT
#include <GLFW/glfw3.h>
#include <fmt/format.h>
#include <opencv2/core.hpp>
#include <spdlog/spdlog.h>

#include "core/error.h"

namespace pirouette::viewer {
namespace {

std::string last_glfw_error;

void onGlfwError(int code, const char* description) {
  last_glfw_error = fmt::format("{} (GLFW error {:#x})", description ? description : "?", code);
  spdlog::debug("GLFW: {}", last_glfw_error);
}

// GLFW is started once per process and stopped at exit.
void startGlfw() {
  static bool started = false;
  if (started) return;
  glfwSetErrorCallback(onGlfwError);
  if (!glfwInit()) throw Error(fmt::format("cannot open a window: {}", last_glfw_error.empty() ? "GLFW did not start" : last_glfw_error));
  std::atexit(glfwTerminate);
  started = true;
}

template <typename F>
F glFunction(const char* name) {
  auto f = reinterpret_cast<F>(glfwGetProcAddress(name));
  if (!f) throw Error(fmt::format("OpenGL: no {} (OpenGL 3.0 framebuffer objects are needed for snapshots)", name));
  return f;
}

}  // namespace

bool displayNamed() {
  const char* x11 = std::getenv("DISPLAY");
  const char* wayland = std::getenv("WAYLAND_DISPLAY");
  return (x11 && *x11) || (wayland && *wayland);
}

struct Window::State {
  Input input;
  bool left_down = false;
  cv::Point2d last_pointer{0, 0};
};

namespace {
Window::State& stateOf(GLFWwindow* window);
cv::Point2d pointer(GLFWwindow* window) {
  double x = 0, y = 0;
  glfwGetCursorPos(window, &x, &y);
  int w = 0, h = 0, fw = 0, fh = 0;
  glfwGetWindowSize(window, &w, &h);
  glfwGetFramebufferSize(window, &fw, &fh);
  return {x * (w > 0 ? double(fw) / w : 1.0), y * (h > 0 ? double(fh) / h : 1.0)};
}
}  // namespace

Window::Window(const std::string& title, cv::Size size, bool visible) : state_(std::make_unique<State>()) {
  startGlfw();
  glfwDefaultWindowHints();
  glfwWindowHint(GLFW_VISIBLE, visible ? GLFW_TRUE : GLFW_FALSE);
  glfwWindowHint(GLFW_RESIZABLE, GLFW_TRUE);
  window_ = glfwCreateWindow(size.width, size.height, title.c_str(), nullptr, nullptr);
  if (!window_) throw Error(fmt::format("cannot open a window: {}", last_glfw_error.empty() ? "unknown GLFW failure" : last_glfw_error));
  glfwMakeContextCurrent(window_);
  glfwSwapInterval(1);
  glfwSetWindowUserPointer(window_, state_.get());
  glfwSetKeyCallback(window_, [](GLFWwindow* w, int key, int, int action, int mods) {
    if (action == GLFW_PRESS || action == GLFW_REPEAT) {
      stateOf(w).input.key = key;
      stateOf(w).input.shift = (mods & GLFW_MOD_SHIFT) != 0;
    }
  });
  glfwSetMouseButtonCallback(window_, [](GLFWwindow* w, int button, int action, int) {
    if (button != GLFW_MOUSE_BUTTON_LEFT) return;
    State& state = stateOf(w);
    state.left_down = action == GLFW_PRESS;
    state.last_pointer = pointer(w);
    if (action == GLFW_PRESS) state.input.click = cv::Point(state.last_pointer);
  });
  glfwSetCursorPosCallback(window_, [](GLFWwindow* w, double, double) {
    State& state = stateOf(w);
    if (!state.left_down) return;
    const cv::Point2d now = pointer(w);
    state.input.drag_delta += now - state.last_pointer;
    state.input.drag = cv::Point(now);
    state.last_pointer = now;
  });
  glfwSetScrollCallback(window_, [](GLFWwindow* w, double, double dy) { stateOf(w).input.scroll += dy; });
  glfwSetFramebufferSizeCallback(window_, [](GLFWwindow* w, int, int) { stateOf(w).input.resized = true; });
  glGenTextures(1, &texture_);
  glBindTexture(GL_TEXTURE_2D, texture_);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MIN_FILTER, GL_NEAREST);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_MAG_FILTER, GL_NEAREST);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_S, GL_CLAMP_TO_EDGE);
  glTexParameteri(GL_TEXTURE_2D, GL_TEXTURE_WRAP_T, GL_CLAMP_TO_EDGE);
  spdlog::debug("OpenGL {} on {}", reinterpret_cast<const char*>(glGetString(GL_VERSION)),
                reinterpret_cast<const char*>(glGetString(GL_RENDERER)));
}

namespace {
Window::State& stateOf(GLFWwindow* window) { return *static_cast<Window::State*>(glfwGetWindowUserPointer(window)); }
}  // namespace

Window::~Window() {
  if (!window_) return;
  glfwMakeContextCurrent(window_);
  glDeleteTextures(1, &texture_);
  glfwDestroyWindow(window_);
}

bool Window::closing() const { return glfwWindowShouldClose(window_); }

cv::Size Window::framebufferSize() const {
  int w = 0, h = 0;
  glfwGetFramebufferSize(window_, &w, &h);
  return {w, h};
}

// The picture as a texture on a quad covering the viewport, texel (i, j) on pixel (i, j): the
// projection puts y = 0 at the top, and each fragment's centre samples its texel's centre.
void Window::draw(const cv::Mat& bgr, int width, int height) {
  CV_Assert(bgr.type() == CV_8UC3);
  const cv::Mat pixels = bgr.isContinuous() ? bgr : bgr.clone();
  glfwMakeContextCurrent(window_);
  glViewport(0, 0, width, height);
  glClearColor(0, 0, 0, 1);
  glClear(GL_COLOR_BUFFER_BIT);
  glDisable(GL_DEPTH_TEST);
  glDisable(GL_BLEND);
  glDisable(GL_DITHER);
  glMatrixMode(GL_PROJECTION);
  glLoadIdentity();
  glOrtho(0, width, height, 0, -1, 1);
  glMatrixMode(GL_MODELVIEW);
  glLoadIdentity();
  glEnable(GL_TEXTURE_2D);
  glBindTexture(GL_TEXTURE_2D, texture_);
  glPixelStorei(GL_UNPACK_ALIGNMENT, 1);
  glTexImage2D(GL_TEXTURE_2D, 0, GL_RGB8, pixels.cols, pixels.rows, 0, GL_BGR, GL_UNSIGNED_BYTE, pixels.data);
  glTexEnvi(GL_TEXTURE_ENV, GL_TEXTURE_ENV_MODE, GL_REPLACE);
  // Letterboxed when the framebuffer is not the picture's size (during a resize).
  const double scale = std::min(double(width) / pixels.cols, double(height) / pixels.rows);
  const double w = pixels.cols * scale, h = pixels.rows * scale;
  glBegin(GL_QUADS);
  glTexCoord2d(0, 0), glVertex2d(0, 0);
  glTexCoord2d(1, 0), glVertex2d(w, 0);
  glTexCoord2d(1, 1), glVertex2d(w, h);
  glTexCoord2d(0, 1), glVertex2d(0, h);
  glEnd();
  glDisable(GL_TEXTURE_2D);
}

void Window::show(const cv::Mat& bgr) {
  const cv::Size size = framebufferSize();
  draw(bgr, size.width, size.height);
  glfwSwapBuffers(window_);
}

cv::Mat Window::render(const cv::Mat& bgr) {
  glfwMakeContextCurrent(window_);
  const auto genFramebuffers = glFunction<PFNGLGENFRAMEBUFFERSPROC>("glGenFramebuffers");
  const auto bindFramebuffer = glFunction<PFNGLBINDFRAMEBUFFERPROC>("glBindFramebuffer");
  const auto deleteFramebuffers = glFunction<PFNGLDELETEFRAMEBUFFERSPROC>("glDeleteFramebuffers");
  const auto genRenderbuffers = glFunction<PFNGLGENRENDERBUFFERSPROC>("glGenRenderbuffers");
  const auto bindRenderbuffer = glFunction<PFNGLBINDRENDERBUFFERPROC>("glBindRenderbuffer");
  const auto renderbufferStorage = glFunction<PFNGLRENDERBUFFERSTORAGEPROC>("glRenderbufferStorage");
  const auto framebufferRenderbuffer = glFunction<PFNGLFRAMEBUFFERRENDERBUFFERPROC>("glFramebufferRenderbuffer");
  const auto checkFramebufferStatus = glFunction<PFNGLCHECKFRAMEBUFFERSTATUSPROC>("glCheckFramebufferStatus");
  const auto deleteRenderbuffers = glFunction<PFNGLDELETERENDERBUFFERSPROC>("glDeleteRenderbuffers");
  GLuint framebuffer = 0, colour = 0;
  genFramebuffers(1, &framebuffer);
  bindFramebuffer(GL_FRAMEBUFFER, framebuffer);
  genRenderbuffers(1, &colour);
  bindRenderbuffer(GL_RENDERBUFFER, colour);
  renderbufferStorage(GL_RENDERBUFFER, GL_RGBA8, bgr.cols, bgr.rows);
  framebufferRenderbuffer(GL_FRAMEBUFFER, GL_COLOR_ATTACHMENT0, GL_RENDERBUFFER, colour);
  const GLenum status = checkFramebufferStatus(GL_FRAMEBUFFER);
  cv::Mat out;
  if (status == GL_FRAMEBUFFER_COMPLETE) {
    draw(bgr, bgr.cols, bgr.rows);
    glFinish();
    out.create(bgr.rows, bgr.cols, CV_8UC3);
    glPixelStorei(GL_PACK_ALIGNMENT, 1);
    glReadBuffer(GL_COLOR_ATTACHMENT0);
    glReadPixels(0, 0, bgr.cols, bgr.rows, GL_BGR, GL_UNSIGNED_BYTE, out.data);
    cv::flip(out, out, 0);  // OpenGL's rows start at the bottom
  }
  bindFramebuffer(GL_FRAMEBUFFER, 0);
  deleteRenderbuffers(1, &colour);
  deleteFramebuffers(1, &framebuffer);
  if (status != GL_FRAMEBUFFER_COMPLETE) throw Error(fmt::format("OpenGL: the snapshot framebuffer is incomplete ({:#x})", status));
  if (const GLenum error = glGetError(); error != GL_NO_ERROR) throw Error(fmt::format("OpenGL error {:#x} drawing the snapshot", error));
  return out;
}

void Window::waitEvents(double seconds) {
  if (seconds > 0)
    glfwWaitEventsTimeout(seconds);
  else
    glfwPollEvents();
}

Window::Input Window::takeInput() {
  Input input = state_->input;
  state_->input = Input();
  return input;
}

// ---- Viewer --------------------------------------------------------------------------------

namespace {
Viewer::Command quitCommand() {
  Viewer::Command command;
  command.quit = true;
  return command;
}
}  // namespace

Viewer::Viewer(SceneInfo info, cv::Size size, const std::string& title)
    : info_(std::move(info)), window_(title, size), layout_(layoutFor(info_, window_.framebufferSize())), orbit_(fitOrbit(info_, layout_.view3d.size())) {}

void Viewer::redraw() { window_.show(compose(info_, timeline_, frame_, orbit_, layout_)); }

Viewer::Command Viewer::show(const FrameData& frame, const Timeline& timeline, double seconds) {
  frame_ = frame;
  timeline_ = timeline;
  redraw();
  return wait(seconds);
}

Viewer::Command Viewer::wait(double seconds) {
  const double until = glfwGetTime() + seconds;
  Command command;
  for (bool first = true; first || glfwGetTime() < until; first = false) {
    window_.waitEvents(std::max(0.0, until - glfwGetTime()));
    if (window_.closing()) return quitCommand();
    const Window::Input input = window_.takeInput();
    bool changed = false;
    if (input.resized) {
      const cv::Size size = window_.framebufferSize();
      try {
        layout_ = layoutFor(info_, size);
        changed = true;
      } catch (const Error&) {
        // Too small to lay out: keep the old picture, letterboxed.
      }
    }
    if (input.click) {
      dragging_3d_ = layout_.view3d.contains(*input.click);
      if (layout_.timeline.contains(*input.click)) command.seek = frameAt(layout_, info_, input.click->x);
    }
    if (input.drag) {
      if (dragging_3d_) {
        orbit_.azimuth -= input.drag_delta.x * 0.01;
        orbit_.elevation = std::clamp(orbit_.elevation + input.drag_delta.y * 0.01, -1.45, 1.45);
        changed = true;
      } else if (layout_.timeline.contains(*input.drag)) {
        command.seek = frameAt(layout_, info_, input.drag->x);
      }
    }
    if (input.scroll != 0) {
      orbit_.distance = std::clamp(orbit_.distance * std::pow(0.9, input.scroll), 0.3, 100.0);
      changed = true;
    }
    const int stride = input.shift ? 10 : 1;
    switch (input.key) {
      case GLFW_KEY_ESCAPE: case GLFW_KEY_Q: return quitCommand();
      case GLFW_KEY_RIGHT: command.step = stride; break;
      case GLFW_KEY_LEFT: command.step = -stride; break;
      case GLFW_KEY_HOME: command.seek = 0; break;
      case GLFW_KEY_END: command.seek = std::max(0, info_.frames - 1); break;
      case GLFW_KEY_SPACE: command.toggle_play = true; break;
      case GLFW_KEY_R: orbit_ = fitOrbit(info_, layout_.view3d.size()), changed = true; break;
      default: break;
    }
    if (changed) {
      spdlog::debug("view: orbit azimuth={:.2f} elevation={:.2f} distance={:.2f}", orbit_.azimuth, orbit_.elevation, orbit_.distance);
      redraw();
    }
    if (command.step != 0 || command.seek || command.toggle_play) return command;
  }
  return command;
}

}  // namespace pirouette::viewer
