#version 460
// Wavefront, last pass of a frame: each path's radiance into the accumulation buffer, exactly as
// render.comp accumulates its samples (same layout, non-finite samples counted in .w).
#extension GL_GOOGLE_include_directive : require
#include "wavefront.glsl"

layout(local_size_x = LIMIT_GROUP_1D) in;

layout(set = 0, binding = BINDING_ACCUMULATION, scalar) buffer Accumulation { vec4 accumulation[]; };

void main() {
    uint p = wf_index();
    if (p >= wf_paths()) {
        return;
    }
    vec3 radiance = wf_radiance[p];
    bool finite = !any(isnan(radiance)) && !any(isinf(radiance));
    vec4 sample_value = finite ? vec4(radiance, 0.0) : vec4(0.0, 0.0, 0.0, 1.0);
    accumulation[p] = push.frame == 0u ? sample_value : accumulation[p] + sample_value;
}
