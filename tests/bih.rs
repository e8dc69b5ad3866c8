//! BIH build invariants and traversal against brute force.
//!
//! Brute force tests every triangle in input order with the same `intersect_triangle`, so the BIH
//! must return the very same triangle and bit-identical `t`; the only freedom is a genuine tie
//! (the same distance to within rounding, e.g. two triangles sharing the edge the ray hits).

use glam::Vec3;
use strahl::bih::{self, Bih, BihNode, BihParams, BihStats, CutPrice, Split, LEAF};
use strahl::geometry::{intersect_triangle, Aabb, Ray, TriangleHit};

type Tri = [Vec3; 3];

// ---------------------------------------------------------------------------------------------
// Deterministic inputs

/// SplitMix64: tiny, deterministic, good enough to scatter triangles and rays.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    fn f(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.f()
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    fn in_box(&mut self, b: &Aabb) -> Vec3 {
        Vec3::new(self.range(b.min.x, b.max.x), self.range(b.min.y, b.max.y), self.range(b.min.z, b.max.z))
    }
    fn direction(&mut self) -> Vec3 {
        loop {
            let d = Vec3::new(self.range(-1.0, 1.0), self.range(-1.0, 1.0), self.range(-1.0, 1.0));
            let l = d.length();
            if l > 0.1 && l <= 1.0 {
                return d / l;
            }
        }
    }
}

/// `n` random triangles in [-10, 10]^3, sized so the soup is neither empty nor a solid block.
fn soup(n: usize, seed: u64) -> Vec<Tri> {
    let mut rng = Rng(seed);
    let size = 30.0 / (n as f32).cbrt();
    (0..n)
        .map(|_| {
            let c = Vec3::new(rng.range(-10.0, 10.0), rng.range(-10.0, 10.0), rng.range(-10.0, 10.0));
            let mut corner = || c + size * Vec3::new(rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), rng.range(-0.5, 0.5));
            [corner(), corner(), corner()]
        })
        .collect()
}

fn duplicates() -> Vec<Tri> {
    let t = [Vec3::new(-1.0, -1.0, 0.5), Vec3::new(2.0, -0.5, 0.0), Vec3::new(0.0, 3.0, -0.5)];
    vec![t; 500]
}

/// Everything in the plane z = 0: the boxes, and the scene box, are flat.
fn planar() -> Vec<Tri> {
    let mut rng = Rng(7);
    (0..2000)
        .map(|_| {
            let c = Vec3::new(rng.range(-10.0, 10.0), rng.range(-10.0, 10.0), 0.0);
            let mut corner = || c + Vec3::new(rng.range(-0.8, 0.8), rng.range(-0.8, 0.8), 0.0);
            [corner(), corner(), corner()]
        })
        .collect()
}

/// Zero-area triangles (collinear corners, repeated corners, single points) mixed with real ones.
///
/// The collinear ones lie along an axis so that Möller-Trumbore's determinant is exactly 0: for a
/// merely nearly collinear triangle it is tiny but not zero and the "hit" it reports can lie far
/// outside the triangle's box, which no box-based traversal can (or should) find.
fn zero_area() -> Vec<Tri> {
    let mut rng = Rng(11);
    let mut tris = soup(300, 12);
    for i in 0..300 {
        let a = rng.in_box(&Aabb { min: Vec3::splat(-10.0), max: Vec3::splat(10.0) });
        let mut d = Vec3::ZERO;
        d[rng.below(3)] = rng.range(-3.0, 3.0);
        tris.push(match i % 3 {
            0 => [a, a + d, a + 2.5 * d],
            1 => [a, a, a + d],
            _ => [a, a, a],
        });
    }
    // Shuffle so the degenerate ones are not all at the end.
    for i in (1..tris.len()).rev() {
        tris.swap(i, rng.below(i + 1));
    }
    tris
}

/// Long thin slivers across the whole scene, plus one diagonal one, among small triangles.
fn slivers() -> Vec<Tri> {
    let mut rng = Rng(13);
    let mut tris = soup(400, 14);
    for _ in 0..300 {
        let y = rng.range(-10.0, 10.0);
        let z = rng.range(-10.0, 10.0);
        let w = 1e-3;
        tris.push([Vec3::new(-10.0, y, z), Vec3::new(10.0, y + w, z), Vec3::new(10.0, y, z + w)]);
    }
    tris.push([Vec3::splat(-10.0), Vec3::splat(10.0), Vec3::new(10.0, 10.0, 10.002)]);
    tris
}

/// Unit squares (two triangles each) on the integer grid planes x = k, y = k and z = k: shared
/// edges, coordinates that are exact split planes, boxes flat on the axis planes.
fn grid() -> Vec<Tri> {
    let mut tris = Vec::new();
    for axis in 0..3 {
        for k in [-2i32, 0, 1, 3] {
            for a in -3i32..3 {
                for b in -3i32..3 {
                    let p = |u: i32, v: i32| {
                        let mut c = [0.0f32; 3];
                        c[axis] = k as f32;
                        c[(axis + 1) % 3] = u as f32;
                        c[(axis + 2) % 3] = v as f32;
                        Vec3::from(c)
                    };
                    tris.push([p(a, b), p(a + 1, b), p(a + 1, b + 1)]);
                    tris.push([p(a, b), p(a + 1, b + 1), p(a, b + 1)]);
                }
            }
        }
    }
    tris
}

fn tri_box(t: &Tri) -> Aabb {
    Aabb::from_points(t.iter().copied())
}

fn boxes(tris: &[Tri]) -> Vec<Aabb> {
    tris.iter().map(tri_box).collect()
}

/// A ray with a zero direction component whose origin lies exactly in that axis' face plane of
/// `scene`. `Aabb::clip` computes 0 * inf = NaN for that slab and its `min`/`max` then pick the
/// other plane's ±inf, so such rays miss the root box although they touch it; see
/// `rays_in_a_face_of_the_root_box`.
fn in_root_face(ray: &Ray, scene: &Aabb) -> bool {
    (0..3).any(|k| ray.direction[k] == 0.0 && (ray.origin[k] == scene.min[k] || ray.origin[k] == scene.max[k]))
}

/// The rays of [`all_rays`] that don't lie in a face of the scene box.
fn rays(tris: &[Tri], seed: u64) -> Vec<Ray> {
    let scene = boxes(tris).iter().fold(Aabb::EMPTY, |a, b| a.union(*b));
    all_rays(tris, seed).into_iter().filter(|r| !in_root_face(r, &scene)).collect()
}

