// BIH traversal over wide records (`WideBihNode`: two levels of the binary tree per record, so
// one fetch decides up to four grandchildren; src/bih/wide.rs builds them).
//
// A template like bih_traverse.glsl: before including, define
//   BIH_TRAVERSE_WIDE  the function's name,
//   BIH_LEAF           as for bih_traverse.glsl.
// Include it after bih_traverse.glsl, whose bih_split it uses. Mirrors src/bih/wide.rs
// `traverse_wide` step for step: the same intervals as the binary traversal, from the same
// operations, so the same leaves are entered in the same order.

#ifndef STRAHL_BIH_TRAVERSE_WIDE_SPLIT
#define STRAHL_BIH_TRAVERSE_WIDE_SPLIT

// A record's split of [lo, hi] on `axis`: bih_split (bih_traverse.glsl), or for WIDE_NO_SPLIT
// (no plane) the whole interval on both sides, the left side first.
void wide_split(uint axis, float left_max, float right_min, vec3 origin, vec3 inv_dir, float lo, float hi,
                out bool right_near, out float near_lo, out float near_hi, out float far_lo, out float far_hi) {
    bool split = axis != WIDE_NO_SPLIT;
    bool right;
    float clipped_hi, clipped_lo;
    uint a = min(axis, 2u);  // no out-of-range component read for WIDE_NO_SPLIT
    bih_split(left_max, right_min, origin[a], inv_dir[a], lo, hi, right, clipped_hi, clipped_lo);
    right_near = split && right;
    near_lo = lo;
    near_hi = split ? clipped_hi : hi;
    far_lo = split ? clipped_lo : lo;
    far_hi = hi;
}

#endif

void BIH_TRAVERSE_WIDE(uint root, vec3 bmin, vec3 bmax, TraceRay ray, float tmin, uint context, inout Hit hit) {
    vec3 origin = ray.origin;
    vec3 inv_dir = ray.inv_dir;
    float tnear, tfar;
    if (!clip_box(bmin, bmax, origin, inv_dir, tmin, hit.t, tnear, tfar)) {
        return;
    }
    // src/bih/wide.rs `stack_entries`: at most three slots pushed per record on the path.
    const uint STACK = 3u * ((MAX_DEPTH + 1u) / 2u) + 3u;
    uint stack_child[STACK];
    uint stack_count[STACK];
    float stack_near[STACK];
    float stack_far[STACK];
    uint sp = 0;
    // What this lane holds: a record (count WIDE_INNER) or a leaf (first primitive, count).
    uint child = root;
    uint count = WIDE_INNER;
    bool pop_next = false;
    for (;;) {
        // While-while (Aila & Laine 2009), as in bih_traverse.glsl: records until a leaf.
        for (;;) {
            if (pop_next) {
                pop_next = false;
                bool found = false;
                while (sp > 0u) {
                    sp--;
                    if (stack_near[sp] <= hit.t) {
                        child = stack_child[sp];
                        count = stack_count[sp];
                        tnear = stack_near[sp];
                        tfar = min(stack_far[sp], hit.t);
                        found = true;
                        break;
                    }
                }
                if (!found) {
                    return;
                }
            }
            if (count != WIDE_INNER) {
                break;
            }
            WideBihNode node = wide_nodes[child];
            hit.work++;
            div_node();
            bool top_right_near;
            float h0_lo, h0_hi, h1_lo, h1_hi;
            wide_split(node.axes & 3u, node.top_left_max, node.top_right_min, origin, inv_dir, tnear, tfar,
                       top_right_near, h0_lo, h0_hi, h1_lo, h1_hi);
            // The near half's two sides, then the far half's: the binary traversal's order.
            uint near_half = top_right_near ? 1u : 0u;
            uint far_half = 1u - near_half;
            bool swap0, swap1;
            float lo0, hi0, lo1, hi1, lo2, hi2, lo3, hi3;
            wide_split((node.axes >> (2u + 2u * near_half)) & 3u,
                       top_right_near ? node.right_left_max : node.left_left_max,
                       top_right_near ? node.right_right_min : node.left_right_min,
                       origin, inv_dir, h0_lo, h0_hi, swap0, lo0, hi0, lo1, hi1);
            wide_split((node.axes >> (2u + 2u * far_half)) & 3u,
                       top_right_near ? node.left_left_max : node.right_left_max,
                       top_right_near ? node.left_right_min : node.right_right_min,
                       origin, inv_dir, h1_lo, h1_hi, swap1, lo2, hi2, lo3, hi3);
            uint s0 = 2u * near_half + (swap0 ? 1u : 0u);
            uint s1 = 2u * near_half + (swap0 ? 0u : 1u);
            uint s2 = 2u * far_half + (swap1 ? 1u : 0u);
            uint s3 = 2u * far_half + (swap1 ? 0u : 1u);
            // From the last to the first: each valid slot pushes the one held before it, so the
            // first valid slot is entered and the others pop in order (empty leaves skipped).
            bool held = false;
            uint next_child = 0u, next_count = 0u;
            float next_lo = 0.0, next_hi = 0.0;
#define WIDE_TAKE(S, LO, HI) {                                                   \
                uint c_ = (node.counts >> (8u * (S))) & 0xffu;                   \
                if ((LO) <= (HI) && c_ != 0u) {                                  \
                    if (held) {                                                  \
                        stack_child[sp] = next_child;                            \
                        stack_count[sp] = next_count;                            \
                        stack_near[sp] = next_lo;                                \
                        stack_far[sp] = next_hi;                                 \
                        sp++;                                                    \
                    }                                                            \
                    held = true;                                                 \
                    next_child = node.children[S];                               \
                    next_count = c_;                                             \
                    next_lo = (LO);                                              \
                    next_hi = (HI);                                              \
                }                                                                \
            }
            WIDE_TAKE(s3, lo3, hi3)
            WIDE_TAKE(s2, lo2, hi2)
            WIDE_TAKE(s1, lo1, hi1)
            WIDE_TAKE(s0, lo0, hi0)
#undef WIDE_TAKE
            if (held) {
                child = next_child;
                count = next_count;
                tnear = next_lo;
                tfar = min(next_hi, hit.t);
            } else {
                pop_next = true;
            }
        }
        BIH_LEAF(child, count, ray, tmin, context, hit);
        if (hit.done) {
            return;
        }
        pop_next = true;
    }
}
