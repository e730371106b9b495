#include "pipelines/carve/carve_cpu.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

namespace pirouette::carve {
namespace {

enum class Coverage { kEmpty, kPartial, kFull };

struct Pixel {
  float u, v;
};

struct PaintedPixels {
  std::uint32_t pixels = 0, foreground = 0;
};

// The outline of a voxel's 8 projected corners (corner k at (k & 1, k >> 1 & 1, k >> 2)), taken
// as the shape a parallelepiped projects to: its centre and three half-edges (each axis' four
// projected edges averaged, halved). A point p is inside when |e_i × (p − centre)| ≤ reach_i =
// Σ_j |e_i × e_j| for each half-edge e_i: three slabs, so a pixel row meets it in one span.
// Exact for an affine camera; perspective and lens distortion move the outline of a voxel a few
// pixels wide by a small fraction of a pixel. The shader's Outline is the same arithmetic.
struct Outline {
  Pixel centre;
  Pixel half_edge[3];
  float reach[3];
  float inverse_v[3];  // 1 / half_edge.v (0 when it is level)
};

Pixel operator+(Pixel a, Pixel b) { return {a.u + b.u, a.v + b.v}; }
Pixel operator-(Pixel a, Pixel b) { return {a.u - b.u, a.v - b.v}; }
Pixel operator*(Pixel a, float s) { return {a.u * s, a.v * s}; }
float cross(Pixel a, Pixel b) { return a.u * b.v - a.v * b.u; }

Outline outlineOf(const Pixel (&k)[8]) {
  Outline o;
  o.centre = (((k[0] + k[1]) + (k[2] + k[3])) + ((k[4] + k[5]) + (k[6] + k[7]))) * 0.125f;
  o.half_edge[0] = (((k[1] - k[0]) + (k[3] - k[2])) + ((k[5] - k[4]) + (k[7] - k[6]))) * 0.125f;
  o.half_edge[1] = (((k[2] - k[0]) + (k[3] - k[1])) + ((k[6] - k[4]) + (k[7] - k[5]))) * 0.125f;
  o.half_edge[2] = (((k[4] - k[0]) + (k[5] - k[1])) + ((k[6] - k[2]) + (k[7] - k[3]))) * 0.125f;
  const float c01 = std::abs(cross(o.half_edge[0], o.half_edge[1])), c02 = std::abs(cross(o.half_edge[0], o.half_edge[2])),
              c12 = std::abs(cross(o.half_edge[1], o.half_edge[2]));
  o.reach[0] = c01 + c02, o.reach[1] = c01 + c12, o.reach[2] = c02 + c12;
  for (int i = 0; i < 3; ++i) o.inverse_v[i] = o.half_edge[i].v == 0.0f ? 0.0f : 1.0f / o.half_edge[i].v;
  return o;
}

// The pixels of row y between columns x0 and x1 whose centre lies in the outline: first..last;
// false when none.
bool outlineSpan(const Outline& o, int y, int x0, int x1, int& first, int& last) {
  const float dv = float(y) - o.centre.v;
  float low = -1e30f, high = 1e30f;  // of u − centre.u
  for (int i = 0; i < 3; ++i) {
    const float a = o.half_edge[i].u * dv;
    if (o.inverse_v[i] == 0.0f) {
      if (std::abs(a) > o.reach[i]) return false;
      continue;
    }
    const float d0 = (a - o.reach[i]) * o.inverse_v[i], d1 = (a + o.reach[i]) * o.inverse_v[i];
    low = std::max(low, std::min(d0, d1)), high = std::min(high, std::max(d0, d1));
  }
  const float from = std::max(float(x0), std::ceil(o.centre.u + low)), to = std::min(float(x1), std::floor(o.centre.u + high));
  if (from > to) return false;
  first = int(from), last = int(to);
  return true;
}

// OpenCV's projection (pinhole + k1 k2 p1 p2 k3), the shader's arithmetic.
bool project(const CarveCamera& c, float px, float py, float pz, float& u, float& v) {
  const float xc = c.row0.x * px + c.row0.y * py + c.row0.z * pz + c.row0.w;
  const float yc = c.row1.x * px + c.row1.y * py + c.row1.z * pz + c.row1.w;
  const float zc = c.row2.x * px + c.row2.y * py + c.row2.z * pz + c.row2.w;
  if (zc <= 1e-6f) return false;
  const float x = xc / zc, y = yc / zc;
  const float r2 = x * x + y * y;
  const float radial = 1.0f + r2 * (c.distortion.x + r2 * (c.distortion.y + r2 * c.extra.x));
  const float xd = x * radial + 2.0f * c.distortion.z * x * y + c.distortion.w * (r2 + 2.0f * x * x);
  const float yd = y * radial + c.distortion.z * (r2 + 2.0f * y * y) + 2.0f * c.distortion.w * x * y;
  u = c.focal_centre.x * xd + c.focal_centre.z;
  v = c.focal_centre.y * yd + c.focal_centre.w;
  return true;
}

class Reference {
 public:
  Reference(const CarveParams& params, const std::vector<CarveCamera>& cameras, const std::vector<std::uint32_t>& pixels,
            const std::vector<BackgroundStats>& background)
      : p_(params), cameras_(cameras), pixels_(pixels), background_(background) {}