/// Rays of every awkward kind: aimed at the scene from outside, starting inside, pointing away,
/// axis-aligned (exact zeros, +0.0 and -0.0), lying in the planes of the geometry, and with
/// a non-trivial [tmin, tmax].
fn all_rays(tris: &[Tri], seed: u64) -> Vec<Ray> {
    let mut rng = Rng(seed);
    let scene = boxes(tris).iter().fold(Aabb::EMPTY, |a, b| a.union(*b));
    let center = scene.center();
    let radius = 0.5 * scene.extent().length() + 1.0;
    let around = Aabb { min: scene.min - Vec3::splat(1.0), max: scene.max + Vec3::splat(1.0) };
    let vertex = |rng: &mut Rng| tris[rng.below(tris.len())][rng.below(3)];
    // A point well inside a random triangle. Not a vertex: a ray aimed exactly at a vertex hits a
    // corner of the triangle's box, where the slab test and Möller-Trumbore round differently
    // (neither is watertight), so the traversal may rightly skip a hit brute force reports.
    let interior = |rng: &mut Rng| {
        let t = tris[rng.below(tris.len())];
        let (u, v) = (rng.range(0.05, 0.45), rng.range(0.05, 0.45));
        t[0] + u * (t[1] - t[0]) + v * (t[2] - t[0])
    };
    let mut out = Vec::new();

    // From a sphere around the scene towards a point inside it or on a triangle (likely hits).
    for i in 0..1000 {
        let origin = center + radius * 1.5 * rng.direction();
        let target = if i % 2 == 0 { rng.in_box(&around) } else { interior(&mut rng) };
        out.push(Ray::new(origin, (target - origin).normalize()));
    }
    // Starting inside the scene box, any direction.
    for _ in 0..600 {
        out.push(Ray::new(rng.in_box(&scene), rng.direction()));
    }
    // Pointing away from the scene.
    for _ in 0..300 {
        let d = rng.direction();
        out.push(Ray::new(center + radius * 1.5 * d, (d + 0.3 * rng.direction()).normalize()));
    }
    // Axis-aligned, with the zero components sometimes -0.0; origins anywhere, at vertices (so the
    // ray runs along clip planes: 0 * inf = NaN in the slab arithmetic) or on the box's faces.
    // Along an axis the slab arithmetic is exact, so vertices are fair targets here.
    for i in 0..900 {
        let axis = rng.below(3);
        let mut d = [0.0f32; 3];
        for (k, c) in d.iter_mut().enumerate() {
            *c = if k == axis {
                if rng.below(2) == 0 {
                    1.0
                } else {
                    -1.0
                }
            } else if rng.below(2) == 0 {
                -0.0
            } else {
                0.0
            };
        }
        let mut origin = match i % 3 {
            0 => rng.in_box(&around),
            1 => vertex(&mut rng),
            _ => {
                let mut o = rng.in_box(&around);
                let k = (axis + 1 + rng.below(2)) % 3;
                o[k] = if rng.below(2) == 0 { scene.min[k] } else { scene.max[k] };
                o
            }
        };
        // Start outside along the axis half of the time so the ray crosses the whole scene.
        if rng.below(2) == 0 {
            origin[axis] = center[axis] - d[axis] * radius * 1.5;
        }
        out.push(Ray::new(origin, Vec3::from(d)));
    }
    // One zero component, the other two random.
    for _ in 0..300 {
        let mut d = rng.direction();
        d[rng.below(3)] = if rng.below(2) == 0 { 0.0 } else { -0.0 };
        out.push(Ray::new(rng.in_box(&around), d.normalize()));
    }
    // Limited intervals.
    for _ in 0..300 {
        let origin = center + radius * 1.5 * rng.direction();
        let mut ray = Ray::new(origin, (rng.in_box(&scene) - origin).normalize());
        ray.tmin = rng.range(0.0, radius * 1.5);
        ray.tmax = ray.tmin + rng.range(0.0, radius);
        out.push(ray);
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Oracles

fn brute_force(tris: &[Tri], ray: &Ray) -> Option<(u32, TriangleHit)> {
    let mut best: Option<(u32, TriangleHit)> = None;
    for (i, t) in tris.iter().enumerate() {
        let tmax = best.map_or(ray.tmax, |(_, h)| h.t);
        if let Some(h) = intersect_triangle(ray, t[0], t[1], t[2], tmax) {
            best = Some((i as u32, h));
        }
    }
    best
}

/// Triangles in BIH order, as `closest_triangle` wants them.
fn reordered(tris: &[Tri], bih: &Bih) -> Vec<Tri> {
    bih.order.iter().map(|&i| tris[i as usize]).collect()
}

struct RayCheck {
    hits: usize,
    ties: usize,
    nodes_visited: u64,
    leaves_visited: u64,
}

/// Compares BIH closest hits with brute-force ones (precomputed in `expected`).
fn check_rays(tris: &[Tri], bih: &Bih, params: &BihParams, rays: &[Ray], expected: &[Option<(u32, TriangleHit)>], what: &str) -> RayCheck {
    let ordered = reordered(tris, bih);
    let records = bih::wide::collapse(&bih.nodes, 0, 0);
    let mut check = RayCheck { hits: 0, ties: 0, nodes_visited: 0, leaves_visited: 0 };
    for (r, (ray, want)) in rays.iter().zip(expected).enumerate() {
        let got = bih::closest_triangle(&bih.nodes, &bih.bounds, &ordered, ray, params.max_depth)
            .map(|(pos, hit)| (bih.order[pos as usize], hit));
        let stats = bih::traverse(&bih.nodes, 0, &bih.bounds, ray, params.max_depth, |_, _, t| t);
        check.nodes_visited += stats.nodes_visited as u64;
        check.leaves_visited += stats.leaves_visited as u64;
        assert!(stats.deepest_stack <= params.max_depth, "{what}: ray {r}: stack of {} entries", stats.deepest_stack);
        check_wide(bih, &records, &ordered, ray, params, &format!("{what}: ray {r}"));
        match (got, want) {
            (None, None) => {}
            (Some((gi, gh)), Some((wi, wh))) => {
                check.hits += 1;
                if gi == *wi {
                    assert_eq!(gh, *wh, "{what}: ray {r} {ray:?}: same triangle {gi}, different hit");
                } else {
                    // A tie: the BIH's triangle really is hit there, no closer than brute force's
                    // minimum and no further than rounding.
                    check.ties += 1;
                    let t = tris[gi as usize];
                    let again = intersect_triangle(ray, t[0], t[1], t[2], ray.tmax);
                    assert_eq!(again, Some(gh), "{what}: ray {r}: BIH reports a hit the triangle doesn't give");
                    let tol = 1e-6 * wh.t.abs().max(1.0);
                    assert!(
                        gh.t >= wh.t && gh.t - wh.t <= tol,
                        "{what}: ray {r} {ray:?}: BIH hit triangle {gi} at {}, brute force {wi} at {}",
                        gh.t,
                        wh.t
                    );
                }
            }
            _ => panic!("{what}: ray {r} {ray:?}: BIH {got:?}, brute force {want:?}"),
        }
    }
    check
}

/// The wide records of `bih` against its binary nodes on one ray, both closest-hit (culling by
/// the hits found) and without culling: the same primitives tested in the same order (a leaf
/// split over a chain of records is the same run; empty leaves test nothing), the same closest
/// hit bit for bit, fewer node fetches, and a stack within what the GPU's array holds.
fn check_wide(bih: &Bih, records: &[strahl::layout::WideBihNode], ordered: &[Tri], ray: &Ray, params: &BihParams, what: &str) {
    for cull in [true, false] {
        let mut tested = [Vec::new(), Vec::new()];
        let mut best = [None, None];
        let mut leaf = |k: usize, first: u32, count: u32, mut tmax: f32| {
            for i in first..first + count {
                tested[k].push(i);
                let t = ordered[i as usize];
                if let Some(h) = intersect_triangle(ray, t[0], t[1], t[2], tmax) {
                    best[k] = Some((i, h));
                    if cull {
                        tmax = h.t;
                    }
                }
            }
            tmax
        };
        let binary = bih::traverse(&bih.nodes, 0, &bih.bounds, ray, params.max_depth, |f, c, t| leaf(0, f, c, t));
        let wide = bih::wide::traverse_wide(records, 0, &bih.bounds, ray, strahl::robust::Robustness::default().slab_margin, |f, c, t| leaf(1, f, c, t));
        assert_eq!(tested[0], tested[1], "{what} (culling {cull}): the wide records test other primitives");
        assert!(best[0].map(|(i, h)| (i, h.t.to_bits())) == best[1].map(|(i, h)| (i, h.t.to_bits())), "{what}: closest hits differ");
        // A record per inner node at most, plus, for a leaf of more than MAX_LEAF primitives
        // (shallow trees), its chain: one record per three slots of primitives.
        let inner = binary.nodes_visited - binary.leaves_visited;
        let chains = if bih.stats.largest_leaf > strahl::layout::wide::MAX_LEAF { binary.leaves_visited + tested[0].len() as u32 / (3 * strahl::layout::wide::MAX_LEAF) } else { 0 };
        assert!(wide.nodes_visited <= inner.max(1) + chains, "{what}: {} record visits for {inner} inner-node visits", wide.nodes_visited);
        assert!(wide.deepest_stack <= bih::wide::stack_entries(params.max_depth), "{what}: wide stack of {} entries", wide.deepest_stack);
    }
}

// ---------------------------------------------------------------------------------------------
// Structure

#[derive(Default)]
struct Walk {
    seen_nodes: Vec<bool>,
    seen_prims: Vec<u32>,
    leaves: u32,
    empty_leaves: u32,
    depth: u32,
    largest_leaf: u32,
    non_empty_leaves: u32,
}

/// Walks a subtree; returns the union of its primitives' boxes.
fn walk(bih: &Bih, prim_boxes: &[Aabb], params: &BihParams, n: u32, depth: u32, w: &mut Walk) -> Aabb {
    let nodes = &bih.nodes;
    assert!((n as usize) < nodes.len(), "child index {n} out of range");
    assert!(!w.seen_nodes[n as usize], "node {n} reached twice");
    w.seen_nodes[n as usize] = true;
    let node = nodes[n as usize];
    assert!(depth <= params.max_depth, "node {n} at depth {depth} > max_depth {}", params.max_depth);
    if node.is_leaf() {
        let (first, count) = (node.first_primitive(), node.primitive_count());
        w.leaves += 1;
        w.empty_leaves += (count == 0) as u32;
        w.non_empty_leaves += (count > 0) as u32;
        w.depth = w.depth.max(depth);
        w.largest_leaf = w.largest_leaf.max(count);
        assert!((first + count) as usize <= bih.order.len(), "leaf {n} runs past the primitives");
        let mut b = Aabb::EMPTY;
        for pos in first..first + count {
            w.seen_prims[pos as usize] += 1;
            b = b.union(prim_boxes[bih.order[pos as usize] as usize]);
        }
        if count > params.leaf_size && !(params.split == Split::Sah && count <= params.sah_leaf_size) {
            // Oversized leaves are allowed only where the SAH may keep a leaf (up to
            // `sah_leaf_size`), at the depth limit, or when no plane can separate the primitives
            // because their centres coincide.
            let c0 = prim_boxes[bih.order[first as usize] as usize].center();
            let identical = (first..first + count).all(|p| prim_boxes[bih.order[p as usize] as usize].center() == c0);
            assert!(
                depth == params.max_depth || identical,
                "leaf {n} holds {count} > {} primitives at depth {depth} < {}",
                params.leaf_size,
                params.max_depth
            );
        }
        return b;
    }
    let a = node.axis() as usize;
    assert!(a < 3);
    let left = node.left_child();
    assert_eq!(node.right_child(), left + 1);
    let lb = walk(bih, prim_boxes, params, left, depth + 1, w);
    let rb = walk(bih, prim_boxes, params, left + 1, depth + 1, w);
    // Conservative clip planes, and the "never entered" planes of empty children.
    if lb.is_empty() {
        assert_eq!(node.left_max, f32::NEG_INFINITY, "node {n}: empty left child must have left_max -inf");
    } else {
        assert!(node.left_max >= lb.max[a], "node {n}: left_max {} < left subtree max {}", node.left_max, lb.max[a]);
    }
    if rb.is_empty() {
        assert_eq!(node.right_min, f32::INFINITY, "node {n}: empty right child must have right_min +inf");
    } else {
        assert!(node.right_min <= rb.min[a], "node {n}: right_min {} > right subtree min {}", node.right_min, rb.min[a]);
    }
    lb.union(rb)
}

/// Checks every structural invariant; returns the walk for further checks.
fn check_structure(bih: &Bih, prim_boxes: &[Aabb], params: &BihParams) -> Walk {
    let n = prim_boxes.len();
    // order is a permutation.
    assert_eq!(bih.order.len(), n);
    let mut in_order = vec![false; n];
    for &i in &bih.order {
        assert!(!in_order[i as usize], "primitive {i} twice in order");
        in_order[i as usize] = true;
    }
    let bounds = prim_boxes.iter().fold(Aabb::EMPTY, |a, b| a.union(*b));
    assert_eq!(bih.bounds, bounds);

    let mut w = Walk { seen_nodes: vec![false; bih.nodes.len()], seen_prims: vec![0; n], ..Walk::default() };
    walk(bih, prim_boxes, params, 0, 0, &mut w);
    assert!(w.seen_nodes.iter().all(|&s| s), "unreachable nodes");
    assert!(w.seen_prims.iter().all(|&c| c == 1), "a primitive is in no leaf or in several");

    let s = &bih.stats;
    assert_eq!(s.nodes as usize, bih.nodes.len());
    assert_eq!((s.leaves, s.empty_leaves, s.depth, s.largest_leaf), (w.leaves, w.empty_leaves, w.depth, w.largest_leaf));
    assert_eq!(bih.bytes(), 16 * bih.nodes.len());
    w
}

/// Builds a tree over `tris` with `params`, checks every structural invariant and every ray
/// against `expected`; returns the tree, its walk and the rays' check.
fn checked_build(tris: &[Tri], prim_boxes: &[Aabb], params: &BihParams, rays: &[Ray], expected: &[Option<(u32, TriangleHit)>], what: &str) -> (Bih, Walk, RayCheck) {
    let bih = bih::build(prim_boxes, params);
    let walk = check_structure(&bih, prim_boxes, params);
    let check = check_rays(tris, &bih, params, rays, expected, what);
    (bih, walk, check)
}

fn node_bytes(nodes: &[BihNode]) -> &[u8] {
    bytemuck::cast_slice(nodes)
}

// ---------------------------------------------------------------------------------------------
// Tests

const DEPTHS: [u32; 5] = [1, 2, 6, 16, 32];

/// Builds `tris` with several depths and leaf sizes, checks structure and every ray.
fn check_scene(tris: &[Tri], what: &str, seed: u64) -> RayCheck {
    let prim_boxes = boxes(tris);
    let rays = rays(tris, seed);
    let expected: Vec<_> = rays.iter().map(|r| brute_force(tris, r)).collect();
    let mut result = None;
    for split in Split::ALL {
        for max_depth in DEPTHS {
            // 2 is the default leaf size (whose check the caller gets), 1 and 4 its neighbours.
            for leaf_size in [1, 2, 4] {
                // With the SAH, with and without empty-space cuts, with cuts priced (auto, the
                // default: unpriced at these sizes; and at 2), and with leaves the SAH keeps.
                for (empty_cut, empty_cut_price, sah_leaf_size) in if split == Split::Sah { vec![(1.0, CutPrice::Fixed(0.0), 0), (0.3, CutPrice::Auto, 0), (0.3, CutPrice::Fixed(2.0), 0), (0.3, CutPrice::Fixed(0.0), 8)] } else { vec![(1.0, CutPrice::Fixed(0.0), 0)] } {
                    let params = BihParams { max_depth, leaf_size, split, empty_cut, empty_cut_price, sah_leaf_size, ..BihParams::default() };
                    let what = format!("{what} {split:?} depth {max_depth} leaf {leaf_size} empty cut {empty_cut} priced at {empty_cut_price} SAH leaves {sah_leaf_size}");
                    let (_, _, check) = checked_build(tris, &prim_boxes, &params, &rays, &expected, &what);
                    if params == BihParams::default() {
                        result = Some(check);
                    }
                }
            }
        }
    }
    result.unwrap()
}

#[test]
fn params_and_constants() {
    assert_eq!(BihParams::default(), BihParams { max_depth: 32, leaf_size: 2, object_leaf_size: 16, split: Split::Sah, instances: strahl::bih::Instances::Keep, empty_cut: 0.3, empty_cut_price: CutPrice::Auto, sah_leaf_size: 0, triangle_layout: strahl::bih::RecordLayout::Padded, node_layout: strahl::bih::NodeLayout::Packed });
    assert_eq!(LEAF, 3);
    assert_eq!(std::mem::size_of::<BihNode>(), 16);
}

#[test]
fn node_encoding() {
    let inner = BihNode::inner(2, 5, 1.5, -2.0);
    assert!(!inner.is_leaf());
    assert_eq!((inner.axis(), inner.left_child(), inner.right_child()), (2, 5, 6));
    assert_eq!(inner.header, (5 << 2) | 2);
    assert_eq!((inner.left_max, inner.right_min), (1.5, -2.0));

    let leaf = BihNode::leaf(7, 3);
    assert!(leaf.is_leaf());
    assert_eq!(leaf.axis(), LEAF);
    assert_eq!((leaf.first_primitive(), leaf.primitive_count()), (7, 3));
    assert_eq!(leaf.header, (3 << 2) | 3);
    assert_eq!(leaf.left_max.to_bits(), 7);

    let big = BihNode::leaf(123_456_789, (1 << 30) - 1);
    assert_eq!((big.first_primitive(), big.primitive_count()), (123_456_789, (1 << 30) - 1));
    for axis in 0..3 {
        assert_eq!(BihNode::inner(axis, 0, 0.0, 0.0).axis(), axis);
    }
}

#[test]
fn random_soups_match_brute_force() {
    for (n, seed) in [(1, 1), (2, 2), (7, 3), (1000, 4)] {
        let tris = soup(n, seed);
        let check = check_scene(&tris, &format!("soup {n}"), seed + 100);
        // Triangles in general position never tie, so the BIH must give exactly brute force's
        // triangle; and the rays must actually hit something for the test to mean anything.
        assert_eq!(check.ties, 0, "soup {n}: unexpected ties");
        assert!(check.hits > 20, "soup {n}: only {} hits", check.hits);
    }
}

#[test]
fn soup_20000() {
    let tris = soup(20000, 5);
    let prim_boxes = boxes(&tris);
    let params = BihParams::default();
    let bih = bih::build(&prim_boxes, &params);
    eprintln!(
        "soup 20000: build {:.2} ms, {} nodes ({} bytes), {} leaves, depth {}, largest leaf {}",
        bih.stats.build_seconds * 1e3,
        bih.stats.nodes,
        bih.bytes(),
        bih.stats.leaves,
        bih.stats.depth,
        bih.stats.largest_leaf
    );
    check_structure(&bih, &prim_boxes, &params);

    let rays = rays(&tris, 105);
    let expected: Vec<_> = rays.iter().map(|r| brute_force(&tris, r)).collect();
    let check = check_rays(&tris, &bih, &params, &rays, &expected, "soup 20000");
    assert_eq!(check.ties, 0);
    assert!(check.hits > rays.len() / 4, "only {} of {} rays hit", check.hits, rays.len());
    // The hierarchy must actually cull: a ray sees a small fraction of the leaves.
    let mean_leaves = check.leaves_visited as f64 / rays.len() as f64;
    let mean_nodes = check.nodes_visited as f64 / rays.len() as f64;
    eprintln!("soup 20000: {mean_nodes:.1} nodes, {mean_leaves:.1} leaves visited per ray (any-hit-free full traversal)");
    assert!(mean_leaves < 0.05 * bih.stats.leaves as f64, "{mean_leaves} leaves per ray of {}", bih.stats.leaves);
}

#[test]
fn closest_hit_culls_work() {
    // With a real closest-hit callback, far subtrees are skipped once a hit is found.
    let tris = soup(20000, 6);
    let prim_boxes = boxes(&tris);
    let params = BihParams::default();
    let bih = bih::build(&prim_boxes, &params);
    let ordered = reordered(&tris, &bih);
    let mut rng = Rng(99);
    let (mut closest_nodes, mut all_nodes) = (0u64, 0u64);
    for _ in 0..500 {
        let origin = Vec3::splat(30.0) * rng.direction();
        let ray = Ray::new(origin, (rng.in_box(&bih.bounds) - origin).normalize());
        let full = bih::traverse(&bih.nodes, 0, &bih.bounds, &ray, params.max_depth, |_, _, t| t);
        let culled = bih::traverse(&bih.nodes, 0, &bih.bounds, &ray, params.max_depth, |first, count, mut tmax| {
            for i in first..first + count {
                let [p0, p1, p2] = ordered[i as usize];
                if let Some(h) = intersect_triangle(&ray, p0, p1, p2, tmax) {
                    tmax = h.t;
                }
            }
            tmax
        });
        assert!(culled.nodes_visited <= full.nodes_visited);
        assert!(culled.leaves_visited <= culled.nodes_visited);
        closest_nodes += culled.nodes_visited as u64;
        all_nodes += full.nodes_visited as u64;
    }
    eprintln!("closest-hit traversal visits {closest_nodes} nodes, full traversal {all_nodes}");
    assert!(closest_nodes * 2 < all_nodes, "closest-hit culling saves too little: {closest_nodes} vs {all_nodes}");

    // An any-hit callback that returns -inf stops at the first leaf with a hit.
    let ray = Ray::new(Vec3::new(-30.0, 0.1, 0.2), Vec3::X);
    let mut calls = 0;
    bih::traverse(&bih.nodes, 0, &bih.bounds, &ray, params.max_depth, |_, _, _| {
        calls += 1;
        f32::NEG_INFINITY
    });
    assert_eq!(calls, 1);
}

#[test]
fn duplicates_match_brute_force() {
    let tris = duplicates();
    check_scene(&tris, "duplicates", 201);
    // Identical centres can't be split: one leaf holds them all.
    let bih = bih::build(&boxes(&tris), &BihParams::default());
    assert_eq!(bih.nodes.len(), 1);
    assert_eq!(bih.stats.largest_leaf, 500);
}

#[test]
fn planar_matches_brute_force() {
    let tris = planar();
    let check = check_scene(&tris, "planar", 202);
    assert!(check.hits > 100);
}

#[test]
fn zero_area_matches_brute_force() {
    let tris = zero_area();
    let check = check_scene(&tris, "zero area", 203);
    assert!(check.hits > 20);
}

#[test]
fn slivers_match_brute_force() {
    let tris = slivers();
    let check = check_scene(&tris, "slivers", 204);
    assert!(check.hits > 100);
}

#[test]
fn grid_matches_brute_force() {
    // Axis-aligned rays from grid coordinates run exactly along clip planes and hit shared edges:
    // the 0 * inf = NaN and tie cases.
    let tris = grid();
    let check = check_scene(&tris, "grid", 205);
    assert!(check.hits > 1000);
    eprintln!("grid: {} hits, {} ties", check.hits, check.ties);
}

/// Closest-hit traversal work (nodes visited + triangles tested) of `rays`, summed.
fn closest_hit_work(tris: &[Tri], bih: &Bih, rays: &[Ray]) -> u64 {
    let ordered = reordered(tris, bih);
    let mut work = 0u64;
    for ray in rays {
        let stats = bih::traverse(&bih.nodes, 0, &bih.bounds, ray, 32, |first, count, mut tmax| {
            work += count as u64;
            for i in first..first + count {
                let [p0, p1, p2] = ordered[i as usize];
                if let Some(h) = intersect_triangle(ray, p0, p1, p2, tmax) {
                    tmax = h.t;
                }
            }
            tmax
        });
        work += stats.nodes_visited as u64;
    }
    work
}

/// A mesh's triangles as corner positions.
fn mesh_triangles(m: &strahl::scene::Mesh) -> impl Iterator<Item = Tri> + '_ {
    m.triangles.iter().map(|t| t.map(|i| m.positions[i as usize]))
}

/// The "teapot in a stadium": a dense cluster of small triangles inside a large, sparse room,
/// where splitting the middle of space wastes levels on empty room and the SAH should not.
fn cluster_in_a_room() -> Vec<Tri> {
    let mut tris = soup(3000, 41).into_iter().map(|t| t.map(|p| 0.02 * p + Vec3::new(3.0, -4.0, 2.0))).collect::<Vec<_>>();
    let c = |x: f32, y: f32, z: f32| 10.0 * Vec3::new(x, y, z);
    for (a, b, d) in [(c(-1., -1., -1.), c(1., -1., -1.), c(1., -1., 1.)), (c(-1., -1., -1.), c(1., -1., 1.), c(-1., -1., 1.)), (c(-1., 1., -1.), c(1., 1., 1.), c(1., 1., -1.)), (c(-1., -1., -1.), c(-1., 1., -1.), c(-1., 1., 1.))] {
        tris.push([a, b, d]);
    }
    tris
}

#[test]
fn sah_trees_cost_less_and_trace_the_same_hits() {
    let monkey = strahl::scene::Scene::load(std::path::Path::new("scenes/monkey.toml")).unwrap();
    let monkey: Vec<Tri> = monkey.meshes.iter().flat_map(mesh_triangles).collect();
    for (tris, what, at_most) in [(soup(20000, 5), "soup 20000", 0.95), (cluster_in_a_room(), "cluster in a room", 0.8), (monkey, "monkey", 0.7)] {
        let prim_boxes = boxes(&tris);
        let rays = rays(&tris, 401);
        let expected: Vec<_> = rays.iter().map(|r| brute_force(&tris, r)).collect();
        let build = |split| checked_build(&tris, &prim_boxes, &BihParams { split, ..BihParams::default() }, &rays, &expected, &format!("{what} {split:?}")).0;
        let (global, sah) = (build(Split::Global), build(Split::Sah));
        let (eg, es) = (global.expected_work(), sah.expected_work());
        let (wg, ws) = (closest_hit_work(&tris, &global, &rays), closest_hit_work(&tris, &sah, &rays));
        eprintln!("{what}: expected work global {eg:.1} sah {es:.1}; closest-hit work global {wg} sah {ws} ({:.3})", ws as f64 / wg as f64);
        // The SAH minimises the expected cost greedily, node by node, so its tree must come out
        // cheaper by that measure; and on the rays themselves at least as cheap, clearly so where
        // the middle split wastes levels (the cluster) or follows no shape (the mesh).
        assert!(es < eg, "{what}: the SAH tree's expected work {es} is not below the global tree's {eg}");
        assert!((ws as f64) <= at_most * wg as f64, "{what}: SAH closest-hit work {ws} above {at_most} × global's {wg}");
    }
}

/// A sphere's shell (spheres1's largest mesh) and the monkey: shapes whose BIH regions, clipped on
/// one axis per level, stay far larger than their triangles on the other two. Empty-space cuts
/// must appear there, leave every hit as it was, and cut the closest-hit work.
#[test]
fn empty_space_cuts_clip_empty_slabs_and_cut_the_work() {
    let mesh = |scene: &str| {
        let s = strahl::scene::Scene::load(std::path::Path::new(&format!("scenes/{scene}.toml"))).unwrap();
        mesh_triangles(s.meshes.iter().max_by_key(|m| m.triangles.len()).unwrap()).collect::<Vec<Tri>>()
    };
    for (what, tris) in [("sphere", mesh("spheres1")), ("monkey", mesh("monkey"))] {
        let prim_boxes = boxes(&tris);
        let rays = rays(&tris, 77);
        let expected: Vec<_> = rays.iter().map(|r| brute_force(&tris, r)).collect();
        let build = |empty_cut, empty_cut_price| {
            let params = BihParams { empty_cut, empty_cut_price: CutPrice::Fixed(empty_cut_price), ..BihParams::default() };
            let (bih, walk, _) = checked_build(&tris, &prim_boxes, &params, &rays, &expected, &format!("{what} empty cut {empty_cut} priced at {empty_cut_price}"));
            (closest_hit_work(&tris, &bih, &rays), walk.empty_leaves, bih.stats.depth, bih.nodes.len())
        };
        let (plain, plain_empty, plain_depth, plain_nodes) = build(1.0, 0.0);
        let (cut, cut_empty, cut_depth, cut_nodes) = build(0.3, 0.0);
        let (priced, priced_empty, _, priced_nodes) = build(0.3, 2.0);
        eprintln!("{what}: closest-hit work {plain} without cuts, {cut} with ({:.3}); {cut_empty} cuts; depth {plain_depth} -> {cut_depth}", cut as f64 / plain as f64);
        eprintln!("{what}: priced at 2, work {priced}, {priced_empty} cuts, nodes {plain_nodes} / {priced_nodes} / {cut_nodes}");
        assert_eq!(plain_empty, 0, "{what}: without cuts no leaf is empty");
        assert!(cut_empty > 0, "{what}: no empty-space cut");
        assert!(cut < plain, "{what}: cuts did not lower the work ({cut} >= {plain})");
        // Pricing keeps the cuts that spare many triangle tests and drops the rest: fewer cuts
        // and nodes, yet still less work than no cuts at all.
        assert!(priced_empty > 0 && priced_empty < cut_empty, "{what}: {priced_empty} priced cuts against {cut_empty}");
        assert!(priced_nodes < cut_nodes, "{what}: priced tree {priced_nodes} nodes, unpriced {cut_nodes}");
        assert!(priced < plain, "{what}: priced cuts did not lower the work ({priced} >= {plain})");
    }
}

/// The SAH's leaf termination (`BihParams::sah_leaf_size`) on the sphere shell, the monkey and a
/// random soup: it keeps leaves of up to the limit where their split would not pay, so the tree
/// has fewer nodes for about the same work, every hit as it was. Where it can't act (a limit at
/// or below the leaf size, or the global heuristic, which has no cost model) the tree is the
/// default's, node for node.
#[test]
fn sah_leaves_keep_nodes_whose_split_does_not_pay() {
    let mesh = |scene: &str| {
        let s = strahl::scene::Scene::load(std::path::Path::new(&format!("scenes/{scene}.toml"))).unwrap();
        mesh_triangles(s.meshes.iter().max_by_key(|m| m.triangles.len()).unwrap()).collect::<Vec<Tri>>()
    };
    for (what, tris) in [("sphere", mesh("spheres1")), ("monkey", mesh("monkey")), ("soup", soup(3000, 21))] {
        let prim_boxes = boxes(&tris);
        let rays = rays(&tris, 78);
        let expected: Vec<_> = rays.iter().map(|r| brute_force(&tris, r)).collect();
        let build = |params: BihParams| {
            let (bih, _, _) = checked_build(&tris, &prim_boxes, &params, &rays, &expected, &format!("{what} {params}"));
            let work = closest_hit_work(&tris, &bih, &rays);
            (bih, work)
        };
        let (plain, plain_work) = build(BihParams::default());
        for split in Split::ALL {
            for sah_leaf_size in [1, 2] {
                let base = BihParams { split, ..BihParams::default() };
                let (same, _) = build(BihParams { sah_leaf_size, ..base });
                assert_eq!(same.nodes, bih::build(&prim_boxes, &base).nodes, "{what}: {split:?} tree changed by SAH leaves of {sah_leaf_size}");
            }
        }
        let global = BihParams { split: Split::Global, ..BihParams::default() };
        let (kept, _) = build(BihParams { sah_leaf_size: 8, ..global });
        assert_eq!(kept.nodes, bih::build(&prim_boxes, &global).nodes, "{what}: the global heuristic has no SAH leaves");
        for limit in [4, 8] {
            let (kept, work) = build(BihParams { sah_leaf_size: limit, ..BihParams::default() });
            let ratio = kept.nodes.len() as f64 / plain.nodes.len() as f64;
            let work_ratio = work as f64 / plain_work as f64;
            eprintln!("{what}: SAH leaves up to {limit}: nodes {} -> {} ({ratio:.3}), closest-hit work {plain_work} -> {work} ({work_ratio:.3}), largest leaf {}", plain.nodes.len(), kept.nodes.len(), kept.stats.largest_leaf);
            assert!(kept.stats.largest_leaf > 2 && kept.stats.largest_leaf <= limit, "{what}: largest leaf {} with SAH leaves up to {limit}", kept.stats.largest_leaf);
            assert!(ratio < 0.8, "{what}: SAH leaves up to {limit} kept {ratio:.3} of the nodes");
            assert!(work_ratio < 1.05, "{what}: SAH leaves up to {limit} cost {work_ratio:.3} the work");
        }
    }
}

#[test]
fn depth_limit_is_respected() {
    let tris = soup(5000, 8);
    let prim_boxes = boxes(&tris);
    for split in Split::ALL {
        for max_depth in DEPTHS {
            for leaf_size in [1, 2, 4, 16] {
                let params = BihParams { max_depth, leaf_size, split, ..BihParams::default() };
                let bih = bih::build(&prim_boxes, &params);
                check_structure(&bih, &prim_boxes, &params);
                assert!(bih.stats.depth <= max_depth);
                if max_depth <= 6 {
                    // 5000 primitives can't fit leaves of <= 16 below depth 6: the limit must bind.
                    assert_eq!(bih.stats.depth, max_depth, "{split:?}");
                }
            }
        }
    }
}

#[test]
fn deterministic_across_runs_and_threads() {
    // 50000 primitives: enough for the SAH's parallel binning near the root (from 32768).
    let tris = soup(50000, 9);
    let prim_boxes = boxes(&tris);
    for split in Split::ALL {
        deterministic(&prim_boxes, &BihParams { split, ..BihParams::default() });
    }
}

fn deterministic(prim_boxes: &[Aabb], params: &BihParams) {
    let a = bih::build(prim_boxes, params);
    let b = bih::build(prim_boxes, params);
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| bih::build(prim_boxes, params));
    let three = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap().install(|| bih::build(prim_boxes, params));
    for (other, what) in [(&b, "second build"), (&one, "1 thread"), (&three, "3 threads")] {
        let what = format!("{:?} {what}", params.split);
        assert!(node_bytes(&a.nodes) == node_bytes(&other.nodes), "{what}: nodes differ");
        assert_eq!(a.order, other.order, "{what}: order differs");
        assert_eq!(a.bounds, other.bounds);
        assert_eq!(counts(&a.stats), counts(&other.stats), "{what}: stats differ");
    }
}

