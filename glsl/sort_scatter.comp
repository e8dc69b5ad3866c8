#version 460
// Radix sort, pass step 3 of 3: each block ranks its keys by digit, stably (rank_block in
// sort_common.glsl), stages the block in digit order in shared memory and writes it out; the
// digit runs then land contiguously in global memory (the coalescing trick of Merrill & Grimshaw
// 2011 and Harada & Howes 2011). Output position of the block's i-th sorted key with digit d:
//   (keys of smaller digits overall) + (keys of digit d in earlier blocks) + (i - digit_start[d]).
#extension GL_GOOGLE_include_directive : require
#define SORT_RANK
#include "sort_common.glsl"

layout(set = 0, binding = 0) readonly buffer KeysIn { uint keys_in[]; };
layout(set = 0, binding = 1) readonly buffer ValuesIn { uint values_in[]; };
layout(set = 0, binding = 2) writeonly buffer KeysOut { uint keys_out[]; };
layout(set = 0, binding = 3) writeonly buffer ValuesOut { uint values_out[]; };
layout(set = 0, binding = 4) readonly buffer Hist { uint hist[]; };
layout(set = 0, binding = 5) readonly buffer Totals { uint totals[]; };

shared uint global_base[SORT_RADIX];

void main() {
    uint tid = gl_LocalInvocationIndex;
    uint block = gl_WorkGroupID.x;
    uint n = block_keys();
    uint start = block * n;
    uint nvalid = block_valid(start, n);
    if (nvalid == 0u) {
        return;  // past the count: the whole workgroup leaves (uniform, before any barrier)
    }
    uint digits = 1u << pc.bits;

    // Where each digit's run of this block starts in the output.
    uint per = SORT_RADIX / gl_WorkGroupSize.x;
    uint d0 = tid * per;
    uint sum = 0u;
    for (uint k = 0u; k < per; ++k) {
        sum += d0 + k < digits ? totals[d0 + k] : 0u;
    }
    uint total;
    uint running = wg_exclusive_scan(sum, total);
    for (uint k = 0u; k < per; ++k) {
        uint d = d0 + k;
        global_base[d] = d < digits ? running + hist[d * pc.blocks + block] : 0u;
        running += d < digits ? totals[d] : 0u;
    }

    uint keys[SORT_ITEMS];
    uint pos[SORT_ITEMS];
    [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
        uint i = item_index(r);
        keys[r] = i < nvalid ? keys_in[start + i] : 0u;
    }
    rank_block(keys, nvalid, pc.shift, pc.bits, pos);

    [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
        uint i = item_index(r);
        if (i < nvalid) {
            smem[pos[r]] = keys[r];
            smem[n + pos[r]] = values_in[start + i];
        }
    }
    barrier();
    for (uint i = tid; i < nvalid; i += gl_WorkGroupSize.x) {
        uint key = smem[i];
        uint d = digit_of(key, pc.shift, pc.bits);
        uint dst = global_base[d] + i - digit_start[d];
        keys_out[dst] = key;
        values_out[dst] = smem[n + i];
    }
}
