#version 460
// Radix sort, after an odd number of digit passes: copies the pairs from the ping-pong buffers
// back into the caller's buffers. A compute copy rather than vkCmdCopyBuffer so that the sort's
// last writes are shader writes, which is what the caller's barrier after `record` expects.
#extension GL_GOOGLE_include_directive : require
#include "sort_common.glsl"

layout(set = 0, binding = 0) readonly buffer KeysIn { uint keys_in[]; };
layout(set = 0, binding = 1) readonly buffer ValuesIn { uint values_in[]; };
layout(set = 0, binding = 2) writeonly buffer KeysOut { uint keys_out[]; };
layout(set = 0, binding = 3) writeonly buffer ValuesOut { uint values_out[]; };

void main() {
    uint start = gl_WorkGroupID.x * gl_WorkGroupSize.x * uint(SORT_ITEMS);
    uint count = sort_count();
    [[unroll]] for (int r = 0; r < SORT_ITEMS; ++r) {
        uint i = start + uint(r) * gl_WorkGroupSize.x + gl_LocalInvocationIndex;
        if (i < count) {
            keys_out[i] = keys_in[i];
            values_out[i] = values_in[i];
        }
    }
}