  CarveResult run() {
    buildTables();
    CarveResult result;
    std::vector<std::uint32_t> cells;
    const std::uint32_t levels = p_.coarse_dims.w;
    for (std::uint32_t z = 0; z < p_.coarse_dims.z; ++z)
      for (std::uint32_t y = 0; y < p_.coarse_dims.y; ++y)
        for (std::uint32_t x = 0; x < p_.coarse_dims.x; ++x) visit(encode(x, y, z), 0, levels, cells, result);
    for (std::uint32_t level = 1; level <= levels; ++level) {
      std::vector<std::uint32_t> next;
      for (const std::uint32_t parent : cells)
        for (std::uint32_t child = 0; child < 8; ++child) {
          const std::uint32_t x = 2 * (parent & CARVE_AXIS_MASK) + (child & 1);
          const std::uint32_t y = 2 * ((parent >> CARVE_AXIS_BITS) & CARVE_AXIS_MASK) + ((child >> 1) & 1);
          const std::uint32_t z = 2 * ((parent >> (2 * CARVE_AXIS_BITS)) & CARVE_AXIS_MASK) + (child >> 2);
          visit(encode(x, y, z) | (parent & CARVE_FULL_BIT), level, levels, next, result);
        }
      cells = std::move(next);
    }
    return result;
  }

 private:
  static std::uint32_t encode(std::uint32_t x, std::uint32_t y, std::uint32_t z) {
    return x | (y << CARVE_AXIS_BITS) | (z << (2 * CARVE_AXIS_BITS));
  }

  void visit(std::uint32_t cell, std::uint32_t level, std::uint32_t levels, std::vector<std::uint32_t>& survivors,
             CarveResult& result) const {
    if (level == levels) {
      keepVoxel(cell, result);
      return;
    }
    std::uint32_t kept = cell;
    if (!(cell & CARVE_FULL_BIT)) {
      const Coverage coverage = cellCoverage(cell, level, levels);
      if (coverage == Coverage::kEmpty) return;
      if (coverage == Coverage::kFull) kept |= CARVE_FULL_BIT;
    }
    if (survivors.size() >= p_.max_cells) {
      result.overflow = true;
      return;
    }
    survivors.push_back(kept);
  }

  bool foreground(std::uint32_t index) const {
    const std::uint32_t pixel = pixels_[index];
    if (p_.use_silhouettes) return (pixel >> 24) > 127u;
    const BackgroundStats& s = background_[index];
    const float colour[3] = {float(pixel & 255u), float((pixel >> 8) & 255u), float((pixel >> 16) & 255u)};
    const float mean[3] = {s.mean.x, s.mean.y, s.mean.z}, inv[3] = {s.inv_sigma.x, s.inv_sigma.y, s.inv_sigma.z};
    float numerator = 0.0f, denominator = 0.0f;
    for (int c = 0; c < 3; ++c) {
      const float e = mean[c] * inv[c];
      numerator += colour[c] * inv[c] * e;
      denominator += e * e;
    }
    const float alpha = denominator > 1e-6f ? numerator / denominator : 1.0f;
    float chroma2 = 0.0f;
    for (int c = 0; c < 3; ++c) {
      const float d = (colour[c] - alpha * mean[c]) * inv[c];
      chroma2 += d * d;
    }
    return chroma2 > p_.chroma_threshold * p_.chroma_threshold || alpha < p_.darkest_shadow || alpha > p_.brightest;
  }

  // The box's first coarse cell in the bigger grid, in a level's cells (carve_layout.h).
  std::uint32_t offsetX(std::uint32_t level) const { return p_.coarse_offset_x << level; }
  std::uint32_t offsetY(std::uint32_t level) const { return p_.coarse_offset_y << level; }
  std::uint32_t offsetZ(std::uint32_t level) const { return p_.coarse_offset_z << level; }

