#include "io/report.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <optional>

#include <fmt/format.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/error.h"

namespace pirouette::io {
namespace fs = std::filesystem;
namespace {

constexpr double kMillimetresPerMetre = 1000.0;
constexpr double kMsPerSecond = 1000.0;

// ---- scoring -------------------------------------------------------------------------------

bool contains(const std::vector<std::string>& names, const std::string& name) {
  return std::find(names.begin(), names.end(), name) != names.end();
}

void matchJoints(const JointTable& tracked, const JointTable& truth, Evaluation& e) {
  for (const std::string& name : tracked.names) (contains(truth.names, name) ? e.joints : e.joints_only_tracked).push_back(name);
  for (const std::string& name : truth.names)
    if (!contains(tracked.names, name)) e.joints_only_truth.push_back(name);
  if (e.joints.empty())
    throw Error(fmt::format("no joint in common: the track has {}, the ground truth {}", fmt::join(tracked.names, ","),
                            fmt::join(truth.names, ",")));
}

// The frame's max and mean error over the scored joints both files have; nullopt when none.
std::optional<std::pair<double, double>> frameError(const std::map<std::string, Eigen::Vector3d>& tracked,
                                                    const std::map<std::string, Eigen::Vector3d>& truth, Evaluation& e) {
  double worst = 0.0, sum = 0.0;
  int count = 0;
  for (const std::string& name : e.joints) {
    const auto a = tracked.find(name), b = truth.find(name);
    if (a == tracked.end() || b == truth.end()) {
      ++e.missing_entries;
      continue;
    }
    const double mm = kMillimetresPerMetre * (a->second - b->second).norm();
    worst = std::max(worst, mm);
    sum += mm;
    ++count;
  }
  if (count == 0) return std::nullopt;
  return std::pair{worst, sum / count};
}

double average(const std::vector<double>& values) {
  return values.empty() ? std::numeric_limits<double>::quiet_NaN()
                        : std::accumulate(values.begin(), values.end(), 0.0) / static_cast<double>(values.size());
}

std::string frameRange(const JointTable& table) {
  return table.frames.empty() ? "none" : fmt::format("{}..{}", table.frames.begin()->first, table.frames.rbegin()->first);
}

void scoreFrames(const JointTable& tracked, const JointTable& truth, const std::vector<TrackFrame>& track, Evaluation& e) {
  std::map<int, bool> lost;
  for (const TrackFrame& frame : track) lost[frame.frame] = frame.lost;
  for (const auto& [frame, joints] : tracked.frames) {
    const auto other = truth.frames.find(frame);
    if (other == truth.frames.end()) {
      ++e.frames_only_tracked;
      continue;
    }
    const auto error = frameError(joints, other->second, e);
    if (!error) continue;
    e.frames.push_back(frame);
    e.max_mm.push_back(error->first);
    e.mean_mm.push_back(error->second);
    e.lost.push_back(lost.count(frame) && lost[frame]);
  }
  for (const auto& [frame, joints] : truth.frames) e.frames_only_truth += !tracked.frames.count(frame);
  if (e.frames.empty())
    throw Error(fmt::format("no frame in common: the track has frames {}, the ground truth {}", frameRange(tracked), frameRange(truth)));
  e.max_mm_avg = average(e.max_mm);
  e.mean_mm_avg = average(e.mean_mm);
  e.max_mm_worst = *std::max_element(e.max_mm.begin(), e.max_mm.end());
}

void addTrackStatistics(const std::vector<TrackFrame>& track, Evaluation& e) {
  e.tracked_frames = static_cast<int>(track.size());
  double evaluations = 0, ms = 0;
  int timed = 0;
  std::optional<int> loss_start;
  for (const TrackFrame& frame : track) {
    evaluations += static_cast<double>(frame.particle_evaluations);
    if (std::isfinite(frame.frame_ms)) {
      ms += frame.frame_ms;
      ++timed;
    }
    if (frame.lost) {
      e.lost_frames.push_back(frame.frame);
      if (!loss_start) loss_start = frame.frame;
      if (frame.recovered) {  // lost, and found again by this frame's own search
        e.losses.push_back({*loss_start, frame.frame - *loss_start + 1, true});
        loss_start.reset();
      }
    } else if (loss_start) {
      e.losses.push_back({*loss_start, frame.frame - *loss_start, true});
      loss_start.reset();
    }
  }
  if (loss_start) e.losses.push_back({*loss_start, track.back().frame - *loss_start + 1, false});
  e.recoveries = static_cast<int>(std::count_if(e.losses.begin(), e.losses.end(), [](const Loss& loss) { return loss.recovered; }));
  if (!track.empty()) e.particle_evals = evaluations / static_cast<double>(track.size());
  if (timed > 0 && ms > 0) e.fps = kMsPerSecond * timed / ms;
}

// JSON has no NaN: "not measured" is null, in memory as in the file.
nlohmann::ordered_json orNull(double value) { return std::isfinite(value) ? nlohmann::ordered_json(value) : nullptr; }

// Micrometre resolution is plenty for errors in mm and keeps report.json small.
double rounded(double mm) { return std::round(mm * 1e3) / 1e3; }

std::vector<double> roundedAll(const std::vector<double>& values) {
  std::vector<double> result;
  std::transform(values.begin(), values.end(), std::back_inserter(result), rounded);
  return result;
}

// ---- plot layout, shared by the SVG and the OpenCV picture ---------------------------------

struct Axis {
  double lo = 0, hi = 1;
  std::vector<double> ticks;
};

// 1, 2 or 5 × 10^k: the smallest such step giving at most about `target` intervals.
double niceStep(double range, int target, bool integer) {
  const double raw = range / target;
  const double magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  double step = 10 * magnitude;
  for (const double m : {1.0, 2.0, 5.0})
    if (m * magnitude >= raw) {
      step = m * magnitude;
      break;
    }
  return integer ? std::max(step, 1.0) : step;
}

// Ticks over [lo, hi]; with `round_out` the range grows to whole steps (the error axis).
Axis niceAxis(double lo, double hi, int target, bool integer, bool round_out) {
  if (!(hi > lo)) hi = lo + 1;
  Axis axis{lo, hi, {}};
  const double step = niceStep(hi - lo, target, integer);
  if (round_out) {
    axis.lo = std::floor(lo / step) * step;
    axis.hi = std::ceil(hi / step) * step;
  }
  for (double t = std::ceil(axis.lo / step) * step; t <= axis.hi + 1e-9 * step; t += step) axis.ticks.push_back(std::abs(t) < 1e-12 * step ? 0.0 : t);
  return axis;
}

struct LegendEntry {
  std::string text;
  int colour = 0;
  bool dashed = false;
  bool band = false;
};

constexpr int kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kFontScale = 0.4;
constexpr int kLegendRow = 16, kLegendSample = 24;

int textWidth(const std::string& text) {
  int baseline = 0;
  return cv::getTextSize(text, kFont, kFontScale, 1, &baseline).width;
}

struct Layout {
  Axis x, y;
  double left = 64, top = 36, right = 0, bottom = 0;  // the plotting area, pixels
  std::vector<LegendEntry> legend;
  double legend_x = 0, legend_y = 0, legend_w = 0, legend_h = 0;

