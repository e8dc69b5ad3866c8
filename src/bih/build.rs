//! BIH construction with the global heuristic of Wächter & Keller 2006, section 2.
//!
//! Every node carries a *candidate box*, which starts as the scene box and is halved at every
//! split, independent of where the primitives actually are. The split plane is always the middle
//! of the candidate box's longest axis and primitives go left or right by their box centre. This
//! is the paper's global heuristic (W&K 2006 section 2): the planes come from one grid over the
//! whole scene rather than from each node's primitives, so a level costs one partition (the build
//! is a variant of quicksort), far less than evaluating the surface area heuristic.
//! The clip planes stored in a node are the tight extents of the primitives on each side.
//!
//! The tree is built recursively; large nodes build their two children with `rayon::join`. Each
//! parallel child is built into a `Vec` of its own and appended in a fixed order, so the nodes
//! are the same whatever the number of threads.

use std::time::Instant;

use glam::Vec3;

use super::{Bih, BihNode, BihParams, BihStats};
use crate::geometry::Aabb;

/// Nodes with at least this many primitives build their children in parallel. Below it the
/// partition is too cheap for a task to pay off.
const PARALLEL_THRESHOLD: usize = 1024;

/// Failed splits (one side empty) tolerated at one node before it gives up and becomes a leaf.
/// Each retry halves the candidate box (or clamps it to the centres, after which the split
/// succeeds), so this bound is only a guard against an arithmetic case not foreseen here.
const MAX_RETRIES: u32 = 64;

/// Read-only data shared by every recursive call.
struct Input<'a> {
    boxes: &'a [Aabb],
    centers: Vec<Vec3>,
    params: BihParams,
}

/// Builds a BIH over primitives given by their boxes.
///
/// Boxes may be flat or even points (degenerate triangles), but must not be empty or contain
/// NaN: the caller validates its geometry.
pub fn build(prim_bounds: &[Aabb], params: &BihParams) -> Bih {
    let start = Instant::now();
    assert!(prim_bounds.len() < (1 << 30), "a BIH holds fewer than 2^30 primitives");
    debug_assert!(
        prim_bounds.iter().all(|b| !b.is_empty()),
        "BIH primitive boxes must be non-empty and NaN-free"
    );

    let bounds = prim_bounds.iter().fold(Aabb::EMPTY, |acc, b| acc.union(*b));
    let mut order: Vec<u32> = (0..prim_bounds.len() as u32).collect();
    let mut nodes = vec![BihNode::leaf(0, 0)];
    if !prim_bounds.is_empty() {
        let input = Input { boxes: prim_bounds, centers: prim_bounds.iter().map(Aabb::center).collect(), params: *params };
        // The root's candidate box is the scene box (W&K 2006 section 2).
        build_node(&input, &mut nodes, 0, &mut order, 0, bounds, 0);
    }

    let mut stats = tree_stats(&nodes);
    stats.build_seconds = start.elapsed().as_secs_f64();
    Bih { nodes, order, bounds, stats }
}