/// Stats without the build time, which legitimately differs between builds.
fn counts(s: &BihStats) -> BihStats {
    BihStats { build_seconds: 0.0, ..s.clone() }
}

#[test]
fn zero_primitives() {
    let bih = bih::build(&[], &BihParams::default());
    assert_eq!(bih.nodes.len(), 1);
    let root = bih.nodes[0];
    assert!(root.is_leaf());
    assert_eq!(root.primitive_count(), 0);
    assert!(bih.order.is_empty());
    assert_eq!(bih.bounds, Aabb::EMPTY);
    assert_eq!((bih.stats.nodes, bih.stats.leaves, bih.stats.empty_leaves, bih.stats.depth, bih.stats.largest_leaf), (1, 1, 1, 0, 0));
    let ray = Ray::new(Vec3::ZERO, Vec3::X);
    assert_eq!(bih::closest_triangle(&bih.nodes, &bih.bounds, &[], &ray, 32), None);
    let stats = bih::traverse(&bih.nodes, 0, &bih.bounds, &ray, 32, |_, count, t| {
        assert_eq!(count, 0);
        t
    });
    assert!(stats.nodes_visited <= 1);
}

#[test]
fn one_primitive() {
    let tri = [Vec3::new(0.0, 0.0, 1.0), Vec3::new(1.0, 0.0, 1.0), Vec3::new(0.0, 1.0, 1.0)];
    let prim_boxes = boxes(&[tri]);
    let params = BihParams::default();
    let bih = bih::build(&prim_boxes, &params);
    check_structure(&bih, &prim_boxes, &params);
    assert_eq!(bih.nodes, vec![BihNode::leaf(0, 1)]);
    assert_eq!(bih.order, vec![0]);
    assert_eq!(bih.bounds, prim_boxes[0]);

    let hit = bih::closest_triangle(&bih.nodes, &bih.bounds, &[tri], &Ray::new(Vec3::new(0.25, 0.25, 0.0), Vec3::Z), 32);
    let (pos, h) = hit.expect("ray through the triangle must hit");
    assert_eq!(pos, 0);
    assert!((h.t - 1.0).abs() < 1e-6);
    let miss = bih::closest_triangle(&bih.nodes, &bih.bounds, &[tri], &Ray::new(Vec3::new(0.25, 0.25, 0.0), -Vec3::Z), 32);
    assert_eq!(miss, None);
}

