//! BIH construction: the global heuristic of Wächter & Keller 2006, section 2, or the surface
//! area heuristic.
//!
//! **Global** (the seed's): every node carries a *candidate box*, which starts as
//! the scene box and is halved at every split, independent of where the primitives actually
//! are. The split plane is always the middle of the candidate box's longest axis and primitives
//! go left or right by their box centre. The planes come from one grid over the whole scene
//! rather than from each node's primitives, so a level costs one partition (the build is a
//! variant of quicksort), far less than evaluating the surface area heuristic.
//!
//! **SAH** (the default): every node carries its *region*, the scene box clipped at its
//! ancestors' planes (all that traversal lets in), and takes the binned split that minimises
//! the children's region areas times their primitive counts. A BIH's SAH differs from a BVH's
//! only in that a child's region is clipped on one axis, not boxed on all three; the trees
//! differ from the global heuristic's in their planes only, not in their layout.
//!
//! With the SAH a node of up to [`BihParams::sah_leaf_size`] primitives may stay a leaf where
//! its best split does not pay (MacDonald & Booth 1990's termination); otherwise, and with the
//! global heuristic, every node splits until it holds at most the leaf size.
//!
//! Either way, the clip planes stored in a node are the tight extents of the primitives on each
//! side. A split never leaves a side empty; the one node with an empty child is the SAH's
//! optional *empty-space cut* ([`BihParams::empty_cut`]): where a node's primitives leave a large
//! slab of its region empty, a node first clips that slab off (its other child an empty leaf
//! that no ray enters), as kd-tree builders cut off empty space (Havran 2000; Wald & Havran
//! 2006). A BIH child's region is clipped on one axis only, so deep in a tree a node's region can
//! be far larger than its primitives on the other two.
//!
//! The tree is built recursively; large nodes build their two children with `rayon::join`. Each
//! parallel child is built into a `Vec` of its own and appended in a fixed order, so the nodes
//! are the same whatever the number of threads.

use std::time::Instant;

use glam::Vec3;
use rayon::prelude::*;

