#include "pipelines/blob_em/blob_em_vulkan.h"

#include <algorithm>
#include <cmath>

namespace pirouette::blob_em {
namespace {

uint32_t tilesFor(uint32_t voxels) { return (voxels + BLOB_EM_TILE_VOXELS - 1) / BLOB_EM_TILE_VOXELS; }
uint32_t hypothesisGroupsFor(uint32_t hypotheses) { return (hypotheses + BLOB_EM_HYPOTHESES_PER_GROUP - 1) / BLOB_EM_HYPOTHESES_PER_GROUP; }

EmParams paramsFor(const FitOptions& options, uint32_t voxels, uint32_t hypotheses, uint32_t blobs) {
  EmParams params{};
  params.voxel_count = voxels;
  params.hypothesis_count = hypotheses;
  params.blob_count = blobs;
  params.tile_count = tilesFor(voxels);
  params.use_outlier = options.outlier_weight > 0.0 ? 1u : 0u;
  params.outlier_log_term =
      params.use_outlier != 0u ? static_cast<float>(std::log(options.outlier_weight) + options.outlier_log_density) : 0.0f;
  params.shape_floor = static_cast<float>(options.voxel_size * options.voxel_size / 12.0);
  params.colour_floor = static_cast<float>(options.colour_floor * options.colour_floor);
  params.min_count = static_cast<float>(options.min_count);
  params.outlier_weight = static_cast<float>(options.outlier_weight);
  return params;
}

}  // namespace

BlobFitterVulkan::BlobFitterVulkan(std::shared_ptr<const gpu::Context> context)
    : context_(std::move(context)),
      expect_(*context_, {"blob_em_expect", BLOB_EM_BINDINGS, sizeof(EmParams)}),
      accumulate_(*context_, {"blob_em_accumulate", BLOB_EM_BINDINGS, sizeof(EmParams)}),
      update_(*context_, {"blob_em_update", BLOB_EM_BINDINGS, sizeof(EmParams)}),
      batch_(*context_) {
  resize(1, 1, 1);
  setVoxelCount(1);
  voxels()[0] = packVoxel(Eigen::Vector3d::Zero(), Eigen::Vector3d::Constant(0.5));
  ColourBlob blob;
  blob.weight = 1.0;
  initialBlob(0, 0) = packBlob(blob);
  run(FitOptions{});
}

void BlobFitterVulkan::allocate() {
  const std::size_t voxels = std::max<uint32_t>(max_voxels_, 1);
  const std::size_t blobs = std::size_t{hypotheses_} * blobs_;
  const std::size_t tiles = std::max<uint32_t>(tilesFor(max_voxels_), 1);
  buffers_.reset();  // release the old memory first: resizing may be large
  buffers_.emplace(Buffers{gpu::Buffer(*context_, voxels * sizeof(EmVoxel), gpu::BufferRole::kInput),
                           gpu::Buffer(*context_, 2 * blobs * sizeof(EmBlob), gpu::BufferRole::kReadback),
                           gpu::Buffer(*context_, voxels * hypotheses_ * sizeof(float), gpu::BufferRole::kReadback),
                           gpu::Buffer(*context_, tiles * blobs * sizeof(EmPartial), gpu::BufferRole::kInput)});
  for (gpu::ComputePipeline* pipeline : {&expect_, &accumulate_, &update_}) {
    pipeline->bind(BLOB_EM_BINDING_VOXELS, buffers_->voxels);
    pipeline->bind(BLOB_EM_BINDING_BLOBS, buffers_->blobs);
    pipeline->bind(BLOB_EM_BINDING_DENSITIES, buffers_->densities);
    pipeline->bind(BLOB_EM_BINDING_PARTIALS, buffers_->partials);
  }
}

std::span<EmVoxel> BlobFitterVulkan::voxels() { return buffers_->voxels.view<EmVoxel>(max_voxels_); }

// The first half of binding 1.
std::span<EmBlob> BlobFitterVulkan::initialBlobs() {
  return buffers_->blobs.view<EmBlob>(std::size_t{hypotheses_} * blobs_);
}

void BlobFitterVulkan::fit(const FitOptions& options) {
  record(options);
  batch_.submitAndWait();
  readResults(options.iterations);
}

void BlobFitterVulkan::record(const FitOptions& options) {
  const uint32_t tiles = tilesFor(voxel_count_), groups = hypothesisGroupsFor(fitted_hypotheses_);
  // With fewer hypotheses fitted than sized for, the fitted blobs follow those hypotheses'
  // initial ones (the layout of a pass sized for that many).
  const uint32_t fitted_offset = fitted_hypotheses_ * blobs_;
  EmParams params = paramsFor(options, voxel_count_, fitted_hypotheses_, blobs_);
  batch_.begin();
  batch_.beginStage("blob_em");
  for (uint32_t iteration = 0; iteration < options.iterations; ++iteration) {
    params.previous_offset = iteration == 0 ? 0 : fitted_offset;
    batch_.dispatch(expect_, gpu::CommandBatch::bytesOf(params), tiles, groups);
    batch_.barrier();
    batch_.dispatch(accumulate_, gpu::CommandBatch::bytesOf(params), tiles, groups);
    batch_.barrier();
    batch_.dispatch(update_, gpu::CommandBatch::bytesOf(params), fitted_hypotheses_);
    batch_.barrier();
  }
  params.previous_offset = options.iterations == 0 ? 0 : fitted_offset;
  batch_.dispatch(expect_, gpu::CommandBatch::bytesOf(params), tiles, groups);
  batch_.endStage();
}

// The fitted blobs (the initial ones after 0 iterations) and L, the voxels' w ln p added in double.
void BlobFitterVulkan::readResults(uint32_t iterations) {
  const std::size_t blobs = std::size_t{fitted_hypotheses_} * blobs_;
  const auto fitted = buffers_->blobs.view<EmBlob>(2 * blobs).subspan(iterations > 0 ? blobs : 0, blobs);
  const auto densities = buffers_->densities.view<float>(std::size_t{voxel_count_} * fitted_hypotheses_);
  for (uint32_t h = 0; h < fitted_hypotheses_; ++h) {
    HypothesisFit& fit = result_.hypotheses[h];
    for (uint32_t j = 0; j < blobs_; ++j) fit.blobs[j] = unpackBlob(fitted[BLOB_EM_BLOB_INDEX(std::size_t{h}, j, blobs_)]);
    fit.log_likelihood = 0.0;
  }
  const auto voxels = buffers_->voxels.view<EmVoxel>(voxel_count_);
  for (uint32_t i = 0; i < voxel_count_; ++i) {
    const double weight = voxels[i].position.w;
    for (uint32_t h = 0; h < fitted_hypotheses_; ++h)
      result_.hypotheses[h].log_likelihood += weight * densities[std::size_t{i} * fitted_hypotheses_ + h];
  }
}

}  // namespace pirouette::blob_em
