// BIH traversal (Wächter & Keller 2006, section 2.3), without recursion.
//
// A template, included once per hierarchy level with different parameters, as the seed
// instantiated a C++ template: before including, define
//   BIH_TRAVERSE  the function's name,
//   BIH_LEAF      a function void(uint first, uint count, TraceRay ray, float tmin, uint context,
//                 inout Hit hit) that tests a leaf's primitives and shrinks hit.t.
// Mirrors src/bih/traverse.rs step for step, so the CPU reference visits the same nodes.

#ifndef STRAHL_BIH_SPLIT
#define STRAHL_BIH_SPLIT

// An inner node's split of the ray interval [lo, hi] by its planes, given the ray's origin and
// reciprocal direction on the node's axis: whether the right child is the near one, the near
// child's exit near_hi and the far child's entry far_lo (the near child's interval is
// [lo, near_hi], the far child's [far_lo, hi]). Both traversals (this one and
// bih_traverse_wide.glsl) and glsl/trace_persistent.comp split with it; src/bih/traverse.rs
// `split` is its CPU twin. It takes the axis's components, not the vectors and the axis: with
// the vectors as parameters (and the component picked inside) the H200's driver gave the trace
// kernel 96 registers instead of 64 and it traced 5-39% slower (docs/results/h200-persistent).
void bih_split(float left_max, float right_min, float origin_a, float inv_dir_a, float lo, float hi,
               out bool right_near, out float near_hi, out float far_lo) {
    float tl = (left_max - origin_a) * inv_dir_a;
    float tr = (right_min - origin_a) * inv_dir_a;
    // The sign of 1/d, not of d, decides which child is near: d = -0 gives 1/d = -inf.
    bool positive = inv_dir_a >= 0.0;
    right_near = !positive;
    float t_near_plane = positive ? tl : tr;
    float t_far_plane = positive ? tr : tl;
    if (SLAB_MARGIN) {
        // Ize 2013: grow the near child's exit, shrink the far child's entry. One product each,
        // scaled as for a positive distance: lo >= 0 (every ray's tmin is, Renderer::trace checks
        // it), so a plane at a negative distance is behind the interval, and near_ok and far_lo
        // come out the same however it is scaled (src/bih/traverse.rs `split` says why).
        t_near_plane *= 1.0 + SLAB_MARGIN_VALUE;
        t_far_plane *= 1.0 - SLAB_MARGIN_VALUE;
    }
    // 0 * inf = NaN when the origin lies on a plane with d = 0: the NaN-safe forms then
    // leave the interval unclipped (conservative), whatever the driver's FMin does.
    near_hi = nan_safe_min(hi, t_near_plane);
    far_lo = nan_safe_max(lo, t_far_plane);
}

#endif


void BIH_TRAVERSE(uint root, vec3 bmin, vec3 bmax, TraceRay ray, float tmin, uint context, inout Hit hit) {
    vec3 origin = ray.origin;
    vec3 inv_dir = ray.inv_dir;
    float tnear, tfar;
    if (!clip_box(bmin, bmax, origin, inv_dir, tmin, hit.t, tnear, tfar)) {
        return;
    }
    // A stack entry per level is enough: at most one far child is pushed per inner node on the path.
    // Three arrays, not one of vector entries as glsl/trace_persistent.comp keeps: with vector
    // entries this kernel traced the 1M room's camera batch 2.6% slower on the NVIDIA H100 and
    // the seed scenes 0.1-2.8% (docs/results/h100-stack-entries).
    uint stack_node[MAX_DEPTH];
    float stack_near[MAX_DEPTH];
    float stack_far[MAX_DEPTH];
    uint sp = 0;
    uint node_index = root;
    // "While-while" (Aila & Laine 2009, section 3): the inner loop walks inner nodes until this
    // lane holds a leaf, and only then are leaves tested, so the lanes of a subgroup run their
    // triangle (or instance) tests together instead of one at a time while the others wait on a
    // node. Each lane visits the same nodes in the same order as before (and as
    // src/bih/traverse.rs does): only when the lanes wait for each other changes. Their
    // speculative variant (a lane's first leaf postponed until every lane holds one, by a
    // subgroup vote per step) traced 1.7-7.6x slower in every form tried on the NVIDIA H200:
    // the vote and the postponed leaf's state took the kernel from 64 registers to 123-168
    // (docs/results/h200-speculative).
    bool pop_next = false;
    for (;;) {
        BihNode node;
        for (;;) {
            if (pop_next) {
                // Pop the nearest pending subtree that can still hold a closer hit.
                pop_next = false;
                bool found = false;
                while (sp > 0u) {
                    sp--;
                    if (stack_near[sp] <= hit.t) {
                        node_index = stack_node[sp];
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
            node = load_node(node_index);
            hit.work++;
            div_node();
            uint axis = node.header & 3u;
            if (axis == 3u) {
                break;
            }
            uint left = node.header >> 2;  // absolute: nodes of all BIHs share one buffer
            bool right_near;
            float near_hi, far_lo;
            bih_split(node.left_max, node.right_min, origin[axis], inv_dir[axis], tnear, tfar, right_near, near_hi, far_lo);
            uint near_child = right_near ? left + 1u : left;
            uint far_child = right_near ? left : left + 1u;
            bool near_ok = tnear <= near_hi;
            bool far_ok = far_lo <= tfar;
            // tfar <= hit.t holds from every clip and pop to the next leaf (hit.t changes only
            // there), and near_hi <= tfar: a child's interval needs no clamp to hit.t here.
            if (near_ok && far_ok) {
                stack_node[sp] = far_child;
                stack_near[sp] = far_lo;
                stack_far[sp] = tfar;
                sp++;
                node_index = near_child;
                tfar = near_hi;
            } else if (near_ok) {
                node_index = near_child;
                tfar = near_hi;
            } else if (far_ok) {
                node_index = far_child;
                tnear = far_lo;
            } else {
                pop_next = true;
            }
        }
        BIH_LEAF(floatBitsToUint(node.left_max), node.header >> 2, ray, tmin, context, hit);
        if (hit.done) {
            return;
        }
        pop_next = true;
    }
}
