#include "pipelines/carve/carve_vulkan.h"

#include <algorithm>
#include <cstring>

#include <fmt/format.h>

#include "core/error.h"

namespace pirouette::carve {
namespace {

template <typename T>
void copyInto(gpu::Buffer& buffer, const std::vector<T>& values) {
  if (!values.empty()) std::memcpy(buffer.view<T>(values.size()).data(), values.data(), values.size() * sizeof(T));
}

}  // namespace

CarveVulkan::CarveVulkan(std::shared_ptr<const gpu::Context> context)
    : context_(std::move(context)),
      classify_pipeline_(*context_, {"carve_classify", CARVE_BINDINGS, sizeof(CarveParams)}),
      pipeline_(*context_, {"carve", CARVE_BINDINGS, sizeof(CarveParams)}),
      finest_pipeline_(*context_, {"carve_finest", CARVE_BINDINGS, sizeof(CarveParams)}),
      batch_(*context_) {
  // One-camera, one-pixel carves in silhouette mode: a 1 m voxel with no level above it (the
  // finest shader at level 0), then 0.5 m voxels below it (both level shaders).
  CarveParams params{};
  params.origin_voxel = {-0.5f, -0.5f, 0.5f, 1.0f};
  params.coarse_dims = {1, 1, 1, 0};
  params.camera_count = 1;
  params.use_silhouettes = 1;
  params.max_cells = kMaxCells;
  params.max_voxels = kMaxVoxels;
  CarveCamera camera{};
  camera.focal_centre = {1, 1, 0, 0};
  camera.row0 = {1, 0, 0, 0}, camera.row1 = {0, 1, 0, 0}, camera.row2 = {0, 0, 1, 0};
  camera.image = {0, 1, 1, 0};
  camera.window = {0, 0, 1, 1};
  setInputs(params, {camera}, {0xff000000u}, {});
  run();
  params.origin_voxel.w = 0.5f;
  params.coarse_dims.w = 1;
  setInputs(params, {camera}, {0xff000000u}, {});
  run();
}

void CarveVulkan::upload(bool static_inputs_changed) {
  if (static_inputs_changed || !buffers_ || buffers_->pixels.bytes() < pixels_.size() * sizeof(std::uint32_t)) {
    buffers_.reset();
    buffers_.emplace(Buffers{
        gpu::Buffer(*context_, cameras_.size() * sizeof(CarveCamera), gpu::BufferRole::kInput),
        gpu::Buffer(*context_, pixels_.size() * sizeof(std::uint32_t), gpu::BufferRole::kInput),
        gpu::Buffer(*context_, std::max<std::size_t>(background_.size(), 1) * sizeof(BackgroundStats), gpu::BufferRole::kInput),
        gpu::Buffer(*context_, 2 * std::size_t{params_.max_cells} * sizeof(std::uint32_t), gpu::BufferRole::kInput),
        gpu::Buffer(*context_, sizeof(CarveState), gpu::BufferRole::kReadback),
        gpu::Buffer(*context_, std::size_t{params_.max_voxels} * sizeof(Voxel), gpu::BufferRole::kReadback),
        std::nullopt, std::nullopt});
    // Both pipelines have the one layout of carve_layout.h (each shader reads only its part).
    for (gpu::ComputePipeline* pipeline : {&classify_pipeline_, &pipeline_, &finest_pipeline_}) {
      pipeline->bind(CARVE_BINDING_CAMERAS, buffers_->cameras);
      pipeline->bind(CARVE_BINDING_PIXELS, buffers_->pixels);
      pipeline->bind(CARVE_BINDING_BACKGROUND, buffers_->background);
      pipeline->bind(CARVE_BINDING_CELLS, buffers_->cells);
      pipeline->bind(CARVE_BINDING_STATE, buffers_->state);
      pipeline->bind(CARVE_BINDING_VOXELS, buffers_->voxels);
    }
    copyInto(buffers_->background, background_);
  }
  // The windows (and so the tables' size) change with the grid; the classify and column passes
  // write every entry the tests read, row 0 and column 0 included, so a grown table needs no
  // clearing.
  std::size_t entries = 1;
  for (const CarveCamera& camera : cameras_)
    entries = std::max<std::size_t>(entries, camera.image.w + CARVE_TABLE_ENTRIES(camera.window.z, camera.window.w));
  if (!buffers_->counts || buffers_->counts->bytes() < entries * sizeof(std::uint32_t)) {
    buffers_->counts.emplace(*context_, entries * sizeof(std::uint32_t), gpu::BufferRole::kInput);
    buffers_->row_counts.emplace(*context_, entries * sizeof(std::uint32_t), gpu::BufferRole::kInput);
    for (gpu::ComputePipeline* pipeline : {&classify_pipeline_, &pipeline_, &finest_pipeline_}) {
      pipeline->bind(CARVE_BINDING_COUNTS, *buffers_->counts);
      pipeline->bind(CARVE_BINDING_ROW_COUNTS, *buffers_->row_counts);
    }
  }
  copyInto(buffers_->cameras, cameras_);
  copyInto(buffers_->pixels, pixels_);
}

CarveResult CarveVulkan::evaluate() {
  const std::uint32_t levels = params_.coarse_dims.w;
  if (levels > CARVE_MAX_LEVELS) throw Error(fmt::format("carve: {} levels below the coarse one (at most {})", levels, CARVE_MAX_LEVELS));
  CarveState& initial = buffers_->state.view<CarveState>(1)[0];
  initial = CarveState{};
  for (CarveLevelState& level : initial.levels) level.groups_y = level.groups_z = 1;
  // Level 0: one invocation per block of 2 × 2 × 2 coarse cells.
  const std::uint32_t blocks = ((params_.coarse_dims.x + 1) / 2) * ((params_.coarse_dims.y + 1) / 2) * ((params_.coarse_dims.z + 1) / 2);
  std::uint32_t columns = 1, rows = 1;
  for (const CarveCamera& camera : cameras_) columns = std::max(columns, camera.window.z), rows = std::max(rows, camera.window.w);
  const auto groups = [](std::uint32_t n) { return (n + CARVE_GROUP_SIZE - 1) / CARVE_GROUP_SIZE; };
  // Each dispatch's own stage when timing each one (the barrier before a dispatch stays in the
  // stage before it).
  const auto next_stage = [&](const std::string& name) {
    if (!time_each_dispatch_) return;
    batch_.endStage();
    batch_.beginStage(name);
  };
  batch_.begin();
  batch_.beginStage(time_each_dispatch_ ? "classify" : "carve");
  CarveParams params = params_;
  params.mode = CARVE_MODE_CLASSIFY;
  batch_.dispatch(classify_pipeline_, gpu::CommandBatch::bytesOf(params), groups(rows), static_cast<std::uint32_t>(cameras_.size()));
  batch_.barrier();
  next_stage("sum columns");
  params.mode = CARVE_MODE_SUM_COLUMNS;
  batch_.dispatch(classify_pipeline_, gpu::CommandBatch::bytesOf(params), groups(columns + 1), static_cast<std::uint32_t>(cameras_.size()));
  params.mode = CARVE_MODE_TEST;
  for (std::uint32_t level = 0; level <= levels; ++level) {
    batch_.barrier();
    next_stage(fmt::format("level {}", level));
    params.level = level;
    gpu::ComputePipeline& level_pipeline = level == levels ? finest_pipeline_ : pipeline_;
    if (level == 0)
      batch_.dispatch(level_pipeline, gpu::CommandBatch::bytesOf(params), groups(blocks));
    else
      batch_.dispatchIndirect(level_pipeline, gpu::CommandBatch::bytesOf(params), buffers_->state,
                              offsetof(CarveState, levels) + (level - 1) * sizeof(CarveLevelState) + offsetof(CarveLevelState, groups_x));
  }
  batch_.endStage();
  batch_.submitAndWait();
  const CarveState state = buffers_->state.view<CarveState>(1)[0];
  CarveResult result;
  const std::uint32_t count = std::min(state.counts.x, params_.max_voxels);
  const auto voxels = buffers_->voxels.view<Voxel>(count);
  result.voxels.assign(voxels.begin(), voxels.end());
  result.overflow = state.counts.y != 0;
  return result;
}

}  // namespace pirouette::carve
