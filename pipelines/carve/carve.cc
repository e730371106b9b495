#include "pipelines/carve/carve.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <fstream>
#include <optional>
#include <utility>

#include <fmt/format.h>

#include "core/error.h"
#include "pipelines/carve/carve_cpu.h"
#include "pipelines/carve/carve_vulkan.h"

namespace pirouette::carve {

CarveGrid CarveGrid::fit(const vision::CaptureVolume& volume, double voxel) {
  constexpr double kCoarseCell = 0.16;  // m: a limb's width, so level 0 drops the empty room fast
  if (!(voxel >= 0.002 && voxel <= 0.5)) throw Error(fmt::format("voxel size {} m: expected 0.002..0.5", voxel));
  const Eigen::Vector3d size = volume.size();
  if (!(size.minCoeff() > 0)) throw Error("the capture volume is empty");
  CarveGrid grid;
  grid.origin = volume.min;
  grid.voxel = voxel;
  grid.levels = std::max(0, static_cast<int>(std::ceil(std::log2(kCoarseCell / voxel) - 1e-9)));
  for (int axis = 0; axis < 3; ++axis) grid.coarse[axis] = static_cast<int>(std::ceil(size[axis] / grid.coarseSize() - 1e-9));
  const int finest = grid.coarse.maxCoeff() << grid.levels;
  if (finest > static_cast<int>(CARVE_AXIS_MASK) + 1)
    throw Error(fmt::format("a {:.2f} x {:.2f} x {:.2f} m volume at {} m voxels needs {} voxels along an axis (at most {})", size.x(),
                            size.y(), size.z(), voxel, finest, CARVE_AXIS_MASK + 1));
  return grid;
}

Eigen::Vector3d CarveGrid::centre(std::uint32_t cell) const {
  const Eigen::Vector3d index(cell & CARVE_AXIS_MASK, (cell >> CARVE_AXIS_BITS) & CARVE_AXIS_MASK,
                              (cell >> (2 * CARVE_AXIS_BITS)) & CARVE_AXIS_MASK);
  return origin + ((first * (1 << levels)).cast<double>().array() + index.array() + 0.5).matrix() * voxel;
}

namespace {

CarveCamera packCamera(const vision::Camera& camera, std::uint32_t first_pixel) {
  CarveCamera packed{};
  const auto f = [](double v) { return static_cast<float>(v); };
  packed.focal_centre = {f(camera.K(0, 0)), f(camera.K(1, 1)), f(camera.K(0, 2)), f(camera.K(1, 2))};
  packed.distortion = {f(camera.distortion[0]), f(camera.distortion[1]), f(camera.distortion[2]), f(camera.distortion[3])};
  packed.row0 = {f(camera.R(0, 0)), f(camera.R(0, 1)), f(camera.R(0, 2)), f(camera.t.x())};
  packed.row1 = {f(camera.R(1, 0)), f(camera.R(1, 1)), f(camera.R(1, 2)), f(camera.t.y())};
  packed.row2 = {f(camera.R(2, 0)), f(camera.R(2, 1)), f(camera.R(2, 2)), f(camera.t.z())};
  packed.extra = {f(camera.distortion[4]), 0, 0, 0};
  packed.image = {first_pixel, static_cast<std::uint32_t>(camera.width), static_cast<std::uint32_t>(camera.height), 0};
  return packed;
}

// The pixels a camera can be asked about: the bounding rectangle of what the grid's box projects
// to, with a margin, clipped to the image (x0, y0, columns, rows). Every cell corner is a
// lattice point inside the box, and the box's projection is bounded by the projections of its
// edges, so sampling the 12 edges at the finest voxel spacing bounds every footprint (the margin
// covers the curvature between samples and float rounding). The whole image when some of the
// box is not in front of the camera.
uvec4 classifiedWindow(const vision::Camera& camera, const CarveGrid& grid) {
  const Eigen::Vector3d box = grid.coarse.cast<double>() * grid.coarseSize();
  const Eigen::Vector3d corner_min = grid.origin + grid.first.cast<double>() * grid.coarseSize();
  const int steps = (grid.coarse.maxCoeff() << grid.levels);
  const uvec4 whole{0, 0, static_cast<std::uint32_t>(camera.width), static_cast<std::uint32_t>(camera.height)};
  double u0 = 1e30, u1 = -1e30, v0 = 1e30, v1 = -1e30;
  for (int corner = 0; corner < 8; ++corner) {
    const Eigen::Vector3d p = corner_min + Eigen::Vector3d(corner & 1, (corner >> 1) & 1, corner >> 2).cwiseProduct(box);
    if ((camera.R * p + camera.t).z() < 0.05) return whole;
  }
  for (int edge = 0; edge < 12; ++edge) {
    const int axis = edge / 4;  // the edge runs along `axis`; the other two coordinates are at 0 or 1
    Eigen::Vector3d from = Eigen::Vector3d::Zero();
    from[(axis + 1) % 3] = edge & 1;
    from[(axis + 2) % 3] = (edge >> 1) & 1;
    for (int s = 0; s <= steps; ++s) {
      Eigen::Vector3d t = from;
      t[axis] = double(s) / steps;
      const std::optional<Eigen::Vector2d> pixel = camera.project(corner_min + t.cwiseProduct(box));
      if (!pixel) return whole;
      u0 = std::min(u0, pixel->x()), u1 = std::max(u1, pixel->x()), v0 = std::min(v0, pixel->y()), v1 = std::max(v1, pixel->y());
    }
  }
  constexpr double kMargin = 3;  // pixels
  const int x0 = std::clamp(int(std::floor(u0 - kMargin)), 0, camera.width), x1 = std::clamp(int(std::ceil(u1 + kMargin)), -1, camera.width - 1);
  const int y0 = std::clamp(int(std::floor(v0 - kMargin)), 0, camera.height), y1 = std::clamp(int(std::ceil(v1 + kMargin)), -1, camera.height - 1);
  if (x0 > x1 || y0 > y1) return {0, 0, 0, 0};
  return {static_cast<std::uint32_t>(x0), static_cast<std::uint32_t>(y0), static_cast<std::uint32_t>(x1 - x0 + 1),
          static_cast<std::uint32_t>(y1 - y0 + 1)};
}

}  // namespace

void VoxelCarver::configure(const std::vector<vision::Camera>& cameras, const CarveGrid& grid,
                            const std::vector<vision::BackgroundModel>* backgrounds) {
  if (cameras.empty()) throw Error("carve: no cameras");
  if (backgrounds && backgrounds->size() != cameras.size())
    throw Error(fmt::format("carve: {} background models for {} cameras", backgrounds->size(), cameras.size()));
  camera_models_ = cameras;
  cameras_.clear();
  background_.clear();
  std::uint32_t first_pixel = 0;
  for (std::size_t c = 0; c < cameras.size(); ++c) {
    const vision::Camera& camera = cameras[c];
    if (camera.width <= 0 || camera.height <= 0) throw Error(fmt::format("carve: camera {} has no image size", camera.name));
    cameras_.push_back(packCamera(camera, first_pixel));
    first_pixel += static_cast<std::uint32_t>(camera.width * camera.height);
    if (backgrounds) {
      const vision::BackgroundModel& model = (*backgrounds)[c];
      if (model.width() != camera.width || model.height() != camera.height)
        throw Error(fmt::format("carve: camera {} is {}x{} but its background model {}x{}", camera.name, camera.width,
                                camera.height, model.width(), model.height()));
      for (const vision::BackgroundPixel& p : model.pixels())
        background_.push_back({{p.mean[0], p.mean[1], p.mean[2], 0}, {p.inv_sigma[0], p.inv_sigma[1], p.inv_sigma[2], 0}});
    }
  }
  pixels_.assign(first_pixel, 0);
  params_ = {};
  params_.camera_count = static_cast<std::uint32_t>(cameras.size());
  params_.use_silhouettes = backgrounds ? 0u : 1u;
  if (backgrounds) {
    // One set of thresholds for all cameras: the strictest chroma threshold any camera's
    // training asked for (cameras of one rig share their noise).
    const vision::ForegroundThresholds& first = backgrounds->front().thresholds();
    params_.chroma_threshold = first.chroma;
    for (const auto& model : *backgrounds) params_.chroma_threshold = std::max(params_.chroma_threshold, model.thresholds().chroma);
    params_.darkest_shadow = first.darkest_shadow;
    params_.brightest = first.brightest;
  }
  params_.max_cells = kMaxCells;
  params_.max_voxels = kMaxVoxels;
  static_dirty_ = true;
  grid_ = {};
  grid_.coarse.setZero();  // no grid yet: setGrid below sets it
  setGrid(grid);
}

void VoxelCarver::setGrid(const CarveGrid& grid) {
  if (grid == grid_) return;
  grid_ = grid;
  std::uint32_t first_entry = 0;
  for (std::size_t c = 0; c < cameras_.size(); ++c) {
    cameras_[c].window = classifiedWindow(camera_models_[c], grid);
    cameras_[c].image.w = first_entry;
    first_entry += CARVE_TABLE_ENTRIES(cameras_[c].window.z, cameras_[c].window.w);
  }
  params_.origin_voxel = {static_cast<float>(grid.origin.x()), static_cast<float>(grid.origin.y()),
                          static_cast<float>(grid.origin.z()), static_cast<float>(grid.voxel)};
  params_.coarse_dims = {static_cast<std::uint32_t>(grid.coarse.x()), static_cast<std::uint32_t>(grid.coarse.y()),
                         static_cast<std::uint32_t>(grid.coarse.z()), static_cast<std::uint32_t>(grid.levels)};
  params_.coarse_offset_x = static_cast<std::uint32_t>(grid.first.x());
  params_.coarse_offset_y = static_cast<std::uint32_t>(grid.first.y());
  params_.coarse_offset_z = static_cast<std::uint32_t>(grid.first.z());
}

CarveResult VoxelCarver::carve(std::span<const cv::Mat> images, std::span<const cv::Mat> masks) {
  if (images.size() != cameras_.size()) throw Error(fmt::format("carve: {} images for {} cameras", images.size(), cameras_.size()));
  const bool silhouettes = params_.use_silhouettes != 0;
  if (silhouettes && masks.size() != cameras_.size())
    throw Error(fmt::format("carve: {} silhouettes for {} cameras", masks.size(), cameras_.size()));
  for (std::size_t c = 0; c < cameras_.size(); ++c) {
    const vision::Camera& camera = camera_models_[c];
    const cv::Mat& image = images[c];
    if (image.type() != CV_8UC3 || image.cols != camera.width || image.rows != camera.height)
      throw Error(fmt::format("carve: camera {} expects {}x{} colour images, got {}x{}", camera.name, camera.width,
                              camera.height, image.cols, image.rows));
    if (silhouettes && (masks[c].type() != CV_8UC1 || masks[c].size() != image.size()))
      throw Error(fmt::format("carve: camera {}'s silhouette is not a {}x{} grey image", camera.name, camera.width, camera.height));
    std::uint32_t* out = pixels_.data() + cameras_[c].image.x;
    for (int y = 0; y < image.rows; ++y) {
      const auto* row = image.ptr<cv::Vec3b>(y);
      const std::uint8_t* mask = silhouettes ? masks[c].ptr<std::uint8_t>(y) : nullptr;
      for (int x = 0; x < image.cols; ++x) {
        const std::uint32_t alpha = mask && mask[x] ? 255u : 0u;
        *out++ = row[x][0] | (row[x][1] << 8) | (row[x][2] << 16) | (alpha << 24);
      }
    }
  }
  return run();
}

void VoxelCarver::setInputs(const CarveParams& params, std::vector<CarveCamera> cameras, std::vector<std::uint32_t> pixels,
                            std::vector<BackgroundStats> background) {
  params_ = params;
  cameras_ = std::move(cameras);
  pixels_ = std::move(pixels);
  background_ = std::move(background);
  static_dirty_ = true;
}

void sortByCell(std::vector<Voxel>& voxels, std::vector<Voxel>& scratch) {
  // Least significant digit first, one cell axis (CARVE_AXIS_BITS) per pass: each pass is
  // stable, so after the z pass the order is (z, y, x). Measured on 11 659 voxels: 0.035 ms
  // against std::sort's 0.52 (a tenth of the whole carve).
  constexpr std::uint32_t kDigits = CARVE_AXIS_MASK + 1;
  std::array<std::array<std::uint32_t, kDigits>, 3> starts{};
  for (const Voxel& voxel : voxels)
    for (int axis = 0; axis < 3; ++axis) ++starts[axis][(voxel.cell >> (axis * CARVE_AXIS_BITS)) & CARVE_AXIS_MASK];
  for (auto& axis_starts : starts) {
    std::uint32_t sum = 0;
    for (std::uint32_t& start : axis_starts) sum += std::exchange(start, sum);
  }
  scratch.resize(voxels.size());
  for (int axis = 0; axis < 3; ++axis) {
    for (const Voxel& voxel : voxels) scratch[starts[axis][(voxel.cell >> (axis * CARVE_AXIS_BITS)) & CARVE_AXIS_MASK]++] = voxel;
    voxels.swap(scratch);
  }
}

CarveResult VoxelCarver::run() {
  upload(static_dirty_);
  static_dirty_ = false;
  CarveResult result = evaluate();
  sortByCell(result.voxels, sort_scratch_);
  return result;
}

std::unique_ptr<VoxelCarver> createVoxelCarver(const gpu::Backend& backend) {
  if (backend.isVulkan()) return std::make_unique<CarveVulkan>(backend.context());
  return std::make_unique<CarveCpu>();
}

void writePly(const std::filesystem::path& path, const CarveGrid& grid, std::span<const Voxel> voxels) {
  std::ofstream out(path, std::ios::binary);
  if (!out) throw Error(fmt::format("{}: cannot write", path.string()));
  out << "ply\nformat binary_little_endian 1.0\ncomment pirouette visual hull, voxel " << grid.voxel << " m, world Z up\n"
      << "element vertex " << voxels.size() << "\nproperty float x\nproperty float y\nproperty float z\n"
      << "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
  for (const Voxel& voxel : voxels) {
    const Eigen::Vector3f p = grid.centre(voxel.cell).cast<float>();
    const std::uint8_t rgb[3] = {static_cast<std::uint8_t>(voxel.colour & 255), static_cast<std::uint8_t>((voxel.colour >> 8) & 255),
                                 static_cast<std::uint8_t>((voxel.colour >> 16) & 255)};
    out.write(reinterpret_cast<const char*>(p.data()), 3 * sizeof(float));
    out.write(reinterpret_cast<const char*>(rgb), 3);
  }
  if (!out) throw Error(fmt::format("{}: write failed", path.string()));
}

}  // namespace pirouette::carve
