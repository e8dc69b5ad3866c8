//! Front-to-back BIH traversal with an explicit stack (Wächter & Keller 2006, section 2).
//!
//! This is the CPU twin of the GLSL traversal: same order of operations, same comparisons, same
//! `min`/`max` argument order, so the reference renderer and the GPU visit the same nodes and find
//! the same hits. Change one, change the other.
//!
//! As in kd-tree traversal, the ray interval `[tnear, tfar]` is clipped at every inner node by the
//! two planes; unlike a kd-tree the children may overlap or leave a gap (W&K 2006 section 2), so
//! each child gets its own interval and either, both or neither may be entered.

use glam::Vec3;

use super::BihNode;
use crate::geometry::{intersect_triangle, Aabb, Ray, TriangleHit};
use crate::robust::{Robustness, SLAB_MARGIN};

/// What one traversal did, for statistics and tests.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TraversalStats {
    /// Nodes entered, inner and leaf.
    pub nodes_visited: u32,
    pub leaves_visited: u32,
    /// The most entries the traversal stack held at once (what the GPU's fixed array must hold).
    pub deepest_stack: u32,
}

#[derive(Clone, Copy, Default)]
struct Entry {
    node: u32,
    tnear: f32,
    tfar: f32,
}

/// Entries kept on the Rust stack; only trees deeper than this touch the heap.
const INLINE_ENTRIES: usize = 64;

/// The traversal stack. The GPU has a fixed array of `max_depth` entries; here the storage is
/// inline up to 64 entries and spills to a `Vec` beyond, so a tree built with a larger `max_depth`
/// (or, by a bug, deeper than promised) still traverses correctly instead of panicking.
struct Stack {
    inline: [Entry; INLINE_ENTRIES],
    spill: Vec<Entry>,
    len: usize,
    capacity: usize,
}

impl Stack {
    fn new(max_depth: u32) -> Stack {
        Stack { inline: [Entry::default(); INLINE_ENTRIES], spill: Vec::new(), len: 0, capacity: max_depth as usize }
    }

    fn push(&mut self, e: Entry) {
        // A tree of depth <= max_depth pushes at most one entry per inner node on the current
        // path, hence never more than max_depth; the GPU would overflow its array here.
        debug_assert!(self.len < self.capacity, "BIH traversal stack overflow: tree deeper than max_depth");
        if self.len < INLINE_ENTRIES {
            self.inline[self.len] = e;
        } else {
            self.spill.push(e);
        }
        self.len += 1;
    }

    fn pop(&mut self) -> Option<Entry> {
        if self.len == 0 {
            return None;
        }
        self.len -= 1;
        if self.len < INLINE_ENTRIES {
            Some(self.inline[self.len])
        } else {
            self.spill.pop()
        }
    }
}

/// Traverses the tree whose root is `nodes[root]` and whose root box is `bounds`, front to back.
///
/// `leaf(first, count, tmax)` is called for every leaf the ray reaches with the closest hit
/// distance so far (initially `ray.tmax`); it tests primitives `first .. first + count` and
/// returns the new closest distance. Subtrees starting beyond it are skipped. Returning anything
/// below `ray.tmin` (e.g. `f32::NEG_INFINITY`) ends the traversal, for any-hit queries.
///
/// `max_depth` is the tree's build parameter: the stack size the GPU has.
/// Uses the default (robust) slab margin; [`traverse_with`] takes it as an argument.
pub fn traverse(
    nodes: &[BihNode],
    root: u32,
    bounds: &Aabb,
    ray: &Ray,
    max_depth: u32,
    leaf: impl FnMut(u32, u32, f32) -> f32,
) -> TraversalStats {
    traverse_with(nodes, root, bounds, ray, max_depth, Robustness::default().slab_margin, leaf)
}

