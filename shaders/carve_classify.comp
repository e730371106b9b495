#version 450
// The carve's first two dispatches (pipelines/carve/carve_layout.h): the pixels of every camera's
// window classified as foreground or background into its row counts (CARVE_MODE_CLASSIFY), then
// the row counts summed down the columns into its summed-area table (CARVE_MODE_SUM_COLUMNS).
// Apart from the levels' shaders because lavapipe runs a small shader's invocations faster: in
// one shader with the levels they took 0.93 and 0.50 ms, alone 0.75 and 0.23.
// pipelines/carve/carve_cpu.cc's buildTables is the same classification on the CPU.
#extension GL_GOOGLE_include_directive : require

#include "pipelines/carve/carve_layout.h"

layout(local_size_x = CARVE_GROUP_SIZE) in;

layout(std430, binding = CARVE_BINDING_CAMERAS) readonly buffer Cameras { CarveCamera cameras[]; };
layout(std430, binding = CARVE_BINDING_PIXELS) readonly buffer Pixels { uint pixels[]; };
layout(std430, binding = CARVE_BINDING_BACKGROUND) readonly buffer Background { BackgroundStats background[]; };
layout(std430, binding = CARVE_BINDING_COUNTS) writeonly buffer Counts { uint counts[]; };
layout(std430, binding = CARVE_BINDING_ROW_COUNTS) buffer RowCounts { uint row_counts[]; };
layout(push_constant) uniform Push { CarveParams params; };

bool foreground(uint index) {
  const uint pixel = pixels[index];
  if (params.use_silhouettes != 0u) return (pixel >> 24) > 127u;
  const vec3 colour = vec3(float(pixel & 255u), float((pixel >> 8) & 255u), float((pixel >> 16) & 255u));
  const vec3 mean = background[index].mean.xyz, inv_sigma = background[index].inv_sigma.xyz;
  const vec3 e = mean * inv_sigma;
  // Summed in channel order, as the CPU reference does, so both round alike.
  const float numerator = colour.x * inv_sigma.x * e.x + colour.y * inv_sigma.y * e.y + colour.z * inv_sigma.z * e.z;
  const float denominator = e.x * e.x + e.y * e.y + e.z * e.z;
  const float alpha = denominator > 1e-6 ? numerator / denominator : 1.0;
  const vec3 d = (colour - alpha * mean) * inv_sigma;
  const float chroma2 = d.x * d.x + d.y * d.y + d.z * d.z;
  return chroma2 > params.chroma_threshold * params.chroma_threshold || alpha < params.darkest_shadow ||
         alpha > params.brightest;
}

// One window row of one camera (gl_WorkGroupID.y): its pixels classified left to right into the
// row counts, entry (row + 1, column + 1) the count of foreground pixels in columns 0..column of
// the row, entry (row + 1, 0) zero.
void classifyRow() {
  const CarveCamera camera = cameras[gl_WorkGroupID.y];
  const uint row = gl_GlobalInvocationID.x;
  if (row >= camera.window.w) return;
  uint pixel = camera.image.x + (camera.window.y + row) * camera.image.y + camera.window.x;
  uint entry = camera.image.w + (row + 1u) * (camera.window.z + 1u);
  row_counts[entry] = 0u;
  uint count = 0u;
  for (uint column = 0u; column < camera.window.z; ++column) {
    count += foreground(pixel++) ? 1u : 0u;
    row_counts[++entry] = count;
  }
}

// One table column of one camera (gl_WorkGroupID.y), after classifyRow: the row counts summed
// top to bottom, so entry (row, column) of the summed-area table counts the first `row` rows of
// the first `column` columns; entry (0, column) zero (the tables move when the grid does).
void sumColumn() {
  const CarveCamera camera = cameras[gl_WorkGroupID.y];
  const uint column = gl_GlobalInvocationID.x;
  if (column > camera.window.z) return;
  const uint stride = camera.window.z + 1u;
  uint entry = camera.image.w + column;
  counts[entry] = 0u;
  uint sum = 0u;
  for (uint row = 0u; row < camera.window.w; ++row) {
    entry += stride;
    sum += row_counts[entry];
    counts[entry] = sum;
  }
}

void main() {
  if (params.mode == CARVE_MODE_CLASSIFY) classifyRow();
  if (params.mode == CARVE_MODE_SUM_COLUMNS) sumColumn();
}