  // The pixel rectangle a cell's corners project to in one camera; false when a corner is
  // behind the camera (then the camera cannot judge the cell). A corner is the lattice point
  // origin + (index + offset) × size, the one formula for every corner (the shader projects the
  // lattice points that neighbouring cells share once).
  // `corners` (when given) receives the 8 projected corners, corner k at (k & 1, k >> 1 & 1, k >> 2).
  bool footprint(const CarveCamera& camera, std::uint32_t cell, std::uint32_t level, float size, int& px0, int& px1, int& py0,
                 int& py1, Pixel* corners = nullptr) const {
    const std::uint32_t ix = (cell & CARVE_AXIS_MASK) + offsetX(level), iy = ((cell >> CARVE_AXIS_BITS) & CARVE_AXIS_MASK) + offsetY(level),
                        iz = ((cell >> (2 * CARVE_AXIS_BITS)) & CARVE_AXIS_MASK) + offsetZ(level);
    float u_min = 1e30f, u_max = -1e30f, v_min = 1e30f, v_max = -1e30f;
    for (std::uint32_t corner = 0; corner < 8; ++corner) {
      float u, v;
      const float px = p_.origin_voxel.x + float(ix + (corner & 1)) * size;
      const float py = p_.origin_voxel.y + float(iy + ((corner >> 1) & 1)) * size;
      const float pz = p_.origin_voxel.z + float(iz + (corner >> 2)) * size;
      if (!project(camera, px, py, pz, u, v)) return false;
      if (corners) corners[corner] = {u, v};
      u_min = std::min(u_min, u), u_max = std::max(u_max, u), v_min = std::min(v_min, v), v_max = std::max(v_max, v);
    }
    const int width = int(camera.image.y), height = int(camera.image.z);
    px0 = std::max(0, int(std::floor(u_min + 0.5f))), px1 = std::min(width - 1, int(std::floor(u_max + 0.5f)));
    py0 = std::max(0, int(std::floor(v_min + 0.5f))), py1 = std::min(height - 1, int(std::floor(v_max + 0.5f)));
    return true;
  }

  // Each camera's summed-area table over its window (cv::integral of the foreground mask): entry
  // (row, column) = the foreground pixels of the window's first `row` rows and `column` columns.
  void buildTables() {
    tables_.clear();
    for (const CarveCamera& camera : cameras_) {
      cv::Mat mask(int(camera.window.w), int(camera.window.z), CV_8UC1);
      for (int j = 0; j < mask.rows; ++j)
        for (int i = 0; i < mask.cols; ++i)
          mask.at<std::uint8_t>(j, i) = foreground(camera.image.x + (camera.window.y + j) * camera.image.y + camera.window.x + i) ? 1 : 0;
      cv::Mat table;
      cv::integral(mask, table, CV_32S);
      tables_.push_back(std::move(table));
    }
  }

  // The foreground pixels of an image rectangle (inclusive bounds) from camera c's table;
  // pixels outside the window count as background.
  std::uint32_t foregroundCount(std::size_t c, int px0, int px1, int py0, int py1) const {
    const CarveCamera& camera = cameras_[c];
    const int wx = int(camera.window.x), wy = int(camera.window.y);
    const int x0 = std::max(px0, wx) - wx, x1 = std::min(px1, wx + int(camera.window.z) - 1) - wx;
    const int y0 = std::max(py0, wy) - wy, y1 = std::min(py1, wy + int(camera.window.w) - 1) - wy;
    if (x0 > x1 || y0 > y1) return 0;
    const cv::Mat& table = tables_[c];
    return std::uint32_t(table.at<int>(y1 + 1, x1 + 1) - table.at<int>(y1 + 1, x0) - table.at<int>(y0, x1 + 1) + table.at<int>(y0, x0));
  }

  Coverage cellCoverage(std::uint32_t cell, std::uint32_t level, std::uint32_t levels) const {
    const float size = p_.origin_voxel.w * float(1u << (levels - level));
    bool all_full = true;
    for (std::size_t c = 0; c < cameras_.size(); ++c) {
      int px0, px1, py0, py1;
      if (!footprint(cameras_[c], cell, level, size, px0, px1, py0, py1)) {
        all_full = false;
        continue;
      }
      if (px0 > px1 || py0 > py1) return Coverage::kEmpty;  // outside this camera's image
      const std::uint32_t foreground_pixels = foregroundCount(c, px0, px1, py0, py1);
      if (foreground_pixels == 0) return Coverage::kEmpty;
      all_full = all_full && foreground_pixels == std::uint32_t((px1 - px0 + 1) * (py1 - py0 + 1));
    }
    return all_full ? Coverage::kFull : Coverage::kPartial;
  }

