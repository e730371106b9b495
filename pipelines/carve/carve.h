#pragma once
// The carve pass: a frame's camera images → the hierarchical colour visual hull (voxels with
// colour), on Vulkan (carve_vulkan) or the CPU reference (carve_cpu). Both read the same
// packed inputs (carve_layout.h), so they see the same float numbers.
#include <filesystem>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "core/timer.h"
#include "gpu/backend.h"
#include "pipelines/carve/carve_layout.h"
#include "vision/background.h"
#include "vision/camera.h"
#include "vision/capture_volume.h"

namespace pirouette::carve {

// The voxel grid over a capture volume: finest voxels of `voxel` metres, grouped into coarse
// cells 2^levels voxels a side, where the hierarchy starts.
struct CarveGrid {
  Eigen::Vector3d origin = Eigen::Vector3d::Zero();
  double voxel = 0.02;
  int levels = 3;
  Eigen::Vector3i coarse = Eigen::Vector3i::Ones();
  // A box of a bigger grid: its first coarse cell there (origin is the bigger grid's). Cells
  // count from the box's corner; their positions are the bigger grid's to the bit.
  Eigen::Vector3i first = Eigen::Vector3i::Zero();

  bool operator==(const CarveGrid&) const = default;
  double coarseSize() const { return voxel * (1 << levels); }

  // Coarse cells of about 16 cm; throws Error when the volume needs more than 1024 voxels
  // along an axis (the cell encoding's limit) or the voxel size is absurd.
  static CarveGrid fit(const vision::CaptureVolume& volume, double voxel);
  Eigen::Vector3d centre(std::uint32_t cell) const;  // of a finest-level cell
};

struct CarveResult {
  std::vector<Voxel> voxels;  // sorted by cell
  bool overflow = false;      // the cell lists or the voxel buffer ran out (result incomplete)
  std::vector<std::string> dark_cameras;  // HullCarver (observe.h): cameras that saw nothing this frame
};

class VoxelCarver {
 public:
  virtual ~VoxelCarver() = default;
  virtual std::string name() const = 0;

  // Once per sequence: the cameras, the grid and one background model per camera — or none,
  // when every frame comes with given silhouettes. (The background statistics are uploaded once
  // after this, not per frame.)
  void configure(const std::vector<vision::Camera>& cameras, const CarveGrid& grid,
                 const std::vector<vision::BackgroundModel>* backgrounds);
  // Another grid for the frames from now on (a capture volume that follows the subject), keeping
  // the cameras and background models: cheap, and nothing when the grid is the current one.
  void setGrid(const CarveGrid& grid);
  const CarveGrid& grid() const { return grid_; }
  // One frame: a CV_8UC3 image per camera, and in silhouette mode a CV_8UC1 mask per camera.
  CarveResult carve(std::span<const cv::Mat> images, std::span<const cv::Mat> masks = {});
  virtual std::vector<StageTiming> timings() const { return {}; }

  // The packed inputs (for the parity test and the bench, which feed both backends alike;
  // setInputs replaces all of them: configure again before setGrid).
  const CarveParams& params() const { return params_; }
  const std::vector<CarveCamera>& cameras() const { return cameras_; }
  const std::vector<std::uint32_t>& pixels() const { return pixels_; }
  const std::vector<BackgroundStats>& background() const { return background_; }
  void setInputs(const CarveParams& params, std::vector<CarveCamera> cameras, std::vector<std::uint32_t> pixels,
                 std::vector<BackgroundStats> background);
  CarveResult run();  // on the current inputs

 protected:
  virtual void upload(bool static_inputs_changed) = 0;
  virtual CarveResult evaluate() = 0;

  CarveParams params_{};
  std::vector<CarveCamera> cameras_;
  std::vector<std::uint32_t> pixels_;
  std::vector<BackgroundStats> background_;
  std::vector<vision::Camera> camera_models_;
  CarveGrid grid_;
  bool static_dirty_ = true;
  std::vector<Voxel> sort_scratch_;  // run()'s, kept so the sort seldom allocates
};

// Voxels in increasing cell order (a radix sort; cells are unique, and anything beyond the
// 30 bits of a finest cell is ignored). `scratch` is working space.
void sortByCell(std::vector<Voxel>& voxels, std::vector<Voxel>& scratch);

std::unique_ptr<VoxelCarver> createVoxelCarver(const gpu::Backend& backend);

// Buffer capacities (cells per list, voxels): 1 M each, ~16 MB of voxels.
inline constexpr std::uint32_t kMaxCells = 1u << 20;
inline constexpr std::uint32_t kMaxVoxels = 1u << 20;

// The voxels as a coloured PLY point cloud (binary little-endian; MeshLab, CloudCompare and
// Blender open it).
void writePly(const std::filesystem::path& path, const CarveGrid& grid, std::span<const Voxel> voxels);

}  // namespace pirouette::carve
