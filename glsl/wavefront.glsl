// The wavefront execution model (S. Laine, T. Karras, T. Aila, "Megakernels Considered Harmful:
// Wavefront Path Tracing on GPUs", HPG 2013): instead of one invocation following one path
// through every bounce (render.comp), each bounce runs as separate passes over a queue of live
// paths, so every pass executes one kind of work with coherent control flow:
//
//   generate  (once per frame)  camera rays of every pixel, queued in 2D-tile order
//   dispatch                    the queue's count → indirect workgroup counts
//   extend                      closest hit of every queued ray
//   shade                       emission, next-event estimation (→ shadow queue), scattering and
//                               Russian roulette (→ the next queue: the compaction)
//   dispatch, connect           any-hit test of every queued shadow ray, adding its contribution
//   [sort]                      a reassigning strategy orders the next queue by its keys
//   finish    (once per frame)  each path's radiance into the accumulation buffer
//
// Path state lives in structure-of-arrays buffers indexed by path, and path i is pixel i: each
// pixel owns its random stream, which the passes consume in the megakernel's order (the shading
// steps are path.glsl's, shared with trace_path), so a pixel's sample is the same path in both
// models and in every queue order. Queue counts never leave the GPU: the dispatch pass turns
// them into VkDispatchIndirectCommand arguments (src/render/wavefront.rs records the passes).
#ifndef STRAHL_WAVEFRONT_GLSL
#define STRAHL_WAVEFRONT_GLSL

#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require
#extension GL_KHR_shader_subgroup_arithmetic : require

#include "path.glsl"

layout(set = 0, binding = BINDING_WF_RAYS, scalar) buffer WfRays { GpuRay wf_rays[]; };
layout(set = 0, binding = BINDING_WF_THROUGHPUT, scalar) buffer WfThroughput { vec3 wf_throughput[]; };
layout(set = 0, binding = BINDING_WF_RADIANCE, scalar) buffer WfRadiance { vec3 wf_radiance[]; };
layout(set = 0, binding = BINDING_WF_RNG, scalar) buffer WfRng { uint wf_rng[]; };
layout(set = 0, binding = BINDING_WF_DEPTH, scalar) buffer WfDepth { uint wf_depth[]; };
layout(set = 0, binding = BINDING_WF_MIS_PDF, scalar) buffer WfMisPdf { float wf_mis_pdf[]; };
layout(set = 0, binding = BINDING_WF_HITS, scalar) buffer WfHits { WavefrontHit wf_hits[]; };
layout(set = 0, binding = BINDING_WF_QUEUES, scalar) buffer WfQueues { uint wf_queues[]; };
layout(set = 0, binding = BINDING_WF_SHADOW_RAYS, scalar) buffer WfShadowRays { GpuRay wf_shadow_rays[]; };
layout(set = 0, binding = BINDING_WF_SHADOW_CONTRIBUTION, scalar) buffer WfShadowContribution { vec3 wf_shadow_contribution[]; };
layout(set = 0, binding = BINDING_WF_SHADOW_QUEUE, scalar) buffer WfShadowQueue { uint wf_shadow_queue[]; };
layout(set = 0, binding = BINDING_WF_COUNTS, scalar) coherent buffer WfCounts { uint wf_counts[]; };

// frame: the random stream's frame index; in_half: which half of BINDING_WF_QUEUES this bounce
// reads (shade appends to the other); mode: the dispatch pass's job.
layout(push_constant) uniform Push { uint frame; uint in_half; uint mode; } push;

uint wf_paths() {
    return params.width * params.height;
}

// The invocation's index in a one-dimensional dispatch of LIMIT_GROUP_1D-wide workgroups laid
// out in rows of at most WF_ROW_GROUPS (maxComputeWorkGroupCount[0] is only 65535 on some devices).
uint wf_index() {
    return (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * LIMIT_GROUP_1D + gl_LocalInvocationIndex;
}

// Entry i of the queue this bounce reads.
uint wf_queued(uint i) {
    return wf_queues[push.in_half * wf_paths() + i];
}

PathState wf_load(uint p, out uint depth) {
    GpuRay r = wf_rays[p];
    uint d = wf_depth[p];
    depth = d & ~WF_SPECULAR;
    return PathState(r.origin, r.direction, wf_throughput[p], (d & WF_SPECULAR) != 0u, wf_mis_pdf[p]);
}

void wf_store(uint p, PathState s, uint depth) {
    wf_rays[p] = GpuRay(s.origin, 0.0, s.direction, INFINITY);
    wf_throughput[p] = s.throughput;
    wf_depth[p] = depth | (s.specular ? WF_SPECULAR : 0u);
    wf_mis_pdf[p] = s.bsdf_pdf;
}

// Appends to the queue counted by word `counter`: the slot of this invocation's entry where
// `take`, with one atomic per subgroup (the warp-aggregated append Laine et al. use for their
// queues). Call it in uniform control flow: every active invocation must reach it.
uint wf_append(uint counter, bool take) {
    uvec4 ballot = subgroupBallot(take);
    uint n = subgroupBallotBitCount(ballot);
    uint base = 0u;
    if (subgroupElect() && n != 0u) {
        base = atomicAdd(wf_counts[counter], n);
    }
    return subgroupBroadcastFirst(base) + subgroupBallotExclusiveBitCount(ballot);
}

#endif
