//! Wide records: two levels of the binary BIH in one [`WideBihNode`] (`--node-layout wide`).
//!
//! On the 1M-triangle room 77–84% of the traversal work is node visits, a chain of dependent
//! fetches down a tree 27 levels deep (docs/results/room-1m-work-lavapipe). A record holds an
//! inner node's split and both of its children's, so one fetch decides up to four grandchildren
//! and the chain is half as long: the 4-wide BVHs of Ylitie et al. 2017 (and of the driver's
//! own structure) without giving up the BIH's two planes per split. The tree is the same one:
//! [`traverse_wide`] computes, from the same planes with the same operations, the same
//! intervals as [`super::traverse_with`] and enters the same leaves in the same order, so hits
//! and images are bit for bit those of the binary layouts. It differs only in what it skips:
//! empty leaves (no primitive to test) and, where a leaf of more than [`wide::MAX_LEAF`]
//! primitives is split over a chain of records, a later part the closest hit has already passed.
//!
//! Measured on the NVIDIA H200 (docs/results/h200-wide-nodes) it is slower than the binary
//! layout all the same: the room's trace batches by 20–29%, renders by 24–56%. A record costs
//! three splits, the ordering of four slots and up to three four-word stack pushes, from a stack
//! of [`stack_entries`] entries per level; an option for work on that cost, not the default.
//!
//! This is the CPU twin of glsl/bih_traverse_wide.glsl: change one, change the other.

use super::{BihNode, TraversalStats};
use crate::geometry::{Aabb, Ray};
use crate::layout::{wide, WideBihNode};

/// What a slot or a record holds before it is encoded: a binary node, or a run of primitives
/// (a leaf too large for one slot, or the part of it a chain record has not placed yet).
#[derive(Clone, Copy)]
enum Part {
    Node(u32),
    Run { first: u32, count: u32 },
}

/// The records of the binary tree whose root is `nodes[root]` (child indices absolute in
/// `nodes`, as `SceneData` keeps them), for placing at `base` in a buffer shared by several
/// trees: its root is record `base`, and every record's children are absolute indices.
///
/// Every binary inner node at an even depth below the root becomes a record holding it and its
/// two children; their children (the grandchildren) fill the record's four slots in the order
/// left-left, left-right, right-left, right-right. A child that is a leaf keeps its leaf in the
/// first slot of its half and an empty leaf in the second, with no plane between them.
pub fn collapse(nodes: &[BihNode], root: u32, base: u32) -> Vec<WideBihNode> {
    let mut records = vec![WideBihNode::default()];
    let mut pending = vec![(0usize, Part::Node(root))];
    while let Some((at, part)) = pending.pop() {
        let mut slot = |part: Part, records: &mut Vec<WideBihNode>| -> (u32, u32) {
            match part {
                Part::Node(n) if nodes[n as usize].is_leaf() && nodes[n as usize].primitive_count() <= wide::MAX_LEAF => {
                    let leaf = nodes[n as usize];
                    (leaf.first_primitive(), leaf.primitive_count())
                }
                Part::Node(n) if nodes[n as usize].is_leaf() => {
                    let leaf = nodes[n as usize];
                    inner_slot(Part::Run { first: leaf.first_primitive(), count: leaf.primitive_count() }, records, &mut pending, base)
                }
                Part::Run { first, count } if count <= wide::MAX_LEAF => (first, count),
                _ => inner_slot(part, records, &mut pending, base),
            }
        };
        let record = match part {
            Part::Node(n) if !nodes[n as usize].is_leaf() => {
                let top = nodes[n as usize];
                let mut r = WideBihNode { top_left_max: top.left_max, top_right_min: top.right_min, ..Default::default() };
                let mut axes = top.axis();
                let mut slots = [(0u32, 0u32); 4];
                for (half, child) in [top.left_child(), top.right_child()].into_iter().enumerate() {
                    let c = nodes[child as usize];
                    let (axis, planes, pair) = if c.is_leaf() {
                        (wide::NO_SPLIT, (0.0, 0.0), [slot(Part::Node(child), &mut records), (0, 0)])
                    } else {
                        let pair = [slot(Part::Node(c.left_child()), &mut records), slot(Part::Node(c.right_child()), &mut records)];
                        (c.axis(), (c.left_max, c.right_min), pair)
                    };
                    axes |= axis << (2 + 2 * half);
                    if half == 0 {
                        (r.left_left_max, r.left_right_min) = planes;
                    } else {
                        (r.right_left_max, r.right_right_min) = planes;
                    }
                    slots[2 * half..2 * half + 2].copy_from_slice(&pair);
                }
                r.axes = axes;
                encode_slots(&mut r, slots);
                r
            }
            // A tree that is one leaf, or a leaf too large for a slot: a chain of records with
            // no planes, its primitives in order over the slots, the last slot continuing it.
            Part::Node(n) => chain(nodes[n as usize].first_primitive(), nodes[n as usize].primitive_count(), &mut records, &mut pending, base),
            Part::Run { first, count } => chain(first, count, &mut records, &mut pending, base),
        };
        records[at] = record;
    }
    records
}

/// Reserves a record for `part` (filled when `pending` reaches it); the slot names it.
fn inner_slot(part: Part, records: &mut Vec<WideBihNode>, pending: &mut Vec<(usize, Part)>, base: u32) -> (u32, u32) {
    let at = records.len();
    records.push(WideBihNode::default());
    pending.push((at, part));
    let index = base.checked_add(at as u32).filter(|&i| i <= super::MAX_PAYLOAD).expect("wide BIH record index does not fit 30 bits");
    (index, wide::INNER)
}

