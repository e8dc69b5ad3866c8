//! Two-level closest-hit and any-hit queries, mirroring `glsl/scene_trace.glsl`.

use glam::{DVec3, DVec4, Vec3, Vec4};

use crate::bih::{self, NodeLayout};
use crate::geometry::{intersect_triangle_with, Aabb, Ray};
use crate::layout::{GpuInstance, TrianglePositions};
use crate::robust::{gamma, RayOffset, Robustness};
use crate::render::{Accel, SceneData};

/// A hit as the GPU's `Hit` reports it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RefHit {
    pub t: f32,
    /// Global triangle index (BIH order).
    pub triangle: u32,
    /// Instance index (object-BIH order).
    pub instance: u32,
    pub u: f32,
    pub v: f32,
}

/// The exact answer to a closest-hit query: what [`exact_closest_hit`] finds.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ExactHit {
    pub t: f64,
    /// Global triangle index (BIH order).
    pub triangle: u32,
    /// Instance index (object-BIH order).
    pub instance: u32,
    /// The hit's smallest barycentric coordinate: how far inside its triangle, in fractions of
    /// it, the ray passes (rounding decides hits near 0).
    pub min_barycentric: f64,
}

/// Closest hit in `[ray.tmin, ray.tmax]` over every triangle of every instance, brute force in
/// f64 (world space, each f32 vertex through its instance's f32 object-to-world rows in f64):
/// the oracle the hard-case suite (case 24) and the peer cross-check judge traversals by. Its
/// own error is ~2^-50 relative, far below the f32 tests it judges.
pub fn exact_closest_hit(data: &SceneData, ray: &Ray) -> Option<ExactHit> {
    let mut best: Option<ExactHit> = None;
    for (instance, inst) in data.instances.iter().enumerate() {
        let to_world = object_to_world_f64(inst);
        let mesh = &data.meshes[inst.mesh as usize];
        for triangle in mesh.first_triangle..mesh.first_triangle + mesh.triangle_count {
            let Some((t, min_barycentric)) = exact_crossing(ray, &to_world, &data.triangle_positions[triangle as usize]) else { continue };
            let in_range = t >= ray.tmin as f64 && t <= ray.tmax as f64;
            if min_barycentric >= 0.0 && in_range && best.map_or(true, |b| t < b.t) {
                best = Some(ExactHit { t, triangle, instance: instance as u32, min_barycentric });
            }
        }
    }
    best
}

/// The ray against one triangle of one instance, in f64 as [`exact_closest_hit`] does: the t
/// of the ray's crossing with the triangle's plane and the crossing's smallest barycentric
/// (negative outside the triangle: by how much, in fractions of it, a hit there misses). `None`
/// for a ray parallel to the plane or indices the scene lacks.
pub fn exact_triangle(data: &SceneData, ray: &Ray, triangle: u32, instance: u32) -> Option<(f64, f64)> {
    let inst = data.instances.get(instance as usize)?;
    exact_crossing(ray, &object_to_world_f64(inst), data.triangle_positions.get(triangle as usize)?)
}

/// The instance's object-to-world rows, widened to f64 once per instance.
fn object_to_world_f64(inst: &GpuInstance) -> [DVec4; 3] {
    [inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2].map(|r| Vec4::from(r).as_dvec4())
}

/// Möller–Trumbore in f64 on the triangle placed by `to_world`: (t, smallest barycentric).
fn exact_crossing(ray: &Ray, to_world: &[DVec4; 3], tp: &TrianglePositions) -> Option<(f64, f64)> {
    let xf = |p: Vec3| {
        let p = p.as_dvec3().extend(1.0);
        DVec3::new(to_world[0].dot(p), to_world[1].dot(p), to_world[2].dot(p))
    };
    let (o, d) = (ray.origin.as_dvec3(), ray.direction.as_dvec3());
    let [p0, p1, p2] = tp.corners().map(xf);
    let e1 = p1 - p0;
    let e2 = p2 - p0;
    let pv = d.cross(e2);
    let det = e1.dot(pv);
    if det == 0.0 {
        return None;
    }
    let s = o - p0;
    let u = s.dot(pv) / det;
    let q = s.cross(e1);
    let v = d.dot(q) / det;
    Some((e2.dot(q) / det, u.min(v).min(1.0 - u - v)))
}

