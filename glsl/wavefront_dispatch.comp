#version 460
// Wavefront: turns queue counts into indirect dispatch arguments, so later passes are sized by
// counts that never leave the GPU (glsl/wavefront.glsl). One invocation.
//   mode 0, before extend: the next queue becomes this bounce's queue; the append counters reset.
//   mode 1, before connect: the shadow queue's count sizes the connect pass.
#extension GL_GOOGLE_include_directive : require
#include "wavefront.glsl"

layout(local_size_x = 1) in;

void write_args(uint at, uint count) {
    uint groups = (count + LIMIT_GROUP_1D - 1u) / LIMIT_GROUP_1D;
    uint rows = (groups + WF_ROW_GROUPS - 1u) / WF_ROW_GROUPS;
    wf_counts[at] = min(groups, WF_ROW_GROUPS);
    wf_counts[at + 1u] = rows;
    wf_counts[at + 2u] = 1u;
}

void main() {
    if (push.mode == 0u) {
        uint n = wf_counts[WF_NEXT];
        wf_counts[WF_QUEUE] = n;
        wf_counts[WF_NEXT] = 0u;
        wf_counts[WF_SHADOW] = 0u;
        write_args(WF_EXTEND_ARGS, n);
    } else {
        write_args(WF_CONNECT_ARGS, wf_counts[WF_SHADOW]);
    }
}
