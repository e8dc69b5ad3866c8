#version 460
// The closest hit: t along the world-space ray (the driver, like strahl, transforms the ray
// into object space without normalising it), strahl's global triangle index and instance.
#extension GL_EXT_ray_tracing : require
#extension GL_GOOGLE_include_directive : require
#include "layout.glsl"
#include "rt_trace.glsl"

layout(set = 0, binding = RT_BINDING_FIRST_TRIANGLES, std430) readonly buffer FirstTriangles { uint first_triangles[]; };

layout(location = 0) rayPayloadInEXT RtPayload payload;

void main() {
    uint instance = uint(gl_InstanceCustomIndexEXT);
    payload.t = gl_HitTEXT;
    payload.triangle = first_triangles[instance] + uint(gl_PrimitiveID);
    payload.instance = instance;
}