fn transform_point(r: &[[f32; 4]; 3], p: Vec3) -> Vec3 {
    let row = |i: usize| Vec4::from(r[i]);
    Vec3::new(row(0).truncate().dot(p) + r[0][3], row(1).truncate().dot(p) + r[1][3], row(2).truncate().dot(p) + r[2][3])
}

fn transform_vector(r: &[[f32; 4]; 3], d: Vec3) -> Vec3 {
    let row = |i: usize| Vec4::from(r[i]).truncate();
    Vec3::new(row(0).dot(d), row(1).dot(d), row(2).dot(d))
}

struct Query<'a> {
    data: &'a SceneData,
    accel: Accel,
    any: bool,
    robust: Robustness,
    best: Option<RefHit>,
    work: TraversalWork,
}

/// The traversal work of one query, by kind: what the GPU kernel counts as one number (its
/// `work`: every node visit and triangle test), split so that a profile can tell whether the
/// time goes into walking the tree or into testing triangles.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TraversalWork {
    /// Inner BIH nodes visited, at both levels (with `NodeLayout::Wide`: records visited).
    pub inner_nodes: u32,
    /// Leaves visited, at both levels (none with `NodeLayout::Wide`: a record's slots hold its
    /// leaves, which cost no fetch of their own).
    pub leaves: u32,
    /// Triangles tested.
    pub triangles: u32,
}

impl TraversalWork {
    /// The GPU kernel's count: nodes visited plus triangles tested.
    pub fn total(&self) -> u32 {
        self.inner_nodes + self.leaves + self.triangles
    }

}

/// One BIH of `data` traversed as the GPU's storage buffer holds it: the binary nodes from
/// `root`, or with `NodeLayout::Wide` the wide records from `wide_root` (the same leaves in the
/// same order). Returns the node visits as the kernel counts them: a record visit is one inner
/// node (its slots hold the leaves, which are not fetched on their own).
#[allow(clippy::too_many_arguments)]
fn traverse_tree(data: &SceneData, root: u32, wide_root: u32, bounds: &Aabb, ray: &Ray, margin: bool, leaf: impl FnMut(u32, u32, f32) -> f32) -> TraversalWork {
    if data.node_layout() == NodeLayout::Wide {
        let stats = bih::wide::traverse_wide(&data.wide_nodes, wide_root, bounds, ray, margin, leaf);
        TraversalWork { inner_nodes: stats.nodes_visited, leaves: 0, triangles: 0 }
    } else {
        let stats = bih::traverse::traverse_with(&data.nodes, root, bounds, ray, data.max_depth, margin, leaf);
        TraversalWork { inner_nodes: stats.nodes_visited - stats.leaves_visited, leaves: stats.leaves_visited, triangles: 0 }
    }
}