#[test]
fn relocation_offsets_inner_children_only() {
    let tris = soup(300, 10);
    let prim_boxes = boxes(&tris);
    let params = BihParams::default();
    let bih = bih::build(&prim_boxes, &params);
    assert!(bih.stats.leaves > 10);
    let base = 1000;
    let moved = bih.relocated_nodes(base);
    assert_eq!(moved.len(), bih.nodes.len());
    for (m, n) in moved.iter().zip(&bih.nodes) {
        if n.is_leaf() {
            assert_eq!(node_bytes(&[*m]), node_bytes(&[*n]), "leaves must not change");
        } else {
            assert_eq!(m.axis(), n.axis());
            assert_eq!(m.left_child(), n.left_child() + base);
            assert_eq!((m.left_max, m.right_min), (n.left_max, n.right_min));
        }
    }
    assert_eq!(bih.relocated_nodes(0), bih.nodes);

    // The relocated tree, placed at `base` in a shared buffer, traverses the same.
    let mut shared = vec![BihNode::leaf(0, 0); base as usize];
    shared.extend(&moved);
    let mut rng = Rng(77);
    for _ in 0..200 {
        let origin = 30.0 * rng.direction();
        let ray = Ray::new(origin, (rng.in_box(&bih.bounds) - origin).normalize());
        let mut a = Vec::new();
        let mut b = Vec::new();
        let sa = bih::traverse(&bih.nodes, 0, &bih.bounds, &ray, 32, |f, c, t| {
            a.push((f, c));
            t
        });
        let sb = bih::traverse(&shared, base, &bih.bounds, &ray, 32, |f, c, t| {
            b.push((f, c));
            t
        });
        assert_eq!(a, b);
        assert_eq!(sa, sb);
    }
}

