#version 460
// Wavefront shade pass: at each queued path's hit, emission (MIS), the next-event light sample
// (its shadow ray appended to the shadow queue) and the scattering step with Russian roulette
// (the survivor appended to the next queue: the compaction), all path.glsl's shared steps in the
// megakernel's order, so the pixel's random stream is consumed as trace_path consumes it.
#extension GL_GOOGLE_include_directive : require
#include "wavefront.glsl"

layout(local_size_x = LIMIT_GROUP_1D) in;

// A reassigning strategy (glsl/assign.glsl) sorts the next queue by these keys before extend;
// they are the radix sort's buffers (src/render/sort.rs).
layout(set = 0, binding = BINDING_ASSIGN_KEYS, scalar) writeonly buffer AssignKeys { uint assign_keys[]; };
layout(set = 0, binding = BINDING_ASSIGN_PERMUTATION, scalar) writeonly buffer AssignPermutation { uint assign_permutation[]; };

void main() {
    uint i = wf_index();
    uint p = 0u;
    bool shadow = false;   // a shadow ray to append
    bool survive = false;  // a next ray to append
    uint key = 0u;
    if (i < wf_counts[WF_QUEUE]) {
        p = wf_queued(i);
        uint depth;
        PathState s = wf_load(p, depth);
        vec3 radiance = wf_radiance[p];
        uint rng = wf_rng[p];
        WavefrontHit h = wf_hits[p];
        if (h.triangle == LIMIT_NONE) {
            radiance += escaped_radiance(s);
        } else {
            Hit hit = hit_init(h.t, false);
            hit.triangle = h.triangle;
            hit.instance = h.instance;
            hit.u = h.u;
            hit.v = h.v;
            Surface surf = surface_at(hit, s.origin, s.direction);
            radiance += emitted_radiance(s, surf, hit);
            if (depth < params.bounces) {
                ShadowRay ray;
                if (diffuse_vertex(surf) && sample_light(surf, rng, ray)) {
                    // The megakernel adds throughput * contribution where the ray is unoccluded;
                    // connect adds the same product after its any-hit test.
                    shadow = true;
                    wf_shadow_rays[p] = GpuRay(ray.origin, 0.0, ray.direction, ray.tmax);
                    wf_shadow_contribution[p] = s.throughput * ray.contribution;
                }
                uint step = scatter(surf, depth, s, rng);
                if (step == PATH_PROBE) {
                    radiance = vec3(uintBitsToFloat(0x7fc00000u));
                }
                survive = step == PATH_CONTINUE;
                if (survive) {
                    wf_store(p, s, depth + 1u);
                    if (ASSIGN != ASSIGN_TILES) {
                        // The key of the ray about to be cast, from glsl/assign.glsl's keys: its
                        // origin vertex stands in for the "first hit" and its direction for the
                        // "bounce" (so morton is Garanzha & Loop's ray hash of this very ray),
                        // vertices = surface interactions so far.
                        path_record = PathRecord(depth + 1u, hit.instance, hit.triangle, surf.position, normalize(s.direction), surf.position);
                        key = assign_key();
                    }
                }
            }
        }
        wf_radiance[p] = radiance;
        wf_rng[p] = rng;
    }
    uint k = wf_append(WF_SHADOW, shadow);
    if (shadow) {
        wf_shadow_queue[k] = p;
    }
    uint n = wf_append(WF_NEXT, survive);
    if (survive) {
        wf_queues[(1u - push.in_half) * wf_paths() + n] = p;
        if (ASSIGN != ASSIGN_TILES) {
            assign_keys[n] = key;
            assign_permutation[n] = p;
        }
    }
}