use super::{Bih, BihNode, BihParams, BihStats, Split};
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
    /// `params.empty_cut_price` for this tree's primitive count.
    cut_price: f32,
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
        let input = Input { boxes: prim_bounds, centers: prim_bounds.iter().map(Aabb::center).collect(), params: *params, cut_price: params.empty_cut_price.for_tree(prim_bounds.len()) };
        // The root's candidate box (W&K 2006 section 2), and its region, is the scene box.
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
/// `node_box` is the global heuristic's candidate box, or the SAH's region (the part of space
/// traversal lets into this node). Invariant: it contains the centre of every primitive in
/// `prims`.
fn build_node(input: &Input, out: &mut Vec<BihNode>, slot: usize, prims: &mut [u32], first: u32, node_box: Aabb, depth: u32) {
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

    // A small node stays a leaf where its split doesn't pay, decided before any empty-space cut:
    // a cut would make the node an inner one (two more nodes) whatever its child then became.
    if params.split == Split::Sah && count <= params.sah_leaf_size as usize && !sah_split_pays(input, prims, node_box, center_box) {
        out[slot] = BihNode::leaf(first, count as u32);
        return;
    }

    if params.split == Split::Sah && depth + 1 < params.max_depth {
        let slab = empty_slab(node_box, prim_box, params.empty_cut).filter(|&(axis, low)| cut_pays(node_box, prim_box, axis, low, count, input.cut_price));
        if let Some((axis, low)) = slab {
            // Children: an empty leaf (planes at -inf / +inf: no ray enters it) and all of this
            // node's primitives, under a plane at their tight extent.
            let pair = out.len();
            let (left_max, right_min) = if low { (f32::NEG_INFINITY, prim_box.min[axis]) } else { (prim_box.max[axis], f32::INFINITY) };
            out[slot] = BihNode::inner(axis as u32, pair as u32, left_max, right_min);
            out.push(BihNode::default());
            out.push(BihNode::default());
            let (left_box, right_box) = clip(node_box, axis, left_max, right_min);
            if low {
                out[pair] = BihNode::leaf(first, 0);
                build_node(input, out, pair + 1, prims, first, right_box, depth + 1);
            } else {
                out[pair + 1] = BihNode::leaf(first + count as u32, 0);
                build_node(input, out, pair, prims, first, left_box, depth + 1);
            }
            return;
        }
    }

    let chosen = match params.split {
        Split::Global => split_global(input, prims, node_box, prim_box, center_box),
        Split::Sah => split_sah(input, prims, node_box, center_box),
    };
    let Some(Chosen { axis, split, grid }) = chosen else {
        // Defensive: no plane separated the centres within the retry budget.
        out[slot] = BihNode::leaf(first, count as u32);
        return;
    };

    let (left, right) = prims.split_at_mut(split);
    // Clip planes are the tight extents of each side's boxes (W&K 2006 section 2), not the
    // split plane: boxes straddle it. The folds start from -inf / +inf, the "no ray enters"
    // planes of an empty child, though a stored split never has one (both heuristics only
    // return splits with primitives on each side).
    let (left_max, right_min) = tight_planes(input, left, right, axis);
    let pair = out.len();
    out[slot] = BihNode::inner(axis as u32, pair as u32, left_max, right_min);
    out.push(BihNode::default());
    out.push(BihNode::default());

    let (left_box, right_box) = match grid {
        // The global heuristic's children take the two halves of the candidate box: planes
        // stay on the global grid.
        Some((plane, candidate)) => clip(candidate, axis, plane, plane),
        // The SAH's children take the region traversal really gives them: the node's region
        // clipped at their own plane. Each side's centres lie between its planes, so each
        // region still holds its centres.
        None => clip(node_box, axis, left_max, right_min),
    };
    let right_first = first + split as u32;

    if count >= PARALLEL_THRESHOLD {
        let (left_nodes, right_nodes) = rayon::join(
            || build_detached(input, left, first, left_box, depth + 1),
            || build_detached(input, right, right_first, right_box, depth + 1),
        );
        attach(out, pair, left_nodes);
        attach(out, pair + 1, right_nodes);
    } else {
        build_node(input, out, pair, left, first, left_box, depth + 1);
        build_node(input, out, pair + 1, right, right_first, right_box, depth + 1);
    }
}

/// The side of `region` that an empty-space cut should clip off, as (axis, low side?): the
/// largest empty slab between the region and the primitives' box `prim_box`, measured as a
/// fraction of the region's extent on its axis, if it exceeds `fraction` (ties go to the lower
/// axis, then the low side).
fn empty_slab(region: Aabb, prim_box: Aabb, fraction: f32) -> Option<(usize, bool)> {
    let mut best: Option<(f32, usize, bool)> = None;
    for axis in 0..3 {
        let extent = region.max[axis] - region.min[axis];
        if !(extent > 0.0 && extent.is_finite()) {
            continue;
        }
        let low = (prim_box.min[axis] - region.min[axis]) / extent;
        let high = (region.max[axis] - prim_box.max[axis]) / extent;
        if low > fraction && best.map_or(true, |b| low > b.0) {
            best = Some((low, axis, true));
        }
        if high > fraction && best.map_or(true, |b| high > b.0) {
            best = Some((high, axis, false));
        }
    }
    best.map(|(_, axis, low)| (axis, low))
}

/// Whether an empty-space cut of `region` on `axis` (its `low` side or its high one) down to the
/// primitives' extent pays at `price` ([`BihParams::empty_cut_price`] for the tree): in the SAH's units (one
/// per node visit, one per primitive test, each weighted by the measure of the region a ray must
/// enter to pay it), the cut node costs every ray entering `region` one visit and spares the
/// fraction of them that miss the clipped region at most `count` primitive tests, the work of
/// the subtree were it one leaf. It is made when that saving exceeds `price` visits; 0 makes
/// every cut `empty_slab` finds, as kd-tree builders' empty-space bonus does (Wald & Havran 2006).
fn cut_pays(region: Aabb, prim_box: Aabb, axis: usize, low: bool, count: usize, price: f32) -> bool {
    if price <= 0.0 {
        return true;
    }
    let measure = region_measure(region);
    let whole = measure(region);
    let clipped = if low { clip(region, axis, f32::NEG_INFINITY, prim_box.min[axis]).1 } else { clip(region, axis, prim_box.max[axis], f32::INFINITY).0 };
    whole > 0.0 && (1.0 - measure(clipped) / whole) * count as f64 > price as f64
}