#[test]
fn large_input_is_not_pathological() {
    let tris = soup(200_000, 12);
    let prim_boxes = boxes(&tris);
    for split in Split::ALL {
        large_input(&tris, &prim_boxes, &BihParams { split, ..BihParams::default() });
    }
}

fn large_input(tris: &[Tri], prim_boxes: &[Aabb], params: &BihParams) {
    let params = *params;
    let bih = bih::build(prim_boxes, &params);
    let s = &bih.stats;
    eprintln!(
        "soup 200000, {:?}: build {:.2} ms, {} nodes ({} bytes), {} leaves, depth {}, largest leaf {}",
        params.split,
        s.build_seconds * 1e3,
        s.nodes,
        bih.bytes(),
        s.leaves,
        s.depth,
        s.largest_leaf
    );
    let w = check_structure(&bih, prim_boxes, &params);
    assert!(s.depth <= params.max_depth);
    let mean_leaf = tris.len() as f64 / w.non_empty_leaves as f64;
    eprintln!("soup 200000, {:?}: mean leaf size {mean_leaf:.2}", params.split);
    assert!(mean_leaf <= 2.0 * params.leaf_size as f64, "{:?}: mean leaf size {mean_leaf}", params.split);
}


/// Rays lying exactly in a face plane of the root box, parallel to it (e.g. along the edge of a
/// flat scene). They touch primitives on that face; `Aabb::clip` must treat the 0 * inf = NaN
/// slab bound as unbounded rather than as a miss.
#[test]
fn rays_in_a_face_of_the_root_box() {
    for (tris, what, seed) in [(soup(1, 1), "soup 1", 301), (soup(1000, 4), "soup 1000", 302), (grid(), "grid", 303), (planar(), "planar", 304)] {
        let prim_boxes = boxes(&tris);
        let scene = prim_boxes.iter().fold(Aabb::EMPTY, |a, b| a.union(*b));
        let rays: Vec<Ray> = all_rays(&tris, seed).into_iter().filter(|r| in_root_face(r, &scene)).collect();
        assert!(rays.len() > 50, "{what}: only {} face rays", rays.len());
        let expected: Vec<_> = rays.iter().map(|r| brute_force(&tris, r)).collect();
        for split in Split::ALL {
            let params = BihParams { split, ..BihParams::default() };
            let bih = bih::build(&prim_boxes, &params);
            check_rays(&tris, &bih, &params, &rays, &expected, &format!("{what} {split:?} face rays"));
        }
    }
}

