#version 460
// Batch ray casting: the closest hit of each ray. Tests compare it with the CPU reference;
// benchmarks time it alone.
#extension GL_GOOGLE_include_directive : require
#include "scene_trace.glsl"

layout(local_size_x = LIMIT_GROUP_1D) in;

layout(set = 0, binding = BINDING_RAYS, scalar) readonly buffer Rays { GpuRay rays[]; };
layout(set = 0, binding = BINDING_HITS, scalar) writeonly buffer Hits { GpuHit hits[]; };

layout(push_constant) uniform Push { uint ray_count; uint any_hit; } push;

void main() {
    uint index = gl_GlobalInvocationID.x;
    if (index >= push.ray_count) {
        return;
    }
    GpuRay ray = rays[index];
    Hit hit = hit_init(ray.tmax, push.any_hit != 0u);
    trace_scene(ray.origin, ray.direction, ray.tmin, hit);
    hits[index] = GpuHit(hit.t, hit.triangle, hit.instance, hit.work);
    count_loops_cut();
}
