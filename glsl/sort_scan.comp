#version 460
// Radix sort, pass step 2 of 3: one workgroup per digit scans that digit's row of block counts
// (hist[digit * blocks ...], exclusive, in place) and writes the row's total to totals[digit].
// The scatter kernel adds the exclusive scan of the 256 totals, which completes the digit-major
// scan of the whole histogram without a third level (Merrill & Grimshaw 2011's middle "spine"
// scan, split per digit so that 256 workgroups share the work instead of one).
#extension GL_GOOGLE_include_directive : require
#include "sort_common.glsl"

layout(set = 0, binding = 4) buffer Hist { uint hist[]; };
layout(set = 0, binding = 5) writeonly buffer Totals { uint totals[]; };

#define SCAN_ITEMS 4u

void main() {
    uint tid = gl_LocalInvocationIndex;
    uint row = gl_WorkGroupID.x * pc.blocks;
    uint carry = 0u;
    // Each round scans SCAN_ITEMS consecutive counts per invocation; few rounds even for 8M keys
    // (lavapipe ends shaders after 65535 loop iterations in all, so loops must stay short).
    for (uint base = 0u; base < pc.blocks; base += gl_WorkGroupSize.x * SCAN_ITEMS) {
        uint first = base + tid * SCAN_ITEMS;
        uint v[SCAN_ITEMS];
        uint sum = 0u;
        [[unroll]] for (uint k = 0u; k < SCAN_ITEMS; ++k) {
            v[k] = first + k < pc.blocks ? hist[row + first + k] : 0u;
            sum += v[k];
        }
        uint total;
        uint running = carry + wg_exclusive_scan(sum, total);
        [[unroll]] for (uint k = 0u; k < SCAN_ITEMS; ++k) {
            if (first + k < pc.blocks) {
                hist[row + first + k] = running;
            }
            running += v[k];
        }
        carry += total;
    }
    if (tid == 0u) {
        totals[gl_WorkGroupID.x] = carry;
    }
}
