#version 450
// The carve's levels above the finest: shaders/common/carve_levels.glsl.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require

#define CARVE_FINEST 0
#include "shaders/common/carve_levels.glsl"
