#version 460
// Radix sort, pass step 1 of 3: the digit histogram of each block (Merrill & Grimshaw 2011's
// "upsweep"), written digit-major, hist[digit * blocks + block], so that one exclusive scan of
// the whole array gives every (digit, block) its first output position (Harada & Howes 2011).
#extension GL_GOOGLE_include_directive : require
#include "sort_common.glsl"

layout(set = 0, binding = 0) readonly buffer KeysIn { uint keys_in[]; };
layout(set = 0, binding = 4) writeonly buffer Hist { uint hist[]; };

shared uint counts[SORT_RADIX];

void main() {
    uint tid = gl_LocalInvocationIndex;
    uint block = gl_WorkGroupID.x;
    for (uint d = tid; d < SORT_RADIX; d += gl_WorkGroupSize.x) {
        counts[d] = 0u;
    }
    barrier();
    uint start = block * gl_WorkGroupSize.x * uint(SORT_ITEMS);
    uint count = sort_count();
    [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
        // Strided by the workgroup size: coalesced loads; order does not matter for a count.
        uint i = start + uint(r) * gl_WorkGroupSize.x + tid;
        if (i < count) {
            atomicAdd(counts[digit_of(keys_in[i], pc.shift, pc.bits)], 1u);
        }
    }
    barrier();
    uint digits = 1u << pc.bits;
    for (uint d = tid; d < digits; d += gl_WorkGroupSize.x) {
        hist[d * pc.blocks + block] = counts[d];
    }
}