/// [`traverse`] with the slab margin chosen: with `margin`, the root box clip and every clip
/// plane distance are widened conservatively (Ize 2013, see `crate::robust::SLAB_MARGIN`): the
/// near child's exit grows, the far child's entry shrinks, so a rounding error in a plane
/// distance can never cull a child the ray really enters. `ray.tmin` must be at least 0 (as
/// Vulkan asks of a traced ray; the GPU's trace entry points check it): `split` relies on it.
pub fn traverse_with(
    nodes: &[BihNode],
    root: u32,
    bounds: &Aabb,
    ray: &Ray,
    max_depth: u32,
    margin: bool,
    mut leaf: impl FnMut(u32, u32, f32) -> f32,
) -> TraversalStats {
    let mut stats = TraversalStats::default();
    let Some((mut tnear, mut tfar)) = bounds.clip_with(ray, margin) else {
        return stats;
    };
    let origin = ray.origin;
    let inv = ray.direction.recip();
    let mut best = ray.tmax;
    let mut stack = Stack::new(max_depth);
    let mut node_index = root;

    loop {
        let node = nodes[node_index as usize];
        stats.nodes_visited += 1;

        let next = if node.is_leaf() {
            stats.leaves_visited += 1;
            best = leaf(node.first_primitive(), node.primitive_count(), best);
            None
        } else {
            let left = node.left_child();
            let (right_near, (near_lo, near_hi), (far_lo, far_hi)) = split(node.axis(), node.left_max, node.right_min, origin, inv, tnear, tfar, margin);
            let (near, far) = if right_near { (left + 1, left) } else { (left, left + 1) };
            let near_valid = near_lo <= near_hi;
            let far_valid = far_lo <= far_hi;
            if near_valid {
                if far_valid {
                    stack.push(Entry { node: far, tnear: far_lo, tfar: far_hi });
                    stats.deepest_stack = stats.deepest_stack.max(stack.len as u32);
                }
                Some((near, near_lo, near_hi))
            } else if far_valid {
                Some((far, far_lo, far_hi))
            } else {
                None
            }
        };

        match next {
            Some((n, lo, hi)) => {
                // No clamp to `best`: it changes only at leaves, after which the pop below
                // clamps, so tfar <= best already holds and hi <= tfar (the GPU's form too).
                node_index = n;
                tnear = lo;
                tfar = hi;
            }
            None => {
                // Pop the nearest pending subtree that can still hold a closer hit than `best`.
                loop {
                    match stack.pop() {
                        Some(e) if e.tnear <= best => {
                            node_index = e.node;
                            tnear = e.tnear;
                            tfar = e.tfar.min(best);
                            break;
                        }
                        Some(_) => continue,
                        None => return stats,
                    }
                }
            }
        }
    }
}

/// One inner node's split of the ray interval `[lo, hi]` by its planes `left_max` (the left
/// child's upper one) and `right_min` (the right child's lower one) on `axis`: whether the right
/// child is the near one, then the near child's interval and the far child's (either may be
/// empty: lo > hi). Both CPU traversals (this one and `super::wide`'s) split with it, in the
/// operations and order of the GLSL traversals' `bih_split`.
#[allow(clippy::too_many_arguments)]
pub(super) fn split(axis: u32, left_max: f32, right_min: f32, origin: Vec3, inv: Vec3, lo: f32, hi: f32, margin: bool) -> (bool, (f32, f32), (f32, f32)) {
    let a = axis as usize;
    // With a zero direction component and the origin exactly on a plane this is 0 * inf = NaN.
    // Every min/max below takes the plane distance as its second argument: Rust's f32::min/max
    // ignore a NaN and GLSL's min(x, y) = y < x ? y : x then returns x too, so a NaN plane leaves
    // the interval unclipped on both sides (conservative: the ray lies in the plane, on the
    // boundary of both children).
    let mut t_left = (left_max - origin[a]) * inv[a];
    let mut t_right = (right_min - origin[a]) * inv[a];
    // The sign of inv, not of the direction: a -0.0 component has inv = -inf and the ray then
    // travels (infinitely slowly) towards -axis, which is what the plane distances assume.
    let positive = inv[a] >= 0.0;
    if margin {
        // The near plane bounds the near child's exit (grow it), the far plane the far child's
        // entry (shrink it). NaN stays NaN and is ignored by min/max below. Each is scaled as a
        // positive distance is (widen_up and widen_down without their sign test, one product on
        // the GPU): the interval starts at lo >= 0 (a ray's tmin is never negative, Renderer::trace
        // checks it), and a plane at a negative distance, however scaled, stays negative, so the
        // near child's interval [lo, min(hi, t)] is empty and the far child's entry max(lo, t) is
        // lo either way: the same children with the same intervals as the exact widening.
        let (up, down) = (1.0 + SLAB_MARGIN, 1.0 - SLAB_MARGIN);
        if positive {
            t_left *= up;
            t_right *= down;
        } else {
            t_right *= up;
            t_left *= down;
        }
    }
    if positive {
        (false, (lo, hi.min(t_left)), (lo.max(t_right), hi))
    } else {
        (true, (lo, hi.min(t_right)), (lo.max(t_left), hi))
    }
}

/// Closest hit over triangles stored in BIH order (`tris[i]` is the primitive at position `i`).
///
/// Returns the BIH position of the hit triangle and the hit. Only strictly closer hits replace the
/// current one, so of two triangles at exactly the same distance the first tested wins.
pub fn closest_triangle(
    bih_nodes: &[BihNode],
    bounds: &Aabb,
    tris: &[[Vec3; 3]],
    ray: &Ray,
    max_depth: u32,
) -> Option<(u32, TriangleHit)> {
    let mut closest = None;
    traverse(bih_nodes, 0, bounds, ray, max_depth, |first, count, mut tmax| {
        for i in first..first + count {
            let [p0, p1, p2] = tris[i as usize];
            // intersect_triangle accepts only t < tmax, which is what makes ties keep the first.
            if let Some(hit) = intersect_triangle(ray, p0, p1, p2, tmax) {
                tmax = hit.t;
                closest = Some((i, hit));
            }
        }
        tmax
    });
    closest
}
