#version 450
// The carve's finest level: shaders/common/carve_levels.glsl.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require

#define CARVE_FINEST 1
#include "shaders/common/carve_levels.glsl"
