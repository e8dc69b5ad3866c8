#version 460
// Wavefront extend pass: the closest hit of every queued path's ray (glsl/wavefront.glsl).
#extension GL_GOOGLE_include_directive : require
#include "wavefront.glsl"

layout(local_size_x = LIMIT_GROUP_1D) in;

void main() {
    uint i = wf_index();
    if (i < wf_counts[WF_QUEUE]) {
        uint p = wf_queued(i);
        GpuRay r = wf_rays[p];
        uint depth = wf_depth[p] & ~WF_SPECULAR;
        if (depth == 0u) {
            rays_camera++;
        } else {
            rays_bounce++;
        }
        // The divergence counters book a closest-hit query to the bounce of the path's query
        // count; here each invocation makes one query, at the path's depth.
        div_closest_queries = depth;
        Hit hit = hit_init(INFINITY, false);
        trace_scene(r.origin, r.direction, 0.0, hit);
        wf_hits[p] = WavefrontHit(hit.t, hit.triangle, hit.instance, hit.u, hit.v);
    }
    count_rays();
}
