#version 460
// Wavefront connect pass: the any-hit test of every queued shadow ray; an unoccluded one adds
// its next-event contribution to its path (glsl/wavefront.glsl). Each path has at most one
// shadow ray per bounce, so no two invocations touch the same radiance.
#extension GL_GOOGLE_include_directive : require
#include "wavefront.glsl"

layout(local_size_x = LIMIT_GROUP_1D) in;

void main() {
    uint i = wf_index();
    if (i < wf_counts[WF_SHADOW]) {
        uint p = wf_shadow_queue[i];
        GpuRay r = wf_shadow_rays[p];
        if (!occluded(r.origin, r.direction, r.tmax)) {
            wf_radiance[p] += wf_shadow_contribution[p];
        }
    }
    count_rays();
}
