// Speculative while-while BIH traversal (Aila & Laine 2009, section 3; `--bih-traversal
// speculative`, the SPECULATIVE specialization constant).
//
// A template like bih_traverse.glsl: before including, define
//   BIH_TRAVERSE_SPECULATIVE  the function's name,
//   BIH_LEAF                  as for bih_traverse.glsl.
// Include it after bih_traverse.glsl, whose bih_split it uses.
//
// The while-while's inner loop ends for a lane at its first leaf, and the lane then waits for the
// subgroup's slowest. Here that first leaf is postponed: the lane pops on and keeps walking inner
// nodes, and the subgroup leaves the node loop together, by a vote, once every lane still
// walking holds a leaf. A lane that reaches a second leaf or runs out of nodes waits inside the
// loop: no lane leaves it alone, so the subgroup enters the leaf tests together. (The first
// form of this kernel let lanes break out on their own, as the while-while does; on the NVIDIA
// H200 it traced 3.1-7.6x slower than the while-while: docs/results/h200-speculative.)
//
// Leaves are tested in the while-while's order, but nodes are popped before a postponed leaf
// has shortened hit.t, so a ray may visit nodes the while-while culls: the same hits, at least
// the same work per ray (tests/speculative.rs checks both).

void BIH_TRAVERSE_SPECULATIVE(uint root, vec3 bmin, vec3 bmax, TraceRay ray, float tmin, uint context, inout Hit hit) {
    vec3 origin = ray.origin;
    vec3 inv_dir = ray.inv_dir;
    float tnear, tfar;
    if (!clip_box(bmin, bmax, origin, inv_dir, tmin, hit.t, tnear, tfar)) {
        return;
    }
    uint stack_node[MAX_DEPTH];
    float stack_near[MAX_DEPTH];
    float stack_far[MAX_DEPTH];
    uint sp = 0;
    uint node_index = root;
    bool pop_next = false;
    bool postponed = false;
    uint postponed_first = 0u;
    uint postponed_count = 0u;
    for (;;) {
        BihNode node;
        bool at_leaf = false;    // holds a second leaf: waits for the vote
        bool exhausted = false;  // nothing left to pop: waits for the vote
        for (;;) {
            if (!at_leaf && !exhausted) {
                bool step = true;
                if (pop_next) {
                    pop_next = false;
                    step = false;
                    while (sp > 0u) {
                        sp--;
                        if (stack_near[sp] <= hit.t) {
                            node_index = stack_node[sp];
                            tnear = stack_near[sp];
                            tfar = min(stack_far[sp], hit.t);
                            step = true;
                            break;
                        }
                    }
                    exhausted = !step;
                }
                if (step) {
                    node = load_node(node_index);
                    hit.work++;
                    div_node();
                    uint axis = node.header & 3u;
                    if (axis == 3u) {
                        if (postponed) {
                            at_leaf = true;
                        } else {
                            postponed = true;
                            postponed_first = floatBitsToUint(node.left_max);
                            postponed_count = node.header >> 2;
                            pop_next = true;
                        }
                    } else {
                        uint left = node.header >> 2;
                        bool right_near;
                        float near_hi, far_lo;
                        bih_split(node.left_max, node.right_min, origin[axis], inv_dir[axis], tnear, tfar, right_near, near_hi, far_lo);
                        uint near_child = right_near ? left + 1u : left;
                        uint far_child = right_near ? left : left + 1u;
                        bool near_ok = tnear <= near_hi;
                        bool far_ok = far_lo <= tfar;
                        if (near_ok && far_ok) {
                            stack_node[sp] = far_child;
                            stack_near[sp] = far_lo;
                            stack_far[sp] = tfar;
                            sp++;
                            node_index = near_child;
                            tfar = min(near_hi, hit.t);
                        } else if (near_ok) {
                            node_index = near_child;
                            tfar = min(near_hi, hit.t);
                        } else if (far_ok) {
                            node_index = far_child;
                            tnear = far_lo;
                            tfar = min(tfar, hit.t);
                        } else {
                            pop_next = true;
                        }
                    }
                }
            }
            // On for as long as some lane still walks without a leaf.
            if (!subgroupAny(!at_leaf && !exhausted && !postponed)) {
                break;
            }
        }
        // One leaf test per lane and round, at one call site: two sites inlined BIH_LEAF twice
        // (the object level's holds a whole face-level walk), and that kernel took 168 registers
        // against the while-while's 64 on the NVIDIA H200 and traced 2.1-2.7x slower; a loop
        // over the two leaves here crashed that driver's compiler. So a second leaf the lane
        // holds is postponed in turn: the next round tests it first, before any other leaf.
        if (postponed) {
            BIH_LEAF(postponed_first, postponed_count, ray, tmin, context, hit);
            if (hit.done) {
                return;
            }
        }
        postponed = at_leaf;
        postponed_first = floatBitsToUint(node.left_max);
        postponed_count = node.header >> 2;
        pop_next = pop_next || at_leaf;
        if (exhausted) {
            return;
        }
    }
}
