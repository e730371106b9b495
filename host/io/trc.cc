#include "io/trc.h"

#include <fmt/format.h>

#include "core/error.h"

namespace pirouette::io {

std::string formatTrc(const std::string& file_name, double fps, const std::vector<std::string>& markers,
                      const std::vector<TrcFrame>& frames) {
  if (!(fps > 0)) throw Error(fmt::format("TRC: frame rate {} is not positive", fps));
  if (markers.empty()) throw Error("TRC: no markers");
  const int first = frames.empty() ? 1 : frames.front().frame + 1;
  std::string text = fmt::format("PathFileType\t4\t(X/Y/Z)\t{}\n", file_name);
  text += "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n";
  text += fmt::format("{:.6g}\t{:.6g}\t{}\t{}\tm\t{:.6g}\t{}\t{}\n", fps, fps, frames.size(), markers.size(), fps, first, frames.size());
  text += "Frame#\tTime";
  for (const std::string& marker : markers) {
    if (marker.find_first_of("\t\r\n") != std::string::npos) throw Error(fmt::format("TRC: marker name '{}' has a tab or newline", marker));
    text += "\t" + marker + "\t\t";
  }
  text += "\n\t";
  for (std::size_t m = 1; m <= markers.size(); ++m) text += fmt::format("\tX{}\tY{}\tZ{}", m, m, m);
  text += "\n\n";
  int last = -1;
  for (const TrcFrame& frame : frames) {
    if (frame.frame <= last) throw Error(fmt::format("TRC: frame {} after frame {}", frame.frame, last));
    if (frame.points.size() != markers.size())
      throw Error(fmt::format("TRC: frame {} has {} points for {} markers", frame.frame, frame.points.size(), markers.size()));
    last = frame.frame;
    text += fmt::format("{}\t{:.6f}", frame.frame + 1, frame.frame / fps);
    for (const Eigen::Vector3d& p : frame.points) {
      if (!p.allFinite()) throw Error(fmt::format("TRC: frame {} has a point that is not finite", frame.frame));
      // OpenSim's Y-up axes: TRC (X, Y, Z) = world (Y, Z, X).
      text += fmt::format("\t{:.6f}\t{:.6f}\t{:.6f}", p.y(), p.z(), p.x());
    }
    text += "\n";
  }
  return text;
}

std::vector<TrcFrame> trcFrames(const JointTable& joints) {
  std::vector<TrcFrame> frames;
  for (const auto& [frame, points] : joints.frames) {
    TrcFrame out{frame, {}};
    for (const std::string& name : joints.names) {
      const auto it = points.find(name);
      if (it == points.end()) throw Error(fmt::format("frame {} has no joint '{}'", frame, name));
      out.points.push_back(it->second);
    }
    frames.push_back(std::move(out));
  }
  return frames;
}

void writeTrc(const std::filesystem::path& path, double fps, const std::vector<std::string>& markers,
              const std::vector<TrcFrame>& frames) {
  writeFileAtomically(path, formatTrc(path.filename().string(), fps, markers, frames));
}

}  // namespace pirouette::io