  // The pixels of rectangle x0..x1 × y0..y1 a voxel paints in camera c, and how many of them are
  // foreground (Outline's pixels; the shader's paintsMostlyForeground counts them alike).
  PaintedPixels paintedPixels(std::size_t c, const Pixel (&corners)[8], int x0, int x1, int y0, int y1) const {
    const Outline outline = outlineOf(corners);
    PaintedPixels painted;
    for (int y = y0; y <= y1; ++y) {
      int first, last;
      if (!outlineSpan(outline, y, x0, x1, first, last)) continue;
      painted.pixels += std::uint32_t(last - first + 1);
      painted.foreground += foregroundCount(c, first, last, y, y);
    }
    return painted;
  }

  // A finest voxel stays when at least half of the pixels it paints are foreground in every
  // camera that can judge it (when it paints none, its footprint rectangle's). Half of the
  // footprint rectangle instead kept voxels that paint mostly background: the rectangle reaches
  // past the outline, and the hull's silhouette grew by a rim (alone, this rule lifted PARSEC's
  // mean mask IoU at 2 cm from 0.798–0.800 to 0.8005–0.801).
  bool mostlyForeground(std::uint32_t cell) const {
    const float size = p_.origin_voxel.w;
    for (std::size_t c = 0; c < cameras_.size(); ++c) {
      int px0, px1, py0, py1;
      Pixel corners[8];
      if (!footprint(cameras_[c], cell, p_.coarse_dims.w, size, px0, px1, py0, py1, corners)) continue;
      if (px0 > px1 || py0 > py1) return false;
      // A rectangle all foreground or all background decides the painted pixels alike.
      const std::uint32_t area = std::uint32_t((px1 - px0 + 1) * (py1 - py0 + 1)), in_rectangle = foregroundCount(c, px0, px1, py0, py1);
      if (in_rectangle == area) continue;
      if (in_rectangle == 0) return false;
      PaintedPixels painted = paintedPixels(c, corners, px0, px1, py0, py1);
      if (painted.pixels == 0) painted = {area, in_rectangle};
      if (2 * painted.foreground < painted.pixels) return false;
    }
    return true;
  }

  void keepVoxel(std::uint32_t cell, CarveResult& result) const {
    const bool full = (cell & CARVE_FULL_BIT) != 0;
    if (!full && !mostlyForeground(cell)) return;
    const float size = p_.origin_voxel.w;
    const std::uint32_t finest = p_.coarse_dims.w;
    const float cx = p_.origin_voxel.x + (float((cell & CARVE_AXIS_MASK) + offsetX(finest)) + 0.5f) * size;
    const float cy = p_.origin_voxel.y + (float(((cell >> CARVE_AXIS_BITS) & CARVE_AXIS_MASK) + offsetY(finest)) + 0.5f) * size;
    const float cz = p_.origin_voxel.z + (float(((cell >> (2 * CARVE_AXIS_BITS)) & CARVE_AXIS_MASK) + offsetZ(finest)) + 0.5f) * size;
    std::uint32_t sum[3] = {0, 0, 0}, seen = 0;
    for (const CarveCamera& camera : cameras_) {
      float u, v;
      const int width = int(camera.image.y), height = int(camera.image.z);
      if (!project(camera, cx, cy, cz, u, v)) continue;
      const int x = int(std::floor(u + 0.5f)), y = int(std::floor(v + 0.5f));
      if (x < 0 || x >= width || y < 0 || y >= height) continue;
      const std::uint32_t pixel = pixels_[camera.image.x + std::uint32_t(y * width + x)];
      sum[0] += (pixel >> 16) & 255u, sum[1] += (pixel >> 8) & 255u, sum[2] += pixel & 255u;  // BGR → RGB
      ++seen;
    }
    if (seen == 0) return;
    if (result.voxels.size() >= p_.max_voxels) {
      result.overflow = true;
      return;
    }
    const std::uint32_t colour = (sum[0] / seen) | ((sum[1] / seen) << 8) | ((sum[2] / seen) << 16) | (seen << 24);
    result.voxels.push_back({cell & ~CARVE_FULL_BIT, colour, 0, 0});
  }

  const CarveParams& p_;
  const std::vector<CarveCamera>& cameras_;
  const std::vector<std::uint32_t>& pixels_;
  const std::vector<BackgroundStats>& background_;
  std::vector<cv::Mat> tables_;  // per camera: (window rows + 1) × (columns + 1), CV_32S
};

}  // namespace

CarveResult CarveCpu::evaluate() { return Reference(params_, cameras_, pixels_, background_).run(); }

}  // namespace pirouette::carve