/// Builds the subtree over `prims` (positions `first ..` in BIH order) into `out[slot]`, appending
/// its descendants to `out`.
///
/// Layout: an inner node's two children are reserved as a pair at the end of `out`, then the
/// left child's descendants are appended, then the right child's. [`build_detached`] plus
/// [`attach`] reproduce exactly this layout, which is what makes the parallel build
/// deterministic.
///
/// Invariant: `candidate` contains the centre of every primitive in `prims`.
fn build_node(input: &Input, out: &mut Vec<BihNode>, slot: usize, prims: &mut [u32], first: u32, candidate: Aabb, depth: u32) {
    let count = prims.len();
    let params = &input.params;
    // Depth counts emitted inner nodes only, so the traversal stack never needs more than
    // `max_depth` entries.
    if count <= params.leaf_size as usize || depth >= params.max_depth {
        out[slot] = BihNode::leaf(first, count as u32);
        return;
    }

    let mut prim_box = Aabb::EMPTY;
    let mut center_box = Aabb::EMPTY;
    for &p in prims.iter() {
        prim_box = prim_box.union(input.boxes[p as usize]);
        center_box = center_box.grow(input.centers[p as usize]);
    }
    // Identical centres (duplicate triangles) can't be separated by any plane that classifies by
    // centre, so they share one leaf whatever its size.
    if center_box.extent().cmple(Vec3::ZERO).all() {
        out[slot] = BihNode::leaf(first, count as u32);
        return;
    }

    let mut candidate = candidate;
    for _ in 0..=MAX_RETRIES {
        let axis = longest_axis(candidate.extent());
        let mut plane = 0.5 * (candidate.min[axis] + candidate.max[axis]);
        if plane <= candidate.min[axis] {
            // The candidate spans two adjacent floats and the midpoint rounded down onto the
            // lower one: no centre can be < plane, so every retry would fail the same way. The
            // upper float is the only plane that separates the two values centres can take.
            plane = candidate.max[axis];
        }
        let split = partition(prims, |p| input.centers[p as usize][axis] < plane);

        if split == 0 || split == count {
            // W&K 2006 section 2: a split with an empty side is not stored; the candidate box
            // is replaced by its half that holds the primitives and the split is repeated.
            // Intersecting that half with the primitives' bounds skips the many halvings a
            // small cluster far from the candidate's planes would otherwise need. Both boxes
            // contain every centre, so the invariant holds.
            let before = candidate;
            if split == 0 {
                candidate.min[axis] = plane;
            } else {
                candidate.max[axis] = plane;
            }
            candidate = Aabb { min: candidate.min.max(prim_box.min), max: candidate.max.min(prim_box.max) };
            if candidate == before {
                // No progress: the longest axis is one the centres don't spread along and it
                // can't shrink below the float spacing (e.g. centres at x = 1000 differing by
                // 1e-7 in y). Clamping to the centres' own bounds makes a spread axis the
                // longest, and on it the next split always succeeds: the centres span the whole
                // candidate, so the lowest goes left and the highest right. Only reached where
                // the plain heuristic would stall, so ordinary trees are unchanged.
                candidate = Aabb { min: candidate.min.max(center_box.min), max: candidate.max.min(center_box.max) };
            }
            continue;
        }

        let (left, right) = prims.split_at_mut(split);
        // Clip planes are the tight extents of each side's boxes (W&K 2006 section 2), not the
        // split plane: boxes straddle it. The folds start from -inf / +inf, the "no ray enters"
        // planes of an empty child, though a stored split never has one (see the retry above).
        let left_max = left.iter().map(|&p| input.boxes[p as usize].max[axis]).fold(f32::NEG_INFINITY, f32::max);
        let right_min = right.iter().map(|&p| input.boxes[p as usize].min[axis]).fold(f32::INFINITY, f32::min);

        let pair = out.len();
        out[slot] = BihNode::inner(axis as u32, pair as u32, left_max, right_min);
        out.push(BihNode::default());
        out.push(BihNode::default());

        // The children's candidate boxes are the two halves: planes stay on the global grid.
        let mut left_candidate = candidate;
        left_candidate.max[axis] = plane;
        let mut right_candidate = candidate;
        right_candidate.min[axis] = plane;
        let right_first = first + split as u32;

        if count >= PARALLEL_THRESHOLD {
            let (left_nodes, right_nodes) = rayon::join(
                || build_detached(input, left, first, left_candidate, depth + 1),
                || build_detached(input, right, right_first, right_candidate, depth + 1),
            );
            attach(out, pair, left_nodes);
            attach(out, pair + 1, right_nodes);
        } else {
            build_node(input, out, pair, left, first, left_candidate, depth + 1);
            build_node(input, out, pair + 1, right, right_first, right_candidate, depth + 1);
        }
        return;
    }

    // Defensive: no plane separated the centres within the retry budget.
    out[slot] = BihNode::leaf(first, count as u32);
}

/// Builds a subtree into a fresh `Vec`: its root at index 0, its descendants after it.
fn build_detached(input: &Input, prims: &mut [u32], first: u32, candidate: Aabb, depth: u32) -> Vec<BihNode> {
    let mut nodes = vec![BihNode::default()];
    build_node(input, &mut nodes, 0, prims, first, candidate, depth);
    nodes
}

/// Places a detached subtree's root at `out[slot]` and appends its descendants, shifting child
/// indices from the subtree's numbering (descendants from 1) to their place in `out`.
fn attach(out: &mut Vec<BihNode>, slot: usize, subtree: Vec<BihNode>) {
    let delta = (out.len() - 1) as u32;
    out[slot] = subtree[0].offset_children(delta);
    out.extend(subtree[1..].iter().map(|n| n.offset_children(delta)));
}

/// The axis of largest extent; ties go to the lower axis so the choice is deterministic.
fn longest_axis(extent: Vec3) -> usize {
    if extent.x >= extent.y && extent.x >= extent.z {
        0
    } else if extent.y >= extent.z {
        1
    } else {
        2
    }
}

/// Moves the elements satisfying `goes_left` to the front, in place; returns how many there are.
fn partition(items: &mut [u32], goes_left: impl Fn(u32) -> bool) -> usize {
    // Hoare-style: only misplaced pairs are swapped, so a failed split (everything on one side)
    // moves nothing and retries don't churn the order.
    let mut i = 0;
    let mut j = items.len();
    loop {
        while i < j && goes_left(items[i]) {
            i += 1;
        }
        while i < j && !goes_left(items[j - 1]) {
            j -= 1;
        }
        if i >= j {
            return i;
        }
        items.swap(i, j - 1);
        i += 1;
        j -= 1;
    }
}

/// Node, leaf and depth counts of a finished tree.
fn tree_stats(nodes: &[BihNode]) -> BihStats {
    let mut stats = BihStats { nodes: nodes.len() as u32, ..BihStats::default() };
    let mut stack = vec![(0u32, 0u32)];
    while let Some((n, depth)) = stack.pop() {
        let node = nodes[n as usize];
        if node.is_leaf() {
            let count = node.primitive_count();
            stats.leaves += 1;
            stats.empty_leaves += (count == 0) as u32;
            stats.depth = stats.depth.max(depth);
            stats.largest_leaf = stats.largest_leaf.max(count);
        } else {
            stack.push((node.left_child(), depth + 1));
            stack.push((node.right_child(), depth + 1));
        }
    }
    stats
}
