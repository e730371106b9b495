#include "pipelines/carve/carve_vulkan.h"

#include <algorithm>
#include <cstring>

namespace pirouette::carve {
namespace {

template <typename T>
void copyInto(gpu::Buffer& buffer, const std::vector<T>& values) {
  if (!values.empty()) std::memcpy(buffer.view<T>(values.size()).data(), values.data(), values.size() * sizeof(T));
}

}  // namespace

CarveVulkan::CarveVulkan(std::shared_ptr<const gpu::Context> context)
    : context_(std::move(context)), pipeline_(*context_, {"carve", CARVE_BINDINGS, sizeof(CarveParams)}), batch_(*context_) {
  // A one-camera, one-pixel, one-voxel carve in silhouette mode.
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
        gpu::Buffer(*context_, std::size_t{params_.max_voxels} * sizeof(Voxel), gpu::BufferRole::kReadback)});
    pipeline_.bind(CARVE_BINDING_CAMERAS, buffers_->cameras);
    pipeline_.bind(CARVE_BINDING_PIXELS, buffers_->pixels);
    pipeline_.bind(CARVE_BINDING_BACKGROUND, buffers_->background);
    pipeline_.bind(CARVE_BINDING_CELLS, buffers_->cells);
    pipeline_.bind(CARVE_BINDING_STATE, buffers_->state);
    pipeline_.bind(CARVE_BINDING_VOXELS, buffers_->voxels);
    copyInto(buffers_->cameras, cameras_);
    copyInto(buffers_->background, background_);
  }
  copyInto(buffers_->pixels, pixels_);
}

CarveResult CarveVulkan::evaluate() {
  buffers_->state.view<CarveState>(1)[0] = CarveState{};
  const std::uint32_t coarse = params_.coarse_dims.x * params_.coarse_dims.y * params_.coarse_dims.z;
  batch_.begin();
  batch_.beginStage("carve");
  CarveParams params = params_;
  params.mode = CARVE_MODE_TEST;
  params.level = 0;
  batch_.dispatch(pipeline_, gpu::CommandBatch::bytesOf(params), (coarse + CARVE_GROUP_SIZE - 1) / CARVE_GROUP_SIZE);
  for (std::uint32_t level = 1; level <= params_.coarse_dims.w; ++level) {
    batch_.barrier();
    params.mode = CARVE_MODE_PREPARE;
    params.level = level - 1;
    batch_.dispatch(pipeline_, gpu::CommandBatch::bytesOf(params), 1);
    batch_.barrier();
    params.mode = CARVE_MODE_TEST;
    params.level = level;
    batch_.dispatchIndirect(pipeline_, gpu::CommandBatch::bytesOf(params), buffers_->state, offsetof(CarveState, indirect));
  }
  batch_.endStage();
  batch_.submitAndWait();
  const CarveState state = buffers_->state.view<CarveState>(1)[0];
  CarveResult result;
  const std::uint32_t count = std::min(state.counts.z, params_.max_voxels);
  const auto voxels = buffers_->voxels.view<Voxel>(count);
  result.voxels.assign(voxels.begin(), voxels.end());
  result.overflow = state.counts.w != 0;
  return result;
}

}  // namespace pirouette::carve
