// The blob_em shaders' shared pieces: a blob in the whitened form the E-step evaluates, and the
// empty partial sum.
#ifndef PIROUETTE_SHADERS_COMMON_BLOB_EM_GLSL
#define PIROUETTE_SHADERS_COMMON_BLOB_EM_GLSL

struct Evaluator {
  vec4 mean_log_coef;  // μ, ln π − ½ ln|Σ| − ½ ln|Λ| − 3 ln 2π
  vec3 shape_diag;     // whitening U of Σ: U00, U11, U22
  vec3 shape_low;      // U10, U20, U21
  vec3 colour_mean;
  vec3 colour_diag;
  vec3 colour_low;
};

Evaluator evaluatorOf(EmBlob b) {
  return Evaluator(b.mean_log_coef, b.shape_whiten_diag.xyz, b.shape_whiten_off.xyz, b.colour_mean.xyz,
                   b.colour_whiten_diag.xyz, b.colour_whiten_off.xyz);
}

EmPartial zeroPartial() { return EmPartial(vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0)); }

vec3 lowerTimes(vec3 diag, vec3 low, vec3 v) {
  return vec3(diag.x * v.x, low.x * v.x + diag.y * v.y, low.y * v.x + low.z * v.y + diag.z * v.z);
}

// ln π_j N(x; μ, Σ) N(c; ν, Λ): both Mahalanobis terms as sums of squares of whitened offsets.
float logTerm(Evaluator b, vec3 x, vec3 c) {
  const vec3 y = lowerTimes(b.shape_diag, b.shape_low, x - b.mean_log_coef.xyz);
  const vec3 z = lowerTimes(b.colour_diag, b.colour_low, c - b.colour_mean);
  return b.mean_log_coef.w - 0.5 * (dot(y, y) + dot(z, z));
}

#endif
