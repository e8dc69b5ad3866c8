// Divergence counters (issue 3): what the seed could only guess at, measured. Compiled in only
// when the DIVERGENCE specialization constant is on; off, every `if (DIVERGENCE)` folds away and
// the kernel is the one without counters.
//
// Per query slot (src/layout.rs, mod divergence): rays, BIH nodes entered, triangles tested, and
// SIMD utilisation — at every traversal-loop iteration one lane of the subgroup adds
// subgroupBallotBitCount(subgroupBallot(true)), the lanes executing that iteration, so
// ACTIVE_LANES / (ITERATIONS x subgroup size) is the fraction of SIMD lanes doing traversal work
// while the subgroup traverses. (Lanes of one subgroup in the same loop may be at different
// bounces; an iteration is booked to the slot of the lane that counts it.)
//
// Compiled with STRAHL_SHADER_CLOCK (the `*_CLOCK` modules, build.rs), the counters also add each
// query's subgroup-clock ticks (GL_ARB_shader_clock's clock2x32ARB, VK_KHR_shader_clock's
// shaderSubgroupClock) from div_begin_query to div_end_query: the latency of a query in the
// device's own clock, stalls and the other subgroups sharing the core included, which is what
// a reordering strategy has to shorten.
#ifndef STRAHL_DIVERGENCE_GLSL
#define STRAHL_DIVERGENCE_GLSL

#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_ballot : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_vote : require
#ifdef STRAHL_SHADER_CLOCK
#extension GL_ARB_shader_clock : require
#endif

#include "common.glsl"

layout(constant_id = SPEC_DIVERGENCE) const bool DIVERGENCE = false;

layout(set = 0, binding = BINDING_DIVERGENCE, scalar) buffer DivergenceBuffer { uint divergence[]; };

// This invocation's tallies for the query in flight, and how many closest-hit queries it has
// made (a path makes one per bounce, so this is the bounce index of the next one).
uint div_slot = 0u;
uint div_closest_queries = 0u;
uint div_nodes = 0u;
uint div_triangles = 0u;
uint div_iterations = 0u;
uint div_active_lanes = 0u;
uint div_clock_start = 0u;

// The low word of the subgroup clock: a query's ticks are the difference of two reads modulo
// 2^32, exact for any query shorter than 2^32 ticks (over a second at GPU clocks).
uint div_clock() {
#ifdef STRAHL_SHADER_CLOCK
    return clock2x32ARB().x;
#else
    return 0u;
#endif
}

void div_begin_query(bool any_hit) {
    if (DIVERGENCE) {
        if (any_hit) {
            div_slot = DIV_SHADOW_SLOT;
        } else {
            div_slot = min(div_closest_queries, DIV_SHADOW_SLOT - 1u);
            div_closest_queries++;
        }
        div_nodes = 0u;
        div_triangles = 0u;
        div_iterations = 0u;
        div_active_lanes = 0u;
        div_clock_start = div_clock();
    }
}

// One traversal-loop iteration (a node entered).
void div_node() {
    if (DIVERGENCE) {
        div_nodes++;
        uint lanes = subgroupBallotBitCount(subgroupBallot(true));
        if (subgroupElect()) {
            div_iterations++;
            div_active_lanes += lanes;
        }
    }
}

void div_triangle() {
    if (DIVERGENCE) {
        div_triangles++;
    }
}

// A 64-bit counter as two words: the carry goes to the high word when the low one wraps.
void div_add(uint slot, uint field, uint value) {
    if (value != 0u) {
        uint at = 1u + 2u * (slot * DIV_FIELDS + field);
        uint old = atomicAdd(divergence[at], value);
        if (old + value < old) {
            atomicAdd(divergence[at + 1u], 1u);
        }
    }
}

void div_add_all(uint slot, uint rays) {
    div_add(slot, DIV_RAYS, rays);
    div_add(slot, DIV_NODES, div_nodes);
    div_add(slot, DIV_TRIANGLES, div_triangles);
    div_add(slot, DIV_ITERATIONS, div_iterations);
    div_add(slot, DIV_ACTIVE_LANES, div_active_lanes);
}

// Books the finished query. Lanes that agree on the slot (the usual case) sum their tallies
// first, so a subgroup costs one atomic per field instead of one per lane.
void div_end_query() {
    if (DIVERGENCE) {
        // Each lane books its own ticks: a subgroup's sum could pass 2^32.
        div_add(div_slot, DIV_CYCLES, div_clock() - div_clock_start);
        if (subgroupAllEqual(div_slot)) {
            uint rays = subgroupAdd(1u);
            div_nodes = subgroupAdd(div_nodes);
            div_triangles = subgroupAdd(div_triangles);
            div_iterations = subgroupAdd(div_iterations);
            div_active_lanes = subgroupAdd(div_active_lanes);
            if (subgroupElect()) {
                atomicMax(divergence[DIV_SUBGROUP_SIZE], gl_SubgroupSize);
                div_add_all(div_slot, rays);
            }
        } else {
            atomicMax(divergence[DIV_SUBGROUP_SIZE], gl_SubgroupSize);
            div_add_all(div_slot, 1u);
        }
    }
}

#endif
