#pragma once
// `pirouette render`: a take performed by the studio's subject, seen by a fitted camera rig,
// written as a sequence folder (DESIGN §4: intri.yml, extri.yml, images/<cam>/, background/
// <cam>/, groundtruth/, meta.json) plus preview.png, a contact sheet to see it at a glance.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"
#include "io/rig.h"
#include "io/studio.h"

namespace pirouette::io {

// What is rendered: the body model with the subject's proportions and one pose per frame.
struct Performance {
  body::BodyModel subject;
  std::vector<Eigen::VectorXd> poses;
  double fps = 30.0;
  std::string source;  // provenance, e.g. the BVH's path
};

struct RenderOptions {
  std::string rig = "paper4";
  int cameras = 0;                 // the rig's first N; 0 = all of them
  std::optional<int> width, height;  // override the rig's image size
  StudioOptions studio;
  int background_frames = 10;
  std::string image_format = "png";  // png, jpg or bmp (lossless like png, 60 × faster to read, 1.7 × the disk)
  bool force = false;                // replace a non-empty output folder
  std::function<void(long long done, long long total)> progress;
};

struct RenderSummary {
  int frames = 0, cameras = 0, width = 0, height = 0;
  CaptureVolume volume;
  double seconds = 0;  // the whole run, writing included
};

// The points written as ground truth: every segment's joint and the end of every leaf bone,
// named "pelvis", …, "l_forearm.end".
std::vector<std::pair<std::string, body::ModelPoint>> groundTruthPoints(const body::BodyModel& model);

// The space the performance uses: every ground-truth point of every frame, grown by 30 cm
// across and from the floor to at least 2.2 m.
CaptureVolume captureVolume(const body::BodyModel& subject, const std::vector<Eigen::VectorXd>& poses);

// Throws the Error renderSequence would for this output folder (a file, or a non-empty folder
// without `force`), so callers can refuse before long preparations.
void checkOutputFolder(const std::filesystem::path& out, bool force);

// Renders into a fresh folder beside `out` and moves it into place at the end, so a failure
// or an interruption never leaves a half-written sequence or loses an old one. Throws Error
// when `out` exists and is not empty (unless options.force), or for impossible options.
RenderSummary renderSequence(const Performance& performance, const RenderOptions& options, const std::filesystem::path& out);

}  // namespace pirouette::io