/// Next representable f32 above a positive finite `x`.
fn next_up(x: f32) -> f32 {
    f32::from_bits(x.to_bits() + 1)
}

#[test]
fn centres_one_ulp_apart_still_split() {
    // Two point primitives one ulp apart on x: the root candidate box spans just those two
    // floats and, for half of them (even mantissa), the midpoint rounds onto the lower one, so
    // "centre < plane" puts both on the right however often the split is retried. The build must
    // still separate them (a 2-primitive leaf with leaf_size 1 would break the "oversized leaves
    // only for identical centres" invariant that check_structure asserts).
    for split in Split::ALL {
        centres_one_ulp_apart(&BihParams { max_depth: 32, leaf_size: 1, split, ..BihParams::default() });
    }
}

fn centres_one_ulp_apart(params: &BihParams) {
    let params = *params;
    let mut rng = Rng(31);
    for _ in 0..200 {
        let x = rng.range(0.5, 1000.0);
        let prim_boxes = [x, next_up(x)].map(|x| Aabb::from_points([Vec3::new(x, 2.0, 3.0)]));
        let bih = bih::build(&prim_boxes, &params);
        check_structure(&bih, &prim_boxes, &params);
        assert_eq!((bih.stats.leaves, bih.stats.largest_leaf), (2, 1), "x = {x}");
    }

    // Centres far from the origin on x (coarse ulps there) that differ only slightly on y: x stays
    // the candidate's longest axis unless the candidate is clamped to the centres.
    for k in 0..50 {
        let x = 1000.0 + k as f32;
        let prim_boxes: Vec<Aabb> = (0..4)
            .map(|i| Aabb { min: Vec3::new(x - 500.0, 1e-7 * i as f32, 0.0), max: Vec3::new(x + 500.0, 1e-7 * i as f32, 0.0) })
            .collect();
        let bih = bih::build(&prim_boxes, &params);
        check_structure(&bih, &prim_boxes, &params);
        assert_eq!((bih.stats.leaves, bih.stats.largest_leaf), (4, 1));
    }
}

