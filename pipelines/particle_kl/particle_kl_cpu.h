#pragma once
#include <vector>

#include "pipelines/particle_kl/particle_kl.h"

namespace pirouette::particle_kl {

// The reference: each packed blob is widened to double and evaluated with the closed form of
// core/gaussian.h; particles are spread over the CPU threads.
class ParticleKlCpu final : public ParticleKl {
 public:
  void resize(uint32_t particles, uint32_t blobs) override;
  std::span<ModelBlob> modelBlobs() override { return model_; }
  std::span<ObservedBlob> observedBlobs() override { return observed_; }
  std::span<const float> run() override;
  std::span<float> poses() override { return poses_; }
  std::span<const float> runPosed() override;
  std::string name() const override { return "cpu"; }
  std::vector<StageTiming> timings() const override { return timings_; }

 private:
  void allocateBody() override;
  std::span<KinematicSegment> segments() override { return segments_; }
  std::span<SegmentBlob> segmentBlobs() override { return segment_blobs_; }

  std::vector<ModelBlob> model_;
  std::vector<float> poses_;
  std::vector<KinematicSegment> segments_;
  std::vector<SegmentBlob> segment_blobs_;
  std::vector<ObservedBlob> observed_;
  std::vector<float> divergence_;
  std::vector<StageTiming> timings_;
};

// D_KL(F‖G) of one particle from packed inputs, in double: the value the shader must match.
// `model` holds the blobs of all `particle_count` particles in device order.
double referenceDivergence(std::span<const ModelBlob> model, uint32_t particle, uint32_t particle_count,
                           std::span<const ObservedBlob> observed);
// The posed batch's D_KL(F‖G) of one pose (pose_size floats), in double: forward kinematics of
// the packed segments, the packed blobs placed in their frames, the closed form of
// core/gaussian.h.
double referencePosedDivergence(std::span<const float> pose, std::span<const KinematicSegment> segments,
                                std::span<const SegmentBlob> blobs, std::span<const ObservedBlob> observed);

}  // namespace pirouette::particle_kl
