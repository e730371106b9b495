// D_KL(f‖g) between a model blob and an observed blob in information form (see
// host/core/gaussian.h for the direction and the formula), and the blob's term of eq. 6.
#ifndef PIROUETTE_SHADERS_COMMON_KL_GLSL
#define PIROUETTE_SHADERS_COMMON_KL_GLSL

mat3 symmetricMat3(vec3 diag, vec3 off) {
  // off = (xy, xz, yz)
  return mat3(diag.x, off.x, off.y,
              off.x, diag.y, off.z,
              off.y, off.z, diag.z);
}

float klGaussian(ModelBlob f, ObservedBlob g) {
  const mat3 cov_f = symmetricMat3(f.cov_diag.xyz, f.cov_off.xyz);
  const mat3 precision_g = symmetricMat3(g.precision_diag.xyz, g.precision_off.xyz);
  const vec3 diff = g.mean_log_weight.xyz - f.mean_weight.xyz;
  // tr(A·B) for symmetric A, B is the sum of their element-wise product.
  const vec3 trace_rows = precision_g[0] * cov_f[0] + precision_g[1] * cov_f[1] + precision_g[2] * cov_f[2];
  const float trace = trace_rows.x + trace_rows.y + trace_rows.z;
  const float mahalanobis = dot(diff, precision_g * diff);
  const float log_det_f = log(determinant(cov_f));
  return 0.5 * (g.precision_diag.w - log_det_f - 3.0 + trace + mahalanobis);
}

// α (D_KL(f‖g) + ln α − ln β); a blob of zero weight contributes nothing.
float matchedBlobTerm(ModelBlob f, ObservedBlob g) {
  const float alpha = f.mean_weight.w;
  if (alpha == 0.0) return 0.0;
  return alpha * (klGaussian(f, g) + log(alpha) - g.mean_log_weight.w);
}

#endif