/// The wide records' encoding (src/layout.rs `WideBihNode`), on hand-made trees.
#[test]
fn wide_record_encoding() {
    use strahl::layout::wide::{INNER, MAX_LEAF, NO_SPLIT};
    // Root splits x; its left child is a leaf of 2, its right child splits y into leaves of 1 and 3.
    let nodes = [BihNode::inner(0, 1, 0.5, 0.25), BihNode::leaf(0, 2), BihNode::inner(1, 3, 2.0, 1.5), BihNode::leaf(2, 1), BihNode::leaf(3, 3)];
    let records = bih::wide::collapse(&nodes, 0, 7);
    assert_eq!(records.len(), 1, "two levels fit one record");
    let r = records[0];
    assert_eq!((r.top_left_max, r.top_right_min, r.right_left_max, r.right_right_min), (0.5, 0.25, 2.0, 1.5));
    assert_eq!(r.axes, NO_SPLIT << 2 | 1 << 4, "top x, the left half one leaf, the right half split on y");
    assert_eq!([r.slot(0), r.slot(1), r.slot(2), r.slot(3)], [(0, 2), (0, 0), (2, 1), (3, 3)]);
    // Three levels: the grandchildren that are inner nodes get records of their own, placed
    // after `base` (absolute indices).
    let deep = [
        BihNode::inner(2, 1, 1.0, 0.0),
        BihNode::inner(0, 3, 1.0, 0.0),
        BihNode::leaf(4, 2),
        BihNode::inner(1, 5, 1.0, 0.0),
        BihNode::leaf(2, 2),
        BihNode::leaf(0, 1),
        BihNode::leaf(1, 1),
    ];
    let records = bih::wide::collapse(&deep, 0, 10);
    assert_eq!(records.len(), 2);
    assert_eq!(records[0].slot(0), (11, INNER), "slot 0 names record 11: node 3's own record");
    assert_eq!([records[0].slot(1), records[0].slot(2), records[0].slot(3)], [(2, 2), (4, 2), (0, 0)]);
    assert_eq!([records[1].slot(0), records[1].slot(1), records[1].slot(2), records[1].slot(3)], [(0, 1), (0, 0), (1, 1), (0, 0)]);
    assert_eq!(records[1].axes, 1 | NO_SPLIT << 2 | NO_SPLIT << 4, "node 3 splits y; its children are leaves");
    // A tree that is one leaf of 1100 primitives: a chain of two records without planes, four
    // slots of up to MAX_LEAF each, the first record's last slot naming the second.
    let records = bih::wide::collapse(&[BihNode::leaf(0, 1100)], 0, 0);
    assert_eq!(records.len(), 2);
    let m = MAX_LEAF;
    assert_eq!([records[0].slot(0), records[0].slot(1), records[0].slot(2), records[0].slot(3)], [(0, m), (m, m), (2 * m, m), (1, INNER)]);
    assert_eq!([records[1].slot(0), records[1].slot(1)], [(3 * m, m), (4 * m, 1100 - 4 * m)]);
    assert_eq!((records[1].slot(2).1, records[1].slot(3).1), (0, 0));
    assert!(records.iter().all(|r| r.axes == NO_SPLIT | NO_SPLIT << 2 | NO_SPLIT << 4));
    assert_eq!(bih::wide::stack_entries(32), 51);
}

