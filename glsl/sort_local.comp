#version 460
// Local radix sort: sorts each block of (workgroup size x SORT_ITEMS) pairs on its own, in shared
// memory, in place: every digit pass is one rank_block (sort_common.glsl) and one trip through
// shared memory, with no global histogram or scan. Blocks keep their sets of pairs. This is the
// per-workgroup "local sort" step of Harada & Howes 2011 and Satish et al. 2009, offered alone for
// callers that only need coherence within a block (e.g. sorting rays by key per tile).
#extension GL_GOOGLE_include_directive : require
#define SORT_RANK
#include "sort_common.glsl"

layout(set = 0, binding = 0) buffer Keys { uint keys_io[]; };
layout(set = 0, binding = 1) buffer Values { uint values_io[]; };

void main() {
    uint n = block_keys();
    uint start = gl_WorkGroupID.x * n;
    uint nvalid = block_valid(start, n);
    if (nvalid == 0u) {
        return;  // past the count: the whole workgroup leaves (uniform, before any barrier)
    }

    uint keys[SORT_ITEMS];
    uint values[SORT_ITEMS];
    uint pos[SORT_ITEMS];
    [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
        uint i = item_index(r);
        keys[r] = i < nvalid ? keys_io[start + i] : 0u;
        values[r] = i < nvalid ? values_io[start + i] : 0u;
    }
    for (uint shift = 0u; shift < pc.bits; shift += SORT_DIGIT_BITS) {
        rank_block(keys, nvalid, shift, min(SORT_DIGIT_BITS, pc.bits - shift), pos);
        [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
            if (item_index(r) < nvalid) {
                smem[pos[r]] = keys[r];
                smem[n + pos[r]] = values[r];
            }
        }
        barrier();
        // Take the pairs back in the same (subgroup, round, lane) layout for the next pass.
        [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
            uint i = item_index(r);
            if (i < nvalid) {
                keys[r] = smem[i];
                values[r] = smem[n + i];
            }
        }
    }
    [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
        uint i = item_index(r);
        if (i < nvalid) {
            keys_io[start + i] = keys[r];
            values_io[start + i] = values[r];
        }
    }
}
