// D_KL(f‖g) between a model blob and a whitened observed blob, and the blob's term of eq. 6.
// Same formula as host/core/gaussian.h: sums of squares only, so float32 loses nothing to
// cancellation however elongated the blobs are.
#ifndef PIROUETTE_SHADERS_COMMON_KL_GLSL
#define PIROUETTE_SHADERS_COMMON_KL_GLSL

// Lower-triangular 3×3 as two vec3: diag = (m00, m11, m22), low = (m10, m20, m21).
struct Lower3 {
  vec3 diag;
  vec3 low;
};

// Cholesky factor L of the SPD matrix with diagonal `d` and upper part `u` = (a01, a02, a12),
// and ln|A| = ln of the product of the pivots (the squared diagonal of L).
Lower3 cholesky(vec3 d, vec3 u, out float log_det) {
  const float p0 = d.x;
  const float r0 = inversesqrt(p0);
  const float l10 = u.x * r0;
  const float l20 = u.y * r0;
  const float p1 = d.y - l10 * l10;
  const float r1 = inversesqrt(p1);
  const float l21 = (u.z - l20 * l10) * r1;
  const float p2 = d.z - l20 * l20 - l21 * l21;
  log_det = log(p0 * p1 * p2);
  return Lower3(vec3(p0 * r0, p1 * r1, sqrt(p2)), vec3(l10, l20, l21));
}

// ‖A·B‖²_F for lower-triangular A, B.
float productSquaredNorm(Lower3 a, Lower3 b) {
  const float m00 = a.diag.x * b.diag.x;
  const float m10 = a.low.x * b.diag.x + a.diag.y * b.low.x;
  const float m11 = a.diag.y * b.diag.y;
  const float m20 = a.low.y * b.diag.x + a.low.z * b.low.x + a.diag.z * b.low.y;
  const float m21 = a.low.z * b.diag.y + a.diag.z * b.low.z;
  const float m22 = a.diag.z * b.diag.z;
  return m00 * m00 + m10 * m10 + m11 * m11 + m20 * m20 + m21 * m21 + m22 * m22;
}

vec3 lowerTimes(Lower3 a, vec3 v) {
  return vec3(a.diag.x * v.x, a.low.x * v.x + a.diag.y * v.y, a.low.y * v.x + a.low.z * v.y + a.diag.z * v.z);
}

float klGaussian(ModelBlob f, ObservedBlob g) {
  float log_det_f;
  const Lower3 l_f = cholesky(f.cov_diag.xyz, f.cov_off.xyz, log_det_f);
  const Lower3 u_g = Lower3(g.whitening_diag.xyz, g.whitening_off.xyz);
  const vec3 whitened_diff = lowerTimes(u_g, g.mean_log_weight.xyz - f.mean_weight.xyz);
  const float trace = productSquaredNorm(u_g, l_f);
  const float mahalanobis = dot(whitened_diff, whitened_diff);
  return 0.5 * (g.whitening_diag.w - log_det_f - 3.0 + trace + mahalanobis);
}

// α (D_KL(f‖g) + ln α − ln β); a blob of zero weight contributes nothing.
float matchedBlobTerm(ModelBlob f, ObservedBlob g) {
  const float alpha = f.mean_weight.w;
  if (alpha == 0.0) return 0.0;
  return alpha * (klGaussian(f, g) + log(alpha) - g.mean_log_weight.w);
}

#endif