impl Query<'_> {
    /// Tests mesh-local triangles [first, first + count) of `instance`; returns the new tmax.
    fn faces(&mut self, instance: u32, ray: &Ray, first: u32, count: u32, mut tmax: f32) -> f32 {
        let mesh = &self.data.meshes[self.data.instances[instance as usize].mesh as usize];
        for i in first..first + count {
            let tri = mesh.first_triangle + i;
            let p = &self.data.triangle_positions[tri as usize];
            self.work.triangles += 1;
            let [p0, p1, p2] = p.corners();
            if let Some(h) = intersect_triangle_with(&self.robust, ray, p0, p1, p2, tmax) {
                tmax = h.t;
                self.best = Some(RefHit { t: h.t, triangle: tri, instance, u: h.u, v: h.v });
                if self.any {
                    return f32::NEG_INFINITY;
                }
            }
        }
        tmax
    }

    fn instance(&mut self, instance: u32, world: &Ray, tmax: f32) -> f32 {
        let inst = &self.data.instances[instance as usize];
        let w2o = [inst.world_to_object_0, inst.world_to_object_1, inst.world_to_object_2];
        let mut ray = Ray { origin: transform_point(&w2o, world.origin), direction: transform_vector(&w2o, world.direction), tmin: world.tmin, tmax };
        // pbrt-v4 Transform::ApplyInverse(Ray): move the transformed origin forward by `dt` to
        // the edge of its rounding-error box (as glsl/scene_trace.glsl does). The object ray's t
        // is then the world t less dt, so its tmax is shortened by dt (as pbrt shortens tMax) and
        // a hit's t lengthened by dt on the way out. Keeping the world tmax let a shadow ray reach
        // dt past its end: far from the origin (hard case 21) light points were found occluded by
        // their own triangles.
        let mut dt = 0.0;
        if self.robust.ray_offset == RayOffset::ErrorBound {
            let mut e = Vec3::ZERO;
            for (i, row) in w2o.iter().enumerate() {
                let r = Vec4::from(*row);
                e[i] = gamma(3) * (r.truncate().abs().dot(world.origin.abs()) + r.w.abs());
            }
            let len2 = ray.direction.dot(ray.direction);
            if len2 > 0.0 {
                dt = ray.direction.abs().dot(e) / len2;
                ray.origin += ray.direction * dt;
                ray.tmax = tmax - dt;
            }
        }
        let before = self.best;
        let mesh = self.data.meshes[inst.mesh as usize];
        let object_tmax = ray.tmax;
        let result = if self.accel.face_bih() {
            let bounds = Aabb { min: mesh.bounds_min.into(), max: mesh.bounds_max.into() };
            let mut result = object_tmax;
            let margin = self.robust.slab_margin;
            let data = self.data;
            let nodes = traverse_tree(data, mesh.root_node, mesh.wide_root, &bounds, &ray, margin, |first, count, t| {
                result = self.faces(instance, &ray, first, count, t);
                result
            });
            self.work.inner_nodes += nodes.inner_nodes;
            self.work.leaves += nodes.leaves;
            result
        } else {
            self.faces(instance, &ray, 0, mesh.triangle_count, object_tmax)
        };
        if self.best == before {
            // Nothing closer in this instance: the caller's tmax stands, exactly.
            return tmax;
        }
        if let Some(b) = self.best.as_mut() {
            b.t += dt;
        }
        // An any-hit that found something ends with -inf; the caller stops on it.
        if result == f32::NEG_INFINITY { result } else { self.best.map_or(tmax, |b| b.t.min(tmax)) }
    }

    fn objects(&mut self, ray: &Ray, first: u32, count: u32, mut tmax: f32) -> f32 {
        for i in first..first + count {
            // The world box first, as glsl/scene_trace.glsl tests it (not for `linear`).
            if self.accel.object_bih() || self.accel.face_bih() {
                let inst = &self.data.instances[i as usize];
                let world = Aabb { min: inst.world_min.into(), max: inst.world_max.into() };
                if world.clip_with(&Ray { tmax, ..*ray }, self.robust.slab_margin).is_none() {
                    continue;
                }
            }
            tmax = self.instance(i, ray, tmax);
            if tmax == f32::NEG_INFINITY {
                break;
            }
        }
        tmax
    }
}

/// The closest hit (or with `any`, the first hit found) of `ray` in `data`, traversing the levels
/// `accel` selects, and the work done (nodes visited plus triangles tested).
/// Uses the robust defaults ([`Robustness::default`]), as the GPU's default variant does.
pub fn trace_scene(data: &SceneData, ray: &Ray, accel: Accel, any: bool) -> (Option<RefHit>, u32) {
    trace_scene_with(data, ray, accel, any, &Robustness::default())
}

/// `true` when every component of the ray's origin and direction is finite.
pub fn ray_is_finite(ray: &Ray) -> bool {
    ray.origin.is_finite() && ray.direction.is_finite()
}

/// [`trace_scene`] with the robustness knobs `r` (the GPU's `SPEC_WATERTIGHT` … constants).
pub fn trace_scene_with(data: &SceneData, ray: &Ray, accel: Accel, any: bool, r: &Robustness) -> (Option<RefHit>, u32) {
    let (hit, work) = trace_scene_work(data, ray, accel, any, r);
    (hit, work.total())
}

/// [`trace_scene_with`] with the work split by kind.
pub fn trace_scene_work(data: &SceneData, ray: &Ray, accel: Accel, any: bool, r: &Robustness) -> (Option<RefHit>, TraversalWork) {
    let mut q = Query { data, accel, any, robust: *r, best: None, work: TraversalWork::default() };
    if data.instances.is_empty() || (r.reject_non_finite && !ray_is_finite(ray)) {
        return (None, q.work);
    }
    if accel.object_bih() {
        let nodes = traverse_tree(data, data.object_root, data.object_wide_root, &data.bounds, ray, r.slab_margin, |first, count, t| q.objects(ray, first, count, t));
        q.work.inner_nodes += nodes.inner_nodes;
        q.work.leaves += nodes.leaves;
    } else {
        q.objects(ray, 0, data.instances.len() as u32, ray.tmax);
    }
    (q.best, q.work)
}
