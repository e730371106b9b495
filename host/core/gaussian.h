#pragma once
// 3-D Gaussians and the closed-form KL divergence the likelihood is built on (paper §5.4).
//
// Direction: everything here computes D_KL(f‖g) = ∫ f ln(f/g), the direction of paper eq. 4–6
// (F = the particle's model blobs, G = the observed blobs):
//
//   D_KL(f‖g) = ½ [ ln(|Σg|/|Σf|) − d + tr(Σg⁻¹ Σf) + (μg − μf)ᵀ Σg⁻¹ (μg − μf) ].
//
// Paper eq. 7 as printed has Σf⁻¹ in the trace and the Mahalanobis term and ln|Σf|/|Σg|, which
// is D_KL(g‖f); we do not use it. A convenient consequence of our direction: only the observed
// blobs are inverted, and they are shared by all particles of a frame.
//
// Numerics: with Σg = L Lᵀ (Cholesky) and the whitening matrix U = L⁻¹, Σg⁻¹ = UᵀU, so
//   (μg − μf)ᵀ Σg⁻¹ (μg − μf) = ‖U (μg − μf)‖²   and   tr(Σg⁻¹ Σf) = ‖U Lf‖²_F
// for any square root Lf of Σf. Both are sums of squares: no cancellation, which matters in
// float32 on the device (an explicit Σg⁻¹ loses ~cond(Σg)·ε there).
#include <span>

#include <Eigen/Core>

#include "core/random.h"

namespace pirouette {

struct Gaussian3 {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  Eigen::Matrix3d cov = Eigen::Matrix3d::Identity();
};

// A Gaussian in whitened form: what the KL needs of its second argument.
struct WhitenedGaussian3 {
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  Eigen::Matrix3d whitening = Eigen::Matrix3d::Identity();  // U = L⁻¹, lower-triangular
  double log_det_cov = 0.0;                                  // ln|Σ|
};

// A weighted mixture component; mixtures with fixed correspondences are spans of these.
struct Blob {
  Gaussian3 shape;
  double weight = 1.0;
};

bool isSymmetricPositiveDefinite(const Eigen::Matrix3d& cov);

// Throws Error when cov is not symmetric positive definite.
WhitenedGaussian3 whiten(const Gaussian3& g);
double logDeterminant(const Eigen::Matrix3d& spd);

double klDivergence(const Gaussian3& f, const WhitenedGaussian3& g);
double klDivergence(const Gaussian3& f, const Gaussian3& g);

// Paper eq. 6: Σ_i α_i (D_KL(f_i‖g_i) + ln(α_i/β_i)), with f_i ↔ g_i in order. Components of
// zero weight contribute nothing (0·ln 0 = 0). Weights are used as given, not renormalised.
double matchedMixtureKl(std::span<const Blob> model, std::span<const Blob> observed);

double logDensity(const Gaussian3& g, const Eigen::Vector3d& x);
double logDensity(std::span<const Blob> mixture, const Eigen::Vector3d& x);
Eigen::Vector3d sample(const Gaussian3& g, Rng& rng);

// A random covariance R·diag(σ²)·Rᵀ with σ uniform in [min_sd, max_sd] and R a uniformly
// random rotation; used to make test, demo and benchmark inputs.
Eigen::Matrix3d randomCovariance(Rng& rng, double min_sd, double max_sd);

}  // namespace pirouette