/// Whether the SAH's best split of a node over `region` costs less than keeping it a leaf
/// ([`BihParams::sah_leaf_size`]), in [`expected_work`]'s units with the two children priced
/// as leaves (MacDonald & Booth 1990's termination; the node's own visit is paid either way):
/// a leaf tests all its primitives for every ray entering `region`, the split visits and tests
/// each child's for the rays entering that child's clipped region. Partitions `prims` as the
/// split would (harmless: a leaf's order is free, and a split recomputes the same partition).
fn sah_split_pays(input: &Input, prims: &mut [u32], region: Aabb, center_box: Aabb) -> bool {
    let Some(Chosen { axis, split, .. }) = split_sah(input, prims, region, center_box) else {
        return false;
    };
    let (left, right) = prims.split_at(split);
    let (left_max, right_min) = tight_planes(input, left, right, axis);
    let measure = region_measure(region);
    let (left_region, right_region) = clip(region, axis, left_max, right_min);
    let leaf = measure(region) * prims.len() as f64;
    let split = measure(left_region) * (1 + left.len()) as f64 + measure(right_region) * (1 + right.len()) as f64;
    split < leaf
}

/// The clip planes of a split on `axis`: the highest box maximum of `left` and the lowest box
/// minimum of `right` (-inf / +inf for an empty side, the "no ray enters" planes).
fn tight_planes(input: &Input, left: &[u32], right: &[u32], axis: usize) -> (f32, f32) {
    let left_max = left.iter().map(|&p| input.boxes[p as usize].max[axis]).fold(f32::NEG_INFINITY, f32::max);
    let right_min = right.iter().map(|&p| input.boxes[p as usize].min[axis]).fold(f32::INFINITY, f32::min);
    (left_max, right_min)
}

/// `b`'s two sides on `axis`: below `left_max` and above `right_min`.
fn clip(b: Aabb, axis: usize, left_max: f32, right_min: f32) -> (Aabb, Aabb) {
    let (mut left, mut right) = (b, b);
    left.max[axis] = left.max[axis].min(left_max);
    right.min[axis] = right.min[axis].max(right_min);
    (left, right)
}

/// A node's split: primitives `..split` of the node's (partitioned) list go left.
struct Chosen {
    axis: usize,
    split: usize,
    /// The global heuristic's plane and the candidate box it halves; `None` for the SAH.
    grid: Option<(f32, Aabb)>,
}

/// W&K 2006 section 2: the middle of the candidate box's longest axis, centres left or right of
/// it. `candidate` contains every centre of `prims`.
fn split_global(input: &Input, prims: &mut [u32], candidate: Aabb, prim_box: Aabb, center_box: Aabb) -> Option<Chosen> {
    let count = prims.len();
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
        if split != 0 && split != count {
            return Some(Chosen { axis, split, grid: Some((plane, candidate)) });
        }
        // W&K 2006 section 2: a split with an empty side is not stored; the candidate box is
        // replaced by its half that holds the primitives and the split is repeated.
        // Intersecting that half with the primitives' bounds skips the many halvings a small
        // cluster far from the candidate's planes would otherwise need. Both boxes contain
        // every centre, so the invariant holds.
        let before = candidate;
        if split == 0 {
            candidate.min[axis] = plane;
        } else {
            candidate.max[axis] = plane;
        }
        candidate = Aabb { min: candidate.min.max(prim_box.min), max: candidate.max.min(prim_box.max) };
        if candidate == before {
            // No progress: the longest axis is one the centres don't spread along and it can't
            // shrink below the float spacing (e.g. centres at x = 1000 differing by 1e-7 in y).
            // Clamping to the centres' own bounds makes a spread axis the longest, and on it the
            // next split always succeeds: the centres span the whole candidate, so the lowest
            // goes left and the highest right. Only reached where the plain heuristic would
            // stall, so ordinary trees are unchanged.
            candidate = Aabb { min: candidate.min.max(center_box.min), max: candidate.max.min(center_box.max) };
        }
    }
    None
}

