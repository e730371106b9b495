#pragma once
// Behaviour synthesis by traversing the model (paper §4): per frame the cluster transition of
// eq. 2 — P(k'|X,q) ∝ N(X; μ_k', Σ_k')·P(k'|q), with P(k'|q) the stay probability for the
// current cluster and (1 − stay)·γ(q,k')/(1 − γ(q,k)) for the others — then, in the same
// cluster, the local dynamics of eq. 3 (ẋ += λ·dẋ, x += ẋ + λ·dx, (dx, dẋ) = √Σ·N(0, I));
// in a new cluster, X is re-sampled from it. Joint angles are kept inside their bounds.
#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "body/body_model.h"
#include "motion/motion_model.h"

namespace pirouette::motion {

struct SynthesisOptions {
  int frames = 900;
  double attenuation = 0.1;  // λ
  std::uint64_t seed = 1;
};

struct Synthesized {
  std::vector<Eigen::VectorXd> features;  // X per frame
  std::vector<int> clusters;              // the cluster each frame was generated in
};

Synthesized synthesize(const MotionModel& model, const body::BodyModel& body, const SynthesisOptions& options);

// Full pose vectors for `features`: the root standing still at the origin, feet on the floor
// in the rest pose.
std::vector<Eigen::VectorXd> posesFromFeatures(const body::BodyModel& body, const std::vector<Eigen::VectorXd>& features);

}  // namespace pirouette::motion
