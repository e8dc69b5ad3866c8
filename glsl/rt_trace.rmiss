#version 460
// A miss: GpuHit's NONE triangle and instance (the ray generation shader restores t = tmax).
#extension GL_EXT_ray_tracing : require
#extension GL_GOOGLE_include_directive : require
#include "layout.glsl"
#include "rt_trace.glsl"

layout(location = 0) rayPayloadInEXT RtPayload payload;

void main() {
    payload.triangle = LIMIT_NONE;
    payload.instance = LIMIT_NONE;
}