/// Bins per axis of the SAH's sweep (binning instead of sorting: Wald 2007).
const SAH_BINS: usize = 32;

/// The binned SAH split of a node covering `region`: on each axis the centres fall into
/// [`SAH_BINS`] equal bins over their extent, and every boundary between bins is priced as
/// `area(left region) · left count + area(right region) · right count`, where each child's
/// region is `region` clipped at that side's tight plane (what a BIH child covers). The cheapest
/// boundary with primitives on both sides wins; ties go to the lower axis and boundary.
///
/// Bins are computed in f64, so a tiny but nonzero extent can't overflow the scale and the
/// binning of the sweep and of the partition are the same function. On any axis the centres
/// spread along, the lowest centre falls in the first bin and the highest in the last, so a
/// split exists whenever `center_box` has a nonzero extent (the caller's precondition).
fn split_sah(input: &Input, prims: &mut [u32], region: Aabb, center_box: Aabb) -> Option<Chosen> {
    let count = prims.len();
    let measure = region_measure(region);
    let bins = [0, 1, 2].map(|axis| Bins::over(center_box, axis));
    // Binning is the SAH's O(n) pass; near the root it runs in parallel chunks. Counts, minima
    // and maxima merge exactly in any order, so the tree is the same whatever the threads.
    let binned = if count >= PARALLEL_BINNING {
        prims.par_chunks(PARALLEL_BINNING / 4).map(|chunk| bin(input, chunk, &bins)).reduce(|| [AxisBins::EMPTY; 3], merge)
    } else {
        bin(input, prims, &bins)
    };
    let mut best: Option<(f64, usize, usize)> = None;
    for (axis, b) in binned.iter().enumerate() {
        if bins[axis].is_none() {
            continue;
        }
        // right_cost[k]: the right side's cost when bins k.. go right.
        let mut right_cost = [0f64; SAH_BINS];
        let (mut n, mut low) = (0usize, f32::INFINITY);
        for k in (1..SAH_BINS).rev() {
            n += b.counts[k];
            low = low.min(b.lows[k]);
            if n > 0 {
                right_cost[k] = n as f64 * measure(clip(region, axis, f32::INFINITY, low).1);
            }
        }
        let (mut n, mut high) = (0usize, f32::NEG_INFINITY);
        for k in 0..SAH_BINS - 1 {
            n += b.counts[k];
            high = high.max(b.highs[k]);
            if n == 0 || n == count {
                continue;
            }
            let cost = n as f64 * measure(clip(region, axis, high, f32::NEG_INFINITY).0) + right_cost[k + 1];
            if best.map_or(true, |(c, _, _)| cost < c) {
                best = Some((cost, axis, k + 1));
            }
        }
    }
    let (_, axis, boundary) = best?;
    let bins = bins[axis].as_ref()?;
    let split = partition(prims, |p| bins.of(input.centers[p as usize][axis]) < boundary);
    debug_assert!(split != 0 && split != count, "SAH split with an empty side");
    Some(Chosen { axis, split, grid: None })
}

/// Nodes with at least this many primitives bin them in parallel chunks.
const PARALLEL_BINNING: usize = 1 << 15;

/// One axis's bins: primitive count, and the highest box maximum and lowest box minimum on the
/// axis, per bin.
#[derive(Clone, Copy)]
struct AxisBins {
    counts: [usize; SAH_BINS],
    highs: [f32; SAH_BINS],
    lows: [f32; SAH_BINS],
}

impl AxisBins {
    const EMPTY: AxisBins = AxisBins { counts: [0; SAH_BINS], highs: [f32::NEG_INFINITY; SAH_BINS], lows: [f32::INFINITY; SAH_BINS] };
}