  double px(double v) const { return left + (v - x.lo) / (x.hi - x.lo) * (right - left); }
  double py(double v) const { return bottom - (v - y.lo) / (y.hi - y.lo) * (bottom - top); }
};

std::vector<LegendEntry> legendEntries(const Plot& plot) {
  std::vector<LegendEntry> legend;
  for (const PlotSeries& series : plot.series) legend.push_back({series.name, series.colour, series.dashed, false});
  if (!plot.bands.empty() && !plot.band_label.empty()) {
    // Bands of several colours (several runs' losses) get a neutral sample.
    const int colour = plot.bands.front().colour;
    const bool one_colour = std::all_of(plot.bands.begin(), plot.bands.end(), [&](const PlotBand& b) { return b.colour == colour; });
    legend.push_back({plot.band_label, one_colour ? colour : -1, false, true});
  }
  return legend;
}

Layout layout(const Plot& plot) {
  double x_lo = INFINITY, x_hi = -INFINITY, y_lo = 0, y_hi = -INFINITY;
  for (const PlotSeries& series : plot.series)
    for (std::size_t i = 0; i < series.x.size() && i < series.y.size(); ++i) {
      if (!std::isfinite(series.x[i]) || !std::isfinite(series.y[i])) continue;
      x_lo = std::min(x_lo, series.x[i]);
      x_hi = std::max(x_hi, series.x[i]);
      y_lo = std::min(y_lo, series.y[i]);
      y_hi = std::max(y_hi, series.y[i]);
    }
  for (const PlotBand& band : plot.bands) {
    x_lo = std::min(x_lo, band.from);
    x_hi = std::max(x_hi, band.to);
  }
  if (!std::isfinite(x_lo)) x_lo = 0, x_hi = 1;
  if (!std::isfinite(y_hi)) y_hi = 1;
  Layout l;
  l.right = plot.width - 16.0;
  l.bottom = plot.height - 44.0;
  l.x = niceAxis(x_lo, x_hi, 10, plot.integer_x, false);
  l.y = niceAxis(y_lo, y_hi, 6, false, true);
  l.legend = legendEntries(plot);
  for (const LegendEntry& entry : l.legend) l.legend_w = std::max(l.legend_w, double(kLegendSample + 12 + textWidth(entry.text)));
  l.legend_h = kLegendRow * static_cast<double>(l.legend.size()) + 8;
  l.legend_x = l.right - l.legend_w - 8;
  l.legend_y = l.top + 8;
  return l;
}

// tab10, as RGB.
constexpr std::uint32_t kPalette[] = {0x1f77b4, 0xd62728, 0x2ca02c, 0xff7f0e, 0x9467bd,
                                      0x8c564b, 0xe377c2, 0xbcbd22, 0x17becf, 0x7f7f7f};
constexpr std::uint32_t kGrey = 0x7f7f7f;
constexpr double kBandOpacity = 0.25;

std::uint32_t rgb(int colour) { return colour < 0 ? kGrey : kPalette[colour % std::size(kPalette)]; }
cv::Scalar bgr(int colour) {
  const std::uint32_t c = rgb(colour);
  return cv::Scalar(c & 0xff, (c >> 8) & 0xff, (c >> 16) & 0xff);
}

// The curve as runs of finite points, in pixels.
std::vector<std::vector<cv::Point2d>> curvePieces(const PlotSeries& series, const Layout& l) {
  std::vector<std::vector<cv::Point2d>> pieces(1);
  for (std::size_t i = 0; i < series.x.size() && i < series.y.size(); ++i) {
    if (std::isfinite(series.x[i]) && std::isfinite(series.y[i])) {
      pieces.back().push_back({l.px(series.x[i]), l.py(series.y[i])});
    } else if (!pieces.back().empty()) {
      pieces.emplace_back();
    }
  }
  return pieces;
}

std::string tickLabel(double value) { return fmt::format("{:g}", value); }

// ---- SVG -----------------------------------------------------------------------------------

std::string escaped(const std::string& text) {
  std::string out;
  for (const char c : text) {
    switch (c) {
      case '&': out += "&amp;"; break;
      case '<': out += "&lt;"; break;
      case '>': out += "&gt;"; break;
      case '"': out += "&quot;"; break;
      default: out += c;
    }
  }
  return out;
}

std::string svgColour(int colour) { return fmt::format("#{:06x}", rgb(colour)); }

std::string svgText(double x, double y, const std::string& text, const char* anchor, const std::string& extra = "") {
  return fmt::format("<text x=\"{:.1f}\" y=\"{:.1f}\" text-anchor=\"{}\"{}>{}</text>\n", x, y, anchor, extra, escaped(text));
}

std::string svgAxes(const Plot& plot, const Layout& l) {
  std::string svg;
  for (const double t : l.x.ticks) {
    svg += fmt::format("<line x1=\"{0:.1f}\" y1=\"{1:.1f}\" x2=\"{0:.1f}\" y2=\"{2:.1f}\" stroke=\"#e0e0e0\"/>\n", l.px(t), l.top, l.bottom);
    svg += fmt::format("<line x1=\"{0:.1f}\" y1=\"{1:.1f}\" x2=\"{0:.1f}\" y2=\"{2:.1f}\" stroke=\"black\"/>\n", l.px(t), l.bottom, l.bottom + 5);
    svg += svgText(l.px(t), l.bottom + 18, tickLabel(t), "middle");
  }
  for (const double t : l.y.ticks) {
    svg += fmt::format("<line x1=\"{1:.1f}\" y1=\"{0:.1f}\" x2=\"{2:.1f}\" y2=\"{0:.1f}\" stroke=\"#e0e0e0\"/>\n", l.py(t), l.left, l.right);
    svg += fmt::format("<line x1=\"{1:.1f}\" y1=\"{0:.1f}\" x2=\"{2:.1f}\" y2=\"{0:.1f}\" stroke=\"black\"/>\n", l.py(t), l.left - 5, l.left);
    svg += svgText(l.left - 8, l.py(t) + 4, tickLabel(t), "end");
  }
  svg += fmt::format("<rect x=\"{:.1f}\" y=\"{:.1f}\" width=\"{:.1f}\" height=\"{:.1f}\" fill=\"none\" stroke=\"black\"/>\n", l.left, l.top,
                     l.right - l.left, l.bottom - l.top);
  svg += svgText((l.left + l.right) / 2, plot.height - 8.0, plot.x_label, "middle");
  const double y_mid = (l.top + l.bottom) / 2;
  svg += svgText(16, y_mid, plot.y_label, "middle", fmt::format(" transform=\"rotate(-90 16 {:.1f})\"", y_mid));
  svg += svgText((l.left + l.right) / 2, 22, plot.title, "middle", " font-size=\"14\"");
  return svg;
}

std::string svgLegend(const Layout& l) {
  std::string svg = fmt::format("<rect x=\"{:.1f}\" y=\"{:.1f}\" width=\"{:.1f}\" height=\"{:.1f}\" fill=\"white\" fill-opacity=\"0.85\" stroke=\"#999\"/>\n",
                                l.legend_x, l.legend_y, l.legend_w, l.legend_h);
  for (std::size_t i = 0; i < l.legend.size(); ++i) {
    const LegendEntry& entry = l.legend[i];
    const double x = l.legend_x + 6, y = l.legend_y + 4 + kLegendRow * (i + 0.5);
    if (entry.band) {
      svg += fmt::format("<rect x=\"{:.1f}\" y=\"{:.1f}\" width=\"{}\" height=\"10\" fill=\"{}\" fill-opacity=\"{}\"/>\n", x, y - 5,
                         kLegendSample, svgColour(entry.colour), kBandOpacity);
    } else {
      svg += fmt::format("<line x1=\"{:.1f}\" y1=\"{:.1f}\" x2=\"{:.1f}\" y2=\"{:.1f}\" stroke=\"{}\" stroke-width=\"1.5\"{}/>\n", x, y,
                         x + kLegendSample, y, svgColour(entry.colour), entry.dashed ? " stroke-dasharray=\"6 4\"" : "");
    }
    svg += svgText(x + kLegendSample + 6, y + 4, entry.text, "start");
  }
  return svg;
}

// ---- OpenCV --------------------------------------------------------------------------------

constexpr int kShift = 4;  // sub-pixel bits of cv::line coordinates
cv::Point fixed(const cv::Point2d& p) {
  constexpr double kScale = 1 << kShift;
  return {static_cast<int>(std::lround(p.x * kScale)), static_cast<int>(std::lround(p.y * kScale))};
}

void line(cv::Mat& image, cv::Point2d a, cv::Point2d b, const cv::Scalar& colour, int thickness = 1) {
  cv::line(image, fixed(a), fixed(b), colour, thickness, cv::LINE_AA, kShift);
}

// OpenCV has no dashed lines: walk the polyline, drawing `on` pixels of every `on + off`.
void dashedPolyline(cv::Mat& image, const std::vector<cv::Point2d>& points, const cv::Scalar& colour, double on, double off) {
  double phase = 0;
  for (std::size_t i = 1; i < points.size(); ++i) {
    const cv::Point2d a = points[i - 1], d = points[i] - points[i - 1];
    const double length = std::hypot(d.x, d.y);
    for (double t = 0; t < length;) {
      const double in_period = std::fmod(phase, on + off);
      const bool drawing = in_period < on;
      const double step = std::min((drawing ? on : on + off) - in_period, length - t);
      if (drawing) line(image, a + d * (t / length), a + d * ((t + step) / length), colour, 2);
      t += step;
      phase += step;
    }
  }
}

enum class Align { kLeft, kCentre, kRight };

void text(cv::Mat& image, const std::string& label, cv::Point2d at, Align align, double scale = kFontScale) {
  int baseline = 0;
  const int width = cv::getTextSize(label, kFont, scale, 1, &baseline).width;
  const double x = align == Align::kLeft ? at.x : align == Align::kCentre ? at.x - width / 2.0 : at.x - width;
  cv::putText(image, label, cv::Point(static_cast<int>(std::lround(x)), static_cast<int>(std::lround(at.y))), kFont, scale,
              cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
}

// Text turned a quarter left (the y label), centred on `centre`.
void verticalText(cv::Mat& image, const std::string& label, cv::Point centre) {
  int baseline = 0;
  const cv::Size size = cv::getTextSize(label, kFont, kFontScale, 1, &baseline);
  cv::Mat strip(size.height + baseline + 4, size.width + 4, image.type(), cv::Scalar(255, 255, 255));
  cv::putText(strip, label, {2, size.height + 2}, kFont, kFontScale, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  cv::rotate(strip, strip, cv::ROTATE_90_COUNTERCLOCKWISE);
  const cv::Rect target = cv::Rect(centre.x - strip.cols / 2, centre.y - strip.rows / 2, strip.cols, strip.rows) &
                          cv::Rect(0, 0, image.cols, image.rows);
  strip(cv::Rect(0, 0, target.width, target.height)).copyTo(image(target));
}

void shade(cv::Mat& image, const cv::Rect& rect, int colour) {
  const cv::Rect clipped = rect & cv::Rect(0, 0, image.cols, image.rows);
  if (clipped.empty()) return;
  cv::Mat area = image(clipped);
  cv::Mat fill(area.size(), area.type(), bgr(colour));
  cv::addWeighted(fill, kBandOpacity, area, 1 - kBandOpacity, 0, area);
}

cv::Rect pixelRect(double x0, double y0, double x1, double y1) {
  const int left = static_cast<int>(std::lround(x0)), top = static_cast<int>(std::lround(y0));
  return {left, top, static_cast<int>(std::lround(x1)) - left, static_cast<int>(std::lround(y1)) - top};
}

void drawAxes(cv::Mat& image, const Plot& plot, const Layout& l) {
  const cv::Scalar grid(224, 224, 224), black(0, 0, 0);
  for (const double t : l.x.ticks) {
    line(image, {l.px(t), l.top}, {l.px(t), l.bottom}, grid);
    line(image, {l.px(t), l.bottom}, {l.px(t), l.bottom + 5}, black);
    text(image, tickLabel(t), {l.px(t), l.bottom + 18}, Align::kCentre);
  }
  for (const double t : l.y.ticks) {
    line(image, {l.left, l.py(t)}, {l.right, l.py(t)}, grid);
    line(image, {l.left - 5, l.py(t)}, {l.left, l.py(t)}, black);
    text(image, tickLabel(t), {l.left - 8, l.py(t) + 4}, Align::kRight);
  }
  cv::rectangle(image, pixelRect(l.left, l.top, l.right, l.bottom), black, 1);
  text(image, plot.x_label, {(l.left + l.right) / 2, plot.height - 8.0}, Align::kCentre);
  verticalText(image, plot.y_label, {14, static_cast<int>((l.top + l.bottom) / 2)});
  text(image, plot.title, {(l.left + l.right) / 2, 22}, Align::kCentre, 0.5);
}

void drawLegend(cv::Mat& image, const Layout& l) {
  const cv::Rect box = pixelRect(l.legend_x, l.legend_y, l.legend_x + l.legend_w, l.legend_y + l.legend_h);
  image(box & cv::Rect(0, 0, image.cols, image.rows)).setTo(cv::Scalar(255, 255, 255));
  cv::rectangle(image, box, cv::Scalar(153, 153, 153), 1);
  for (std::size_t i = 0; i < l.legend.size(); ++i) {
    const LegendEntry& entry = l.legend[i];
    const double x = l.legend_x + 6, y = l.legend_y + 4 + kLegendRow * (i + 0.5);
    if (entry.band) {
      shade(image, pixelRect(x, y - 5, x + kLegendSample, y + 5), entry.colour);
    } else if (entry.dashed) {
      dashedPolyline(image, {{x, y}, {x + kLegendSample, y}}, bgr(entry.colour), 6, 4);
    } else {
      line(image, {x, y}, {x + kLegendSample, y}, bgr(entry.colour), 2);
    }
    text(image, entry.text, {x + kLegendSample + 6, y + 4}, Align::kLeft);
  }
}

// Consecutive lost frames as one band each, a frame wide per frame.
std::vector<PlotBand> lostBands(const std::vector<int>& lost_frames, int colour) {
  std::vector<PlotBand> bands;
  for (std::size_t i = 0; i < lost_frames.size(); ++i) {
    if (i == 0 || lost_frames[i] != lost_frames[i - 1] + 1) bands.push_back({lost_frames[i] - 0.5, 0, colour});
    bands.back().to = lost_frames[i] + 0.5;
  }
  return bands;
}

// x and y of a curve over frames, broken (NaN) where frames were not scored.
PlotSeries frameSeries(std::string name, const std::vector<int>& frames, const std::vector<double>& values, int colour, bool dashed) {
  PlotSeries series{std::move(name), {}, {}, colour, dashed};
  for (std::size_t i = 0; i < frames.size(); ++i) {
    if (i > 0 && frames[i] != frames[i - 1] + 1) {
      series.x.push_back(frames[i] - 0.5);
      series.y.push_back(std::numeric_limits<double>::quiet_NaN());
    }
    series.x.push_back(frames[i]);
    series.y.push_back(values[i]);
  }
  return series;
}

}  // namespace

Evaluation evaluate(const JointTable& tracked, const JointTable& truth, const std::vector<TrackFrame>& track) {
  Evaluation e;
  matchJoints(tracked, truth, e);
  scoreFrames(tracked, truth, track, e);
  addTrackStatistics(track, e);
  return e;
}

fs::path groundTruthPath(const fs::path& sequence) {
  if (fs::is_regular_file(sequence)) return sequence;
  const fs::path path = sequence / "groundtruth" / "joints3d.csv";
  if (!fs::exists(path))
    throw Error(fmt::format("{}: no ground truth to score against (frame,joint,x,y,z; `pirouette render` writes it, "
                            "`pirouette bvh retarget --csv` makes it from motion capture)",
                            path.string()));
  return path;
}

Evaluation evaluateRun(const fs::path& out, const fs::path& sequence) {
  for (const char* name : {"joints3d.csv", "track.jsonl"})
    if (!fs::exists(out / name)) throw Error(fmt::format("{}: missing (is {} the output of `pirouette track`?)", (out / name).string(), out.string()));
  return evaluate(readJoints(out / "joints3d.csv"), readJoints(groundTruthPath(sequence)), readTrack(out / "track.jsonl"));
}

nlohmann::ordered_json reportJson(const Evaluation& e, const std::string& track, const std::string& groundtruth) {
  using Json = nlohmann::ordered_json;
  Json losses = Json::array();
  for (const Loss& loss : e.losses) losses.push_back({{"first_frame", loss.first_frame}, {"frames", loss.frames}, {"recovered", loss.recovered}});
  const Json summary = {{"frames", e.frames.size()},
                        {"max_joint_mm_avg", rounded(e.max_mm_avg)},  // never NaN: evaluate scores at least one frame
                        {"mean_joint_mm_avg", rounded(e.mean_mm_avg)},
                        {"max_joint_mm_worst", rounded(e.max_mm_worst)},
                        {"lost_frames", e.lost_frames.size()},
                        {"recoveries", e.recoveries},
                        {"particle_evals", orNull(e.particle_evals)},  // average per tracked frame
                        {"fps", orNull(e.fps)},
                        {"tracked_frames", e.tracked_frames},
                        {"frames_only_tracked", e.frames_only_tracked},
                        {"frames_only_truth", e.frames_only_truth},
                        {"joints_only_tracked", e.joints_only_tracked},
                        {"joints_only_truth", e.joints_only_truth},
                        {"missing_entries", e.missing_entries}};
  return {{"format", "pirouette-report 1"},
          {"track", track},
          {"groundtruth", groundtruth},
          {"joints", e.joints},
          {"summary", summary},
          {"losses", losses},
          {"per_frame", {{"frame", e.frames}, {"max_mm", roundedAll(e.max_mm)}, {"mean_mm", roundedAll(e.mean_mm)}, {"lost", e.lost}}}};
}

std::string summaryLine(const Evaluation& e) {
  return fmt::format("max_joint_mm_avg={:.2f} mean_joint_mm_avg={:.2f} lost_frames={} recoveries={} particle_evals={:.1f} fps={:.1f}",
                     e.max_mm_avg, e.mean_mm_avg, e.lost_frames.size(), e.recoveries, e.particle_evals, e.fps);
}

Plot errorPlot(const std::vector<std::pair<std::string, const Evaluation*>>& runs) {
  Plot plot;
  plot.title = "Joint position error per frame";
  plot.x_label = "frame";
  plot.y_label = "joint error (mm)";
  plot.band_label = "lost";
  plot.integer_x = true;
  for (std::size_t r = 0; r < runs.size(); ++r) {
    const auto& [name, e] = runs[r];
    const int colour = static_cast<int>(r);
    const std::string prefix = name.empty() ? "" : name + " ";
    plot.series.push_back(frameSeries(prefix + "max", e->frames, e->max_mm, colour, false));
    plot.series.push_back(frameSeries(prefix + "mean", e->frames, e->mean_mm, colour, true));
    // One run's losses in grey; several runs' each in the run's colour.
    const auto bands = lostBands(e->lost_frames, runs.size() > 1 ? colour : -1);
    plot.bands.insert(plot.bands.end(), bands.begin(), bands.end());
  }
  return plot;
}

std::string plotSvg(const Plot& plot) {
  const Layout l = layout(plot);
  std::string svg = fmt::format(
      "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{0}\" height=\"{1}\" viewBox=\"0 0 {0} {1}\" "
      "font-family=\"sans-serif\" font-size=\"12\">\n<rect width=\"{0}\" height=\"{1}\" fill=\"white\"/>\n"
      "<clipPath id=\"area\"><rect x=\"{2:.1f}\" y=\"{3:.1f}\" width=\"{4:.1f}\" height=\"{5:.1f}\"/></clipPath>\n",
      plot.width, plot.height, l.left, l.top, l.right - l.left, l.bottom - l.top);
  for (const PlotBand& band : plot.bands)
    svg += fmt::format("<rect x=\"{:.1f}\" y=\"{:.1f}\" width=\"{:.1f}\" height=\"{:.1f}\" fill=\"{}\" fill-opacity=\"{}\" clip-path=\"url(#area)\"/>\n",
                       l.px(band.from), l.top, l.px(band.to) - l.px(band.from), l.bottom - l.top, svgColour(band.colour), kBandOpacity);
  svg += svgAxes(plot, l);
  for (const PlotSeries& series : plot.series)
    for (const auto& piece : curvePieces(series, l)) {
      if (piece.empty()) continue;
      std::string points;
      for (const cv::Point2d& p : piece) points += fmt::format("{}{:.1f},{:.1f}", points.empty() ? "" : " ", p.x, p.y);
      svg += fmt::format("<polyline fill=\"none\" stroke=\"{}\" stroke-width=\"1.5\"{} clip-path=\"url(#area)\" points=\"{}\"/>\n",
                         svgColour(series.colour), series.dashed ? " stroke-dasharray=\"6 4\"" : "", points);
    }
  if (!l.legend.empty()) svg += svgLegend(l);
  return svg + "</svg>\n";
}

cv::Mat plotImage(const Plot& plot) {
  const Layout l = layout(plot);
  cv::Mat image(plot.height, plot.width, CV_8UC3, cv::Scalar(255, 255, 255));
  for (const PlotBand& band : plot.bands) {
    const double from = std::max(l.left, l.px(band.from)), to = std::min(l.right, l.px(band.to));
    shade(image, pixelRect(from, l.top, std::max(to, from + 1), l.bottom), band.colour);
  }
  drawAxes(image, plot, l);
  for (const PlotSeries& series : plot.series)
    for (const auto& piece : curvePieces(series, l)) {
      if (series.dashed) {
        dashedPolyline(image, piece, bgr(series.colour), 6, 4);
      } else {
        for (std::size_t i = 1; i < piece.size(); ++i) line(image, piece[i - 1], piece[i], bgr(series.colour), 2);
      }
    }
  if (!l.legend.empty()) drawLegend(image, l);
  return image;
}

void writeReport(const Evaluation& evaluation, const fs::path& out, const std::string& groundtruth) {
  writeFileAtomically(out / "report.json", reportJson(evaluation, out.string(), groundtruth).dump(2) + "\n");
  const Plot plot = errorPlot({{"", &evaluation}});
  writeFileAtomically(out / "error.svg", plotSvg(plot));
  std::vector<unsigned char> png;
  if (!cv::imencode(".png", plotImage(plot), png)) throw Error(fmt::format("{}: cannot encode", (out / "error.png").string()));
  writeFileAtomically(out / "error.png", std::string(png.begin(), png.end()));
}

}  // namespace pirouette::io