#[test]
fn the_automatic_cut_price_prices_large_trees_only() {
    // Soups leave empty slabs at every scale, so their trees get cuts and a price changes them.
    let small = boxes(&soup(2000, 11));
    let large = boxes(&soup(CutPrice::AUTO_FROM, 12));
    let build = |prim_boxes: &[Aabb], price| bih::build(prim_boxes, &BihParams { empty_cut_price: price, ..BihParams::default() }).nodes;
    assert_eq!(build(&small, CutPrice::Auto), build(&small, CutPrice::Fixed(0.0)), "a tree under AUTO_FROM primitives is unpriced");
    assert_ne!(build(&small, CutPrice::Auto), build(&small, CutPrice::Fixed(CutPrice::AUTO_PRICE)));
    assert_eq!(build(&large, CutPrice::Auto), build(&large, CutPrice::Fixed(CutPrice::AUTO_PRICE)), "a tree of AUTO_FROM primitives is priced");
    assert_ne!(build(&large, CutPrice::Auto), build(&large, CutPrice::Fixed(0.0)));
    assert_eq!(CutPrice::Auto.for_tree(CutPrice::AUTO_FROM - 1), 0.0);
    assert_eq!("auto".parse::<CutPrice>(), Ok(CutPrice::Auto));
    assert_eq!("2.5".parse::<CutPrice>(), Ok(CutPrice::Fixed(2.5)));
    assert!("cheap".parse::<CutPrice>().is_err());
    assert_eq!(BihParams::default().to_string(), "max depth 32, leaf size 2, object leaf size 16, sah split, instances keep, empty cut 0.3 priced at 2 from 65536 primitives, packed nodes");
}