/// Bins `prims` on every axis the centres spread along, in one pass.
fn bin(input: &Input, prims: &[u32], bins: &[Option<Bins>; 3]) -> [AxisBins; 3] {
    let mut out = [AxisBins::EMPTY; 3];
    for &p in prims {
        let (center, bounds) = (input.centers[p as usize], input.boxes[p as usize]);
        for (axis, b) in bins.iter().enumerate() {
            let Some(b) = b else { continue };
            let k = b.of(center[axis]);
            let o = &mut out[axis];
            o.counts[k] += 1;
            o.highs[k] = o.highs[k].max(bounds.max[axis]);
            o.lows[k] = o.lows[k].min(bounds.min[axis]);
        }
    }
    out
}

fn merge(mut a: [AxisBins; 3], b: [AxisBins; 3]) -> [AxisBins; 3] {
    for (x, y) in a.iter_mut().zip(&b) {
        for k in 0..SAH_BINS {
            x.counts[k] += y.counts[k];
            x.highs[k] = x.highs[k].max(y.highs[k]);
            x.lows[k] = x.lows[k].min(y.lows[k]);
        }
    }
    a
}

/// Equal bins over the centres' extent on one axis.
struct Bins {
    low: f64,
    scale: f64,
}

impl Bins {
    /// `None` where the centres don't spread along `axis`.
    fn over(center_box: Aabb, axis: usize) -> Option<Bins> {
        let low = center_box.min[axis] as f64;
        let extent = center_box.max[axis] as f64 - low;
        (extent > 0.0).then(|| Bins { low, scale: SAH_BINS as f64 / extent })
    }

    fn of(&self, c: f32) -> usize {
        // `as usize` saturates, and the highest centre lands on SAH_BINS itself.
        (((c as f64 - self.low) * self.scale) as usize).min(SAH_BINS - 1)
    }
}

/// The SAH's measure of a region: proportional to the chance that a uniformly random line
/// meeting `parent` also meets it (Crofton: the surface area, up to a constant). A region flat
/// in two or three axes has no area; inside such a parent the lines that matter lie in its
/// line or point, and the half perimeter (the sum of extents) takes the area's place.
fn region_measure(parent: Aabb) -> impl Fn(Aabb) -> f64 {
    let area = |b: Aabb| {
        let e = (b.max - b.min).as_dvec3().max(glam::DVec3::ZERO);
        e.x * e.y + e.y * e.z + e.z * e.x
    };
    let use_area = area(parent) > 0.0;
    move |b: Aabb| {
        if use_area {
            area(b)
        } else {
            let e = (b.max - b.min).as_dvec3().max(glam::DVec3::ZERO);
            e.x + e.y + e.z
        }
    }
}

/// Builds a subtree into a fresh `Vec`: its root at index 0, its descendants after it.
fn build_detached(input: &Input, prims: &mut [u32], first: u32, node_box: Aabb, depth: u32) -> Vec<BihNode> {
    let mut nodes = vec![BihNode::default()];
    build_node(input, &mut nodes, 0, prims, first, node_box, depth);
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

/// See [`Bih::expected_work`]: every node weighs by its region's measure (as in the SAH build)
/// over the root's; a node costs one unit to visit, a leaf one more per primitive it tests.
pub(super) fn expected_work(nodes: &[BihNode], bounds: Aabb) -> f64 {
    let measure = region_measure(bounds);
    let root = measure(bounds);
    let mut work = 0.0;
    let mut stack = vec![(0u32, bounds)];
    while let Some((n, region)) = stack.pop() {
        let node = nodes[n as usize];
        let weight = if root > 0.0 { measure(region) / root } else { 1.0 };
        if node.is_leaf() {
            work += weight * (1.0 + node.primitive_count() as f64);
        } else {
            work += weight;
            let (left, right) = clip(region, node.axis() as usize, node.left_max, node.right_min);
            stack.push((node.left_child(), left));
            stack.push((node.right_child(), right));
        }
    }
    work
}