/// A record without planes holding primitives `first .. first + count` in its slots in order:
/// up to `MAX_LEAF` each, and, if more remain than four slots hold, the rest in a record that
/// the last slot names.
fn chain(first: u32, count: u32, records: &mut Vec<WideBihNode>, pending: &mut Vec<(usize, Part)>, base: u32) -> WideBihNode {
    let m = wide::MAX_LEAF;
    let mut slots = [(0u32, 0u32); 4];
    let mut placed = 0;
    for (k, s) in slots.iter_mut().enumerate() {
        let left = count - placed;
        if k == 3 && left > m {
            *s = inner_slot(Part::Run { first: first + placed, count: left }, records, pending, base);
            placed = count;
        } else {
            let take = left.min(m);
            *s = (first + placed, take);
            placed += take;
        }
    }
    let no_split = wide::NO_SPLIT;
    let mut r = WideBihNode { axes: no_split | no_split << 2 | no_split << 4, ..Default::default() };
    encode_slots(&mut r, slots);
    r
}

fn encode_slots(r: &mut WideBihNode, slots: [(u32, u32); 4]) {
    for (k, (child, count)) in slots.into_iter().enumerate() {
        r.children[k] = child;
        r.counts |= count << (8 * k);
    }
}

impl WideBihNode {
    /// Slot `k`'s child and count: a record index and [`wide::INNER`], or a leaf's first
    /// primitive and its primitive count.
    pub fn slot(&self, k: usize) -> (u32, u32) {
        (self.children[k], (self.counts >> (8 * k)) & 0xff)
    }
}

/// A record's split of `[lo, hi]`: [`super::traverse::split`], or for [`wide::NO_SPLIT`] (no
/// plane) the whole interval on both sides, the left side first.
#[allow(clippy::too_many_arguments)]
fn split(axis: u32, left_max: f32, right_min: f32, origin: glam::Vec3, inv: glam::Vec3, lo: f32, hi: f32, margin: bool) -> (bool, (f32, f32), (f32, f32)) {
    if axis == wide::NO_SPLIT {
        return (false, (lo, hi), (lo, hi));
    }
    super::traverse::split(axis, left_max, right_min, origin, inv, lo, hi, margin)
}

#[derive(Clone, Copy)]
struct Entry {
    child: u32,
    count: u32,
    tnear: f32,
    tfar: f32,
}

/// Traverses the records from `records[root]` front to back, as [`super::traverse_with`] does the
/// binary tree (the same `leaf` callback, the same `margin`): `nodes_visited` counts records
/// fetched, `leaves_visited` leaves tested (empty ones are skipped).
pub fn traverse_wide(
    records: &[WideBihNode],
    root: u32,
    bounds: &Aabb,
    ray: &Ray,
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
    let mut stack: Vec<Entry> = Vec::with_capacity(64);
    let (mut child, mut count) = (root, wide::INNER);
    loop {
        if count == wide::INNER {
            let r = &records[child as usize];
            stats.nodes_visited += 1;
            let (right_near, near_half, far_half) = split(r.axes & 3, r.top_left_max, r.top_right_min, origin, inv, tnear, tfar, margin);
            // The four grandchildren in the binary traversal's order: the near half's near and
            // far side, then the far half's.
            let mut order = [(0usize, 0.0f32, 0.0f32); 4];
            for (i, (half, (lo, hi))) in [(right_near as usize, near_half), (!right_near as usize, far_half)].into_iter().enumerate() {
                let (lm, rm) = if half == 0 { (r.left_left_max, r.left_right_min) } else { (r.right_left_max, r.right_right_min) };
                let (swap, near, far) = split((r.axes >> (2 + 2 * half)) & 3, lm, rm, origin, inv, lo, hi, margin);
                order[2 * i] = (2 * half + swap as usize, near.0, near.1);
                order[2 * i + 1] = (2 * half + !swap as usize, far.0, far.1);
            }
            // From the last to the first: each valid slot found pushes the one held before, so
            // the first valid slot is entered and the others are popped in order.
            let mut next: Option<Entry> = None;
            for &(k, lo, hi) in order.iter().rev() {
                let (c, n) = r.slot(k);
                if lo <= hi && n != 0 {
                    if let Some(e) = next.replace(Entry { child: c, count: n, tnear: lo, tfar: hi }) {
                        stack.push(e);
                        stats.deepest_stack = stats.deepest_stack.max(stack.len() as u32);
                    }
                }
            }
            if let Some(e) = next {
                (child, count, tnear, tfar) = (e.child, e.count, e.tnear, e.tfar.min(best));
                continue;
            }
        } else {
            stats.leaves_visited += 1;
            best = leaf(child, count, best);
        }
        // Pop the nearest pending slot that can still hold a closer hit than `best`.
        loop {
            match stack.pop() {
                Some(e) if e.tnear <= best => {
                    (child, count, tnear, tfar) = (e.child, e.count, e.tnear, e.tfar.min(best));
                    break;
                }
                Some(_) => continue,
                None => return stats,
            }
        }
    }
}

/// Most entries the GPU's wide traversal stack needs for trees of at most `max_depth` inner
/// levels: a path meets at most ⌈max_depth / 2⌉ records, each pushing at most three slots, and
/// a chain of records splitting one large leaf adds three more (each chain record's entries are
/// popped before the next one pushes). glsl/bih_traverse_wide.glsl sizes its arrays so.
pub fn stack_entries(max_depth: u32) -> u32 {
    3 * max_depth.div_ceil(2) + 3
}
