//! The hard-case suite of `../shared/HARD_CASES.md` (cases 1–24), shared by `tests/hard_cases.rs`
//! and `strahl selftest`.
//!
//! Every case builds its own small scene, runs on a [`Backend`] (the CPU reference, or the GPU
//! through the batch trace kernel and the renderer) with a [`Robustness`] variant, and returns an
//! [`Outcome`]: the measured value, the bound it must stay under, PASS/FAIL. [`Size::Ci`] scales
//! ray counts down (the geometry, which is what makes a case hard, stays the full case's);
//! [`Size::Full`] uses the document's sizes.
//!
//! Cases 10–12 need secondary rays: their spawn points are computed on the CPU with the formulas
//! of `glsl/path.glsl` (`spawn_point` mirrors `surface_at` + `offset_origin`), then traced on the
//! backend under test. The GPU's own offset code is exercised by the renders of cases 21–23.
//!
//! Where a case is not expressible as stated, the outcome's note says what is measured instead.

use std::time::Instant;

use glam::{DVec3, Mat4, Quat, Vec3};
use rayon::prelude::*;

use super::{gamma, offset_ray_origin, RayOffset, Robustness};
use crate::bih::BihParams;
use crate::geometry::Ray;
use crate::gpu::Context;
use crate::layout::{limits, GpuRay};
use crate::reference::{exact_closest_hit, trace_scene_with, PathTracer};
use crate::render::{Accel, NodeMemory, RenderSettings, Renderer, SceneData};
use crate::scene::{Camera, Instance, Material, MaterialKind, Mesh, Scene};
use crate::Result;

/// Where a case runs.
#[derive(Clone, Copy)]
pub enum Backend<'c> {
    Cpu,
    Gpu(&'c Context),
}

impl Backend<'_> {
    pub fn name(&self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::Gpu(_) => "gpu",
        }
    }
}

/// Ray counts: CI (fast, for tests and `strahl selftest`) or the document's (`--full`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Size {
    Ci,
    Full,
}

impl Size {
    fn pick(self, ci: usize, full: usize) -> usize {
        if self == Size::Full { full } else { ci }
    }
}

/// One case's result.
#[derive(Clone, Debug)]
pub struct Outcome {
    pub case: u32,
    pub name: &'static str,
    pub backend: &'static str,
    pub variant: String,
    pub measured: f64,
    pub bound: f64,
    pub pass: bool,
    pub note: String,
    pub seconds: f64,
}

/// The columns that open every report line of case `case` on `backend` with `variant` (an
/// [`Outcome`]'s, or a line saying the case could not run).
pub fn case_heading(case: u32, backend: &str, variant: &str) -> String {
    format!("{case:>2} {:<28} {backend:<3} {variant:<34}", CASES[case as usize - 1])
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} measured {:<12} bound {:<10} {}  ({:.2} s{}{})",
            case_heading(self.case, self.backend, &self.variant),
            fmt_value(self.measured),
            fmt_value(self.bound),
            if self.pass { "PASS" } else { "FAIL" },
            self.seconds,
            if self.note.is_empty() { "" } else { "; " },
            self.note
        )
    }
}

fn fmt_value(v: f64) -> String {
    if v == 0.0 || (v.abs() >= 0.01 && v.abs() < 1e5 && (v.fract() == 0.0 || v.abs() < 100.0)) {
        if v.fract() == 0.0 { format!("{v}") } else { format!("{v:.6}") }
    } else {
        format!("{v:.3e}")
    }
}

/// Names of cases 1..=24, in order.
pub const CASES: [&str; 24] = [
    "closed-mesh-interior",
    "rays-at-shared-vertices",
    "far-from-origin",
    "axis-aligned-plane-grid",
    "shared-diagonal-grazing",
    "staircase-vs-brute-force",
    "barycentric-t-accuracy",
    "degenerate-triangles",
    "tiny-and-needle-triangles",
    "reintersect-log-scale",
    "reintersect-transforms",
    "shadow-false-occlusion",
    "coplanar-duplicates",
    "zero-dir-on-clip-plane",
    "negative-zero-direction",
    "shared-centroid-fan",
    "flat-scene-parallel-rays",
    "overlapping-children",
    "nan-inf-rays",
    "nan-inf-vertices",
    "closed-sphere-emission",
    "white-furnace-per-material",
    "reference-image-regression",
    "f64-oracle",
];

/// The variants the suite compares: the robust default and the fast (pre-robustness) one.
pub fn variants() -> [(&'static str, Robustness); 2] {
    [("robust", Robustness::default()), ("fast", Robustness::fast())]
}

// ------------------------------------------------------------------------------------------------
// Helpers: random numbers, meshes, a tracer over either backend.

/// SplitMix64: small, deterministic, good enough for test inputs.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9e3779b97f4a7c15) ^ 0x1234_5678)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e3779b97f4a7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    pub fn f32(&mut self) -> f32 {
        self.f64() as f32
    }
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.f64()
    }
    /// A uniform direction on the unit sphere.
    pub fn sphere(&mut self) -> DVec3 {
        let z = self.range(-1.0, 1.0);
        let phi = self.range(0.0, std::f64::consts::TAU);
        let r = (1.0 - z * z).max(0.0).sqrt();
        DVec3::new(r * phi.cos(), r * phi.sin(), z)
    }
    /// A uniform point in the ball of radius `r`.
    pub fn ball(&mut self, r: f64) -> DVec3 {
        self.sphere() * r * self.f64().cbrt()
    }
    /// ±10^U(lo, hi): log-uniform magnitudes with a random sign.
    pub fn log_uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let m = 10f64.powf(self.range(lo, hi));
        if self.f64() < 0.5 { -m } else { m }
    }
}

fn v32(v: DVec3) -> Vec3 {
    v.as_vec3()
}

fn diffuse(albedo: f32, emission: f32) -> Material {
    Material { name: "m".into(), kind: MaterialKind::Diffuse, base_color: Vec3::splat(albedo), base_color_texture: None, emission: Vec3::splat(emission), ior: 1.5 }
}

fn mesh(positions: Vec<Vec3>, triangles: Vec<[u32; 3]>) -> Mesh {
    let n = triangles.len();
    Mesh { name: "case".into(), positions, normals: vec![], uvs: vec![], triangles, triangle_materials: vec![0; n] }
}

/// A scene of one mesh, placed once with the identity.
fn scene_of(m: Mesh) -> Scene {
    Scene {
        meshes: vec![m],
        instances: vec![Instance { mesh: 0, object_to_world: Mat4::IDENTITY }],
        materials: vec![diffuse(0.5, 0.0)],
        cameras: vec![Camera::look_at(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, Vec3::Y, 1.0)],
        ..Default::default()
    }
}

/// A closed UV sphere with single pole vertices (so every edge is shared by exactly two
/// triangles), vertex `i` at `center + radius(i) * dir`, computed in f64 then rounded once.
pub fn uv_sphere(stacks: u32, slices: u32, center: DVec3, mut radius: impl FnMut(u32) -> f64) -> Mesh {
    let mut p = Vec::new();
    let mut index = 0;
    let mut push = |d: DVec3, p: &mut Vec<Vec3>| {
        p.push(v32(center + d * radius(index)));
        index += 1;
    };
    push(DVec3::Z, &mut p);
    for i in 1..stacks {
        let theta = std::f64::consts::PI * i as f64 / stacks as f64;
        for j in 0..slices {
            let phi = std::f64::consts::TAU * j as f64 / slices as f64;
            push(DVec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos()), &mut p);
        }
    }
    push(-DVec3::Z, &mut p);
    let south = p.len() as u32 - 1;
    let ring = |i: u32, j: u32| 1 + (i - 1) * slices + (j % slices);
    let mut t = Vec::new();
    for j in 0..slices {
        t.push([0, ring(1, j), ring(1, j + 1)]);
        t.push([south, ring(stacks - 1, j + 1), ring(stacks - 1, j)]);
    }
    for i in 1..stacks - 1 {
        for j in 0..slices {
            let (a, b, c, d) = (ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1));
            t.push([a, c, d]);
            t.push([a, d, b]);
        }
    }
    mesh(p, t)
}

/// A hit as both backends report it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub t: f32,
    pub triangle: u32,
    pub instance: u32,
    /// Barycentrics: only the CPU reports them (the GPU's `GpuHit` has no room); NaN on the GPU.
    pub u: f32,
    pub v: f32,
}

/// A scene on one backend, traced with a chosen robustness variant.
pub struct Tracer<'c> {
    pub data: SceneData,
    gpu: Option<Renderer<'c>>,
}

impl<'c> Tracer<'c> {
    pub fn new(scene: &Scene, params: BihParams, backend: Backend<'c>) -> Result<Tracer<'c>> {
        let data = SceneData::build(scene, &params)?;
        let gpu = match backend {
            Backend::Cpu => None,
            Backend::Gpu(ctx) => Some(Renderer::new(ctx, data.clone())?),
        };
        Ok(Tracer { data, gpu })
    }

    pub fn trace(&mut self, rays: &[Ray], any: bool, accel: Accel, r: &Robustness) -> Result<Vec<Option<Hit>>> {
        match &mut self.gpu {
            None => Ok(rays
                .par_iter()
                .map(|ray| trace_scene_with(&self.data, ray, accel, any, r).0.map(|h| Hit { t: h.t, triangle: h.triangle, instance: h.instance, u: h.u, v: h.v }))
                .collect()),
            Some(gpu) => {
                gpu.set_robustness(*r);
                let mut out = Vec::with_capacity(rays.len());
                // Batches keep each submission short on slow drivers.
                for chunk in rays.chunks(1 << 18) {
                    let gr: Vec<GpuRay> = chunk.iter().map(|r| GpuRay { origin: r.origin.into(), tmin: r.tmin, direction: r.direction.into(), tmax: r.tmax }).collect();
                    let hits = gpu.trace(&gr, accel, NodeMemory::Storage, any)?;
                    out.extend(hits.iter().map(|h| {
                        (h.instance != limits::NONE).then_some(Hit { t: h.t, triangle: h.triangle, instance: h.instance, u: f32::NAN, v: f32::NAN })
                    }));
                }
                Ok(out)
            }
        }
    }

    pub fn positions(&self, triangle: u32) -> [Vec3; 3] {
        let p = &self.data.triangle_positions[triangle as usize];
        p.corners()
    }
}

fn ray(o: Vec3, d: Vec3) -> Ray {
    Ray::new(o, d)
}

/// The spawn origin a renderer with `offset` uses after `hit` on `ray`, and the unit geometric
/// normal (unflipped), as `glsl/path.glsl` computes them (`surface_at`, `offset_origin`).
/// `toward` picks the side: the origin moves to the side of the normal `toward` points to.
pub fn spawn_point(data: &SceneData, hit: &Hit, u: f32, v: f32, r: &Ray, offset: RayOffset, toward: Vec3) -> (Vec3, Vec3) {
    let inst = &data.instances[hit.instance as usize];
    let rows = [inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2].map(glam::Vec4::from);
    let w2o = [inst.world_to_object_0, inst.world_to_object_1, inst.world_to_object_2].map(glam::Vec4::from);
    let tp = &data.triangle_positions[hit.triangle as usize];
    let [p0, p1, p2] = tp.corners();
    let n_obj = (p1 - p0).cross(p2 - p0);
    let ng = (n_obj.x * w2o[0].truncate() + n_obj.y * w2o[1].truncate() + n_obj.z * w2o[2].truncate()).normalize();
    let side = if ng.dot(toward) >= 0.0 { 1.0 } else { -1.0 };
    let xf = |p: Vec3| Vec3::new(rows[0].truncate().dot(p) + rows[0].w, rows[1].truncate().dot(p) + rows[1].w, rows[2].truncate().dot(p) + rows[2].w);
    let origin = match offset {
        RayOffset::None => r.origin + hit.t * r.direction,
        RayOffset::Fixed => {
            let eps = (data.bounds.extent().length() * 1e-5).max(1e-6);
            r.origin + hit.t * r.direction + side * eps * ng
        }
        RayOffset::ErrorBound => {
            let bw = 1.0 - u - v;
            let po = bw * p0 + u * p1 + v * p2;
            let eo = gamma(7) * ((bw * p0).abs() + (u * p1).abs() + (v * p2).abs());
            let p = xf(po);
            let mut err = Vec3::ZERO;
            for i in 0..3 {
                let m = rows[i].truncate().abs();
                err[i] = gamma(3) * (m.dot(po.abs()) + rows[i].w.abs()) + (1.0 + gamma(3)) * m.dot(eo);
            }
            offset_ray_origin(p, err, ng, side)
        }
    };
    (origin, ng)
}

fn outcome(case: u32, backend: Backend, variant: &str, measured: f64, bound: f64, note: impl Into<String>) -> Outcome {
    Outcome {
        case,
        name: CASES[case as usize - 1],
        backend: backend.name(),
        variant: variant.into(),
        measured,
        bound,
        pass: measured <= bound,
        note: note.into(),
        seconds: 0.0,
    }
}

fn count<T>(v: &[T], f: impl Fn(&T) -> bool + Sync) -> usize
where
    T: Sync,
{
    v.par_iter().filter(|x| f(x)).count()
}

// ------------------------------------------------------------------------------------------------
// The cases.

/// Runs case `case` (1..=24) on `backend` with variant `r` (named `variant`).
pub fn run_case(case: u32, backend: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let start = Instant::now();
    let mut o = match case {
        1 => case_closed_mesh(backend, variant, r, size)?,
        2 => case_shared_vertices(backend, variant, r, size)?,
        3 => case_far(backend, variant, r, size)?,
        4 => case_plane_grid(backend, variant, r, size)?,
        5 => case_diagonal(backend, variant, r, size)?,
        6 => case_staircase(backend, variant, r, size)?,
        7 => case_barycentric(backend, variant, r, size)?,
        8 => case_degenerate(backend, variant, r, size)?,
        9 => case_needles(backend, variant, r, size)?,
        10 => case_reintersect(backend, variant, r, size, false)?,
        11 => case_reintersect(backend, variant, r, size, true)?,
        12 => case_shadow(backend, variant, r, size)?,
        13 => case_duplicates(backend, variant, r, size)?,
        14 => case_clip_plane(backend, variant, r, size, false)?,
        15 => case_clip_plane(backend, variant, r, size, true)?,
        16 => case_fan(backend, variant, r, size)?,
        17 => case_flat(backend, variant, r, size)?,
        18 => case_overlap(backend, variant, r, size)?,
        19 => case_nan_rays(backend, variant, r, size)?,
        20 => case_nan_vertices(backend, variant)?,
        21 => case_emission(backend, variant, r, size)?,
        22 => case_furnace(backend, variant, r, size)?,
        23 => case_regression(backend, variant, r, size)?,
        24 => case_oracle(backend, variant, r, size)?,
        _ => return Err(crate::Error::Invalid(format!("no hard case {case} (1..=24)"))),
    };
    o.seconds = start.elapsed().as_secs_f64();
    Ok(o)
}

/// Runs `cases` for every variant of [`variants`] on `backend`, calling `report` after each.
pub fn run_suite(backend: Backend, cases: &[u32], size: Size, mut report: impl FnMut(&Outcome)) -> Result<Vec<Outcome>> {
    let mut all = Vec::new();
    for &c in cases {
        for (name, r) in variants() {
            let o = run_case(c, backend, name, &r, size)?;
            report(&o);
            all.push(o);
        }
    }
    Ok(all)
}

fn jittered_sphere(seed: u64) -> Mesh {
    let mut rng = Rng::new(seed);
    uv_sphere(16, 16, DVec3::ZERO, move |_| rng.range(1.0, 6.0))
}

/// Points strictly inside the jittered sphere: every triangle plane is farther than this from
/// the centre (checked for the 16 × 16 mesh with radii in [1, 6]).
const INTERIOR_RADIUS: f64 = 0.05;

fn case_closed_mesh(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let mut t = Tracer::new(&scene_of(jittered_sphere(1)), BihParams::default(), b)?;
    let n = size.pick(20_000, 100_000);
    let mut rng = Rng::new(11);
    let rays: Vec<Ray> = (0..n).map(|_| ray(v32(rng.ball(INTERIOR_RADIUS)), v32(rng.sphere()))).collect();
    let hits = t.trace(&rays, false, Accel::Bih, r)?;
    let misses = count(&hits, |h| h.is_none());
    Ok(outcome(1, b, variant, misses as f64, 0.0, format!("misses of {n} rays from interior points")))
}

fn case_shared_vertices(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let m = jittered_sphere(1);
    let verts = m.positions.clone();
    let mut t = Tracer::new(&scene_of(m), BihParams::default(), b)?;
    let per = size.pick(40, 400);
    let mut rng = Rng::new(12);
    let mut rays = Vec::new();
    for v in &verts {
        for _ in 0..per {
            let o = v32(rng.ball(INTERIOR_RADIUS));
            rays.push(ray(o, *v - o));
        }
    }
    let hits = t.trace(&rays, false, Accel::Bih, r)?;
    let misses = count(&hits, |h| h.is_none());
    Ok(outcome(2, b, variant, misses as f64, 0.0, format!("misses of {} rays aimed exactly at the {} vertices", rays.len(), verts.len())))
}

fn case_far(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let c = DVec3::new(148376.0, 1234.0, -223423.0);
    let mut t = Tracer::new(&scene_of(uv_sphere(200, 200, c, |_| 2.0)), BihParams::default(), b)?;
    let n = size.pick(100_000, 1_000_000);
    let mut rng = Rng::new(13);
    let rays: Vec<Ray> = (0..n).map(|_| ray(v32(c + rng.ball(0.5)), v32(rng.sphere()))).collect();
    let hits = t.trace(&rays, false, Accel::Bih, r)?;
    let misses = count(&hits, |h| h.is_none());
    Ok(outcome(3, b, variant, misses as f64 / n as f64, 2e-5, format!("miss rate, {misses} of {n}; sphere r=2, 200x200, at (148376, 1234, -223423)")))
}

fn case_plane_grid(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let cells = 200u32;
    let mut p = Vec::new();
    for j in 0..=cells {
        for i in 0..=cells {
            p.push(Vec3::new(0.0, i as f32, j as f32));
        }
    }
    let idx = |i: u32, j: u32| j * (cells + 1) + i;
    let mut tris = Vec::new();
    for j in 0..cells {
        for i in 0..cells {
            tris.push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
            tris.push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
        }
    }
    let mut t = Tracer::new(&scene_of(mesh(p, tris)), BihParams::default(), b)?;
    let n = size.pick(100_000, 1_000_000);
    let mut rng = Rng::new(14);
    let rays: Vec<Ray> = (0..n)
        .map(|k| {
            let (ci, cj) = ((rng.f64() * cells as f64).floor(), (rng.f64() * cells as f64).floor());
            let f = rng.f64();
            // A third on cell edges, a third on the diagonals, a third anywhere.
            let (y, z) = match k % 3 {
                0 => if rng.f64() < 0.5 { (ci, cj + f) } else { (ci + f, cj) },
                1 => (ci + f, cj + f),
                _ => (ci + rng.f64(), cj + rng.f64()),
            };
            ray(Vec3::new(-1.0, y.clamp(0.0, cells as f64) as f32, z.clamp(0.0, cells as f64) as f32), Vec3::X)
        })
        .collect();
    let hits = t.trace(&rays, false, Accel::Bih, r)?;
    let misses = count(&hits, |h| h.is_none());
    Ok(outcome(4, b, variant, misses as f64 / n as f64, 2e-5, format!("miss rate, {misses} of {n}, d = (1,0,0), 2/3 on edges and diagonals")))
}

fn case_diagonal(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let quad = mesh(
        vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0), Vec3::new(1.0, 1.0, 0.0), Vec3::new(0.0, 1.0, 0.0)],
        vec![[0, 1, 2], [0, 2, 3]],
    );
    let mut t = Tracer::new(&scene_of(quad), BihParams::default(), b)?;
    let n = size.pick(200_000, 1_000_000);
    let mut rng = Rng::new(15);
    let rays: Vec<Ray> = (0..n)
        .map(|_| {
            let s = rng.range(0.01, 0.99) as f32;
            let target = Vec3::new(s, s, 0.0);
            let elevation = 10f64.powf(rng.range(-6.0, -1.0));
            let phi = rng.range(0.0, std::f64::consts::TAU);
            let dist = rng.range(1.0, 10.0);
            let dir = DVec3::new(elevation.cos() * phi.cos(), elevation.cos() * phi.sin(), elevation.sin());
            let o = v32(DVec3::new(s as f64, s as f64, 0.0) + dist * dir);
            ray(o, target - o)
        })
        .collect();
    let hits = t.trace(&rays, false, Accel::Bih, r)?;
    let misses = count(&hits, |h| h.is_none());
    Ok(outcome(5, b, variant, misses as f64, 0.0, format!("misses of {n} rays at the shared diagonal, elevation 1e-6..1e-1 rad")))
}

fn staircase() -> Mesh {
    let mut p = Vec::new();
    let mut tris = Vec::new();
    let mut quad = |a: Vec3, b: Vec3, c: Vec3, d: Vec3| {
        let base = p.len() as u32;
        p.extend([a, b, c, d]);
        tris.push([base, base + 1, base + 2]);
        tris.push([base, base + 2, base + 3]);
    };
    for k in 0..20 {
        let (x0, x1, z) = (k as f32, k as f32 + 1.0, k as f32 + 1.0);
        quad(Vec3::new(x0, 0.0, z), Vec3::new(x1, 0.0, z), Vec3::new(x1, 20.0, z), Vec3::new(x0, 20.0, z));
        quad(Vec3::new(x0, 0.0, z - 1.0), Vec3::new(x0, 20.0, z - 1.0), Vec3::new(x0, 20.0, z), Vec3::new(x0, 0.0, z));
    }
    mesh(p, tris)
}

/// Compares `accel` against the linear scan (brute force, same test) for closest and any hits;
/// returns (closest mismatches, any-hit mismatches). Ties at equal t may pick either triangle.
fn versus_brute(t: &mut Tracer, rays: &[Ray], r: &Robustness) -> Result<(usize, usize)> {
    let a = t.trace(rays, false, Accel::Bih, r)?;
    let brute = t.trace(rays, false, Accel::Linear, r)?;
    let closest = a.iter().zip(&brute).filter(|(x, y)| x.map(|h| h.t) != y.map(|h| h.t)).count();
    let sa = t.trace(rays, true, Accel::Bih, r)?;
    let sb = t.trace(rays, true, Accel::Linear, r)?;
    let any = sa.iter().zip(&sb).filter(|(x, y)| x.is_some() != y.is_some()).count();
    Ok((closest, any))
}

fn case_staircase(b: Backend, variant: &str, r: &Robustness, _size: Size) -> Result<Outcome> {
    let mut t = Tracer::new(&scene_of(staircase()), BihParams::default(), b)?;
    let mut rays = Vec::new();
    for j in 0..127 {
        for i in 0..127 {
            // Steps of 1/6: every sixth ray lies exactly on a vertex coordinate.
            rays.push(ray(Vec3::new(i as f32 / 6.0 - 0.5, j as f32 / 6.0, 30.0), Vec3::new(0.0, 0.0, -1.0)));
        }
    }
    let (closest, any) = versus_brute(&mut t, &rays, r)?;
    Ok(outcome(6, b, variant, (closest + any) as f64, 0.0, format!("BIH != brute force: {closest} closest (hit/miss or t), {any} shadow, of 127x127")))
}

/// |a − exact| in ulps of `max(|exact|, scale)` (barycentrics are measured on the scale of 1,
/// the range they live in, as Embree's tolerance is; t on its own).
fn ulps(a: f32, exact: f64, scale: f64) -> f64 {
    let e = exact.abs().max(scale) as f32;
    let ulp = (f32::from_bits(e.abs().to_bits() + 1) - e.abs()) as f64;
    ((a as f64 - exact).abs() / ulp.max(f32::MIN_POSITIVE as f64)).max(0.0)
}

/// Exact (f64) ray/triangle distance and barycentrics of f32 inputs (Cramer's rule).
fn exact_hit(o: Vec3, d: Vec3, p: [Vec3; 3]) -> (f64, f64, f64) {
    let (o, d) = (o.as_dvec3(), d.as_dvec3());
    let (p0, p1, p2) = (p[0].as_dvec3(), p[1].as_dvec3(), p[2].as_dvec3());
    let e1 = p1 - p0;
    let e2 = p2 - p0;
    let s = o - p0;
    let det = -d.dot(e1.cross(e2));
    let t = s.dot(e1.cross(e2)) / det;
    let u = -d.dot(s.cross(e2)) / det;
    let v = -d.dot(e1.cross(s)) / det;
    (t, u, v)
}

fn case_barycentric(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let tri = [Vec3::ZERO, Vec3::X, Vec3::Y];
    let mut t = Tracer::new(&scene_of(mesh(tri.to_vec(), vec![[0, 1, 2]])), BihParams::default(), b)?;
    let n = size.pick(20_000, 200_000);
    let mut rng = Rng::new(17);
    let rays: Vec<Ray> = (0..n)
        .map(|_| {
            let (mut u, mut v) = (rng.f64(), rng.f64());
            if u + v > 1.0 {
                (u, v) = (1.0 - u, 1.0 - v);
            }
            let (u, v) = (1e-3 + u * (1.0 - 3e-3), 1e-3 + v * (1.0 - 3e-3));
            let target = DVec3::new(u, v, 0.0);
            let mut dir = rng.sphere();
            dir.z = dir.z.abs().max(0.1);
            let o = v32(target + dir.normalize() * rng.range(0.5, 2.0));
            ray(o, v32(target) - o)
        })
        .collect();
    let hits = t.trace(&rays, false, Accel::Bih, r)?;
    let mut worst: f64 = 0.0;
    let mut misses = 0;
    for (ray, h) in rays.iter().zip(&hits) {
        let Some(h) = h else {
            misses += 1;
            continue;
        };
        let (te, ue, ve) = exact_hit(ray.origin, ray.direction, tri);
        worst = worst.max(ulps(h.t, te, 0.0));
        if !h.u.is_nan() {
            worst = worst.max(ulps(h.u, ue, 1.0)).max(ulps(h.v, ve, 1.0));
        }
    }
    let measured = if misses > 0 { f64::INFINITY } else { worst };
    let what = if matches!(b, Backend::Gpu(_)) { "t (the GPU hit record has no u, v)" } else { "u, v, t" };
    Ok(outcome(7, b, variant, measured, 16.0, format!("max error in ulp of {what} (u, v on the scale of 1) over {n} rays, {misses} misses")))
}

fn case_degenerate(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let p = vec![
        Vec3::new(1000.0, 1000.0, 1000.0),
        Vec3::new(1001.0, 1001.0, 1001.0),
        Vec3::new(1003.0, 1003.0, 1003.0),
        Vec3::new(1000.0, -700.0, 0.0),
        Vec3::new(1000.5, -700.0, 0.0),
        Vec3::new(1002.0, -700.0, 0.0),
        Vec3::new(-1000.0, 5.0, 7.0),
    ];
    // Collinear (diagonal and axis-aligned), repeated indices, a single point.
    let tris = vec![[0, 1, 2], [3, 4, 5], [0, 0, 1], [3, 5, 5], [6, 6, 6], [2, 1, 0]];
    let targets: Vec<Vec3> = tris.iter().map(|t| (p[t[0] as usize] + p[t[1] as usize] + p[t[2] as usize]) / 3.0).collect();
    let mut t = Tracer::new(&scene_of(mesh(p, tris)), BihParams::default(), b)?;
    let n = size.pick(20_000, 200_000);
    let mut rng = Rng::new(18);
    let rays: Vec<Ray> = (0..n)
        .map(|k| {
            let target = targets[k % targets.len()];
            let o = target + v32(rng.sphere() * rng.range(0.1, 100.0));
            ray(o, target - o)
        })
        .collect();
    let hits = t.trace(&rays, false, Accel::Bih, r)?;
    let bad = count(&hits, |h| h.is_some());
    let nan = count(&hits, |h| h.is_some_and(|h| !h.t.is_finite()));
    Ok(outcome(8, b, variant, (bad + nan) as f64, 0.0, format!("hits + NaN t on zero-area triangles, {n} rays")))
}

fn case_needles(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let mut rng = Rng::new(19);
    let mut p = Vec::new();
    let mut tris = Vec::new();
    let mut centroids = Vec::new();
    for k in 0..64u32 {
        let base = DVec3::new((k % 8) as f64 * 4000.0, (k / 8) as f64 * 4000.0, 0.0);
        let (len, width) = if k % 2 == 0 { (1000.0, 1e-3) } else { (1e-2, 1e-2) };
        let axis = rng.sphere();
        let side = axis.any_orthonormal_vector();
        let tri = [base, base + axis * len, base + axis * (len * 0.5) + side * width];
        let first = p.len() as u32;
        p.extend(tri.iter().map(|v| v32(*v)));
        tris.push([first, first + 1, first + 2]);
        centroids.push((first, v32((tri[0] + tri[1] + tri[2]) / 3.0)));
    }
    let mut t = Tracer::new(&scene_of(mesh(p, tris)), BihParams::default(), b)?;
    let n = size.pick(50_000, 1_000_000);
    let rays: Vec<(usize, Ray)> = (0..n)
        .map(|k| {
            let (_, c) = centroids[k % centroids.len()];
            let o = c + v32(rng.sphere() * 10f64.powf(rng.range(0.0, 6.0)));
            (k % centroids.len(), ray(o, c - o))
        })
        .collect();
    let only: Vec<Ray> = rays.iter().map(|r| r.1).collect();
    let hits = t.trace(&only, false, Accel::Bih, r)?;
    let mut wrong = 0;
    let mut hit_count = 0;
    for ((target, _), h) in rays.iter().zip(&hits) {
        if let Some(h) = h {
            hit_count += 1;
            let c = t.positions(h.triangle);
            let centroid = (c[0] + c[1] + c[2]) / 3.0;
            if (centroid - centroids[*target].1).length() > 1.0 {
                wrong += 1;
            }
        }
    }
    Ok(outcome(9, b, variant, wrong as f64 / n as f64, 2e-5, format!("wrong-primitive rate ({wrong}); {hit_count} of {n} rays hit (aspect 1e6 needles, origins to 1e6 away)")))
}

/// Case 10 (log-uniform vertices) or 11 (through instance transforms): re-hits of the surface.
fn case_reintersect(b: Backend, variant: &str, r: &Robustness, size: Size, transforms: bool) -> Result<Outcome> {
    let mut rng = Rng::new(if transforms { 111 } else { 110 });
    let count_tris = size.pick(24, 256);
    let per = size.pick(500, 1000);
    let mut scene = Scene { materials: vec![diffuse(0.5, 0.0)], ..Default::default() };
    let mut all = Vec::new();
    for k in 0..count_tris {
        let tri: [Vec3; 3] = if transforms {
            std::array::from_fn(|_| v32(DVec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0))))
        } else {
            let scale = rng.range(-8.0, 8.0);
            let c = DVec3::new(rng.log_uniform(-8.0, 8.0), rng.log_uniform(-8.0, 8.0), rng.log_uniform(-8.0, 8.0));
            std::array::from_fn(|_| v32(c + DVec3::new(rng.log_uniform(scale - 2.0, scale), rng.log_uniform(scale - 2.0, scale), rng.log_uniform(scale - 2.0, scale))))
        };
        let xf = if transforms {
            let s = 10f32.powf(rng.range(-4.0, 4.0) as f32);
            let q = Quat::from_axis_angle(v32(rng.sphere()), rng.range(0.0, std::f64::consts::TAU) as f32);
            let tr = v32(DVec3::new(rng.range(-1e8, 1e8), rng.range(-1e8, 1e8), rng.range(-1e8, 1e8)));
            Mat4::from_scale_rotation_translation(Vec3::splat(s), q, tr)
        } else {
            Mat4::IDENTITY
        };
        scene.meshes.push(mesh(tri.to_vec(), vec![[0, 1, 2]]));
        scene.instances.push(Instance { mesh: k as u32, object_to_world: xf });
        all.push((tri, xf));
    }
    let mut t = Tracer::new(&scene, BihParams::default(), b)?;
    // Primary rays: from a point near each triangle to a random point on it (the CPU reference
    // finds the hit and its barycentrics with the variant's own test).
    let mut spawned = Vec::new();
    let mut sources = Vec::new();
    for (tri, xf) in &all {
        let (mut u, mut v) = (rng.f64(), rng.f64());
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        let w = [tri[0], tri[1], tri[2]].map(|p| xf.transform_point3(p).as_dvec3());
        let target = w[0] * (1.0 - u - v) + w[1] * u + w[2] * v;
        let size_w = (w[1] - w[0]).length().max((w[2] - w[0]).length());
        let o = v32(target + rng.sphere() * size_w * rng.range(0.5, 4.0));
        let primary = ray(o, v32(target) - o);
        let Some(h) = trace_scene_with(&t.data, &primary, Accel::Bih, false, r).0 else {
            continue;
        };
        let hit = Hit { t: h.t, triangle: h.triangle, instance: h.instance, u: h.u, v: h.v };
        for k in 0..per {
            let dir = v32(rng.sphere());
            let (origin, _) = spawn_point(&t.data, &hit, h.u, h.v, &primary, r.ray_offset, dir);
            if k % 2 == 0 {
                spawned.push(ray(origin, dir));
            } else {
                // To a random point near the surface; tmax = 1 (the point itself).
                let q = v32(target + rng.sphere() * size_w * rng.range(0.1, 10.0));
                let p_hit = primary.at(h.t);
                let (origin, ng) = spawn_point(&t.data, &hit, h.u, h.v, &primary, r.ray_offset, q - p_hit);
                // A target closer to the plane than f32 can resolve there (far from the origin a
                // small triangle spans a few ulps) has no well-defined side: the segment may
                // really cross the triangle. Such targets are skipped, not counted.
                let resolution = (q.abs().max_element() + p_hit.abs().max_element()) * 1e-6;
                if ng.dot(q - p_hit).abs() <= resolution {
                    continue;
                }
                spawned.push(Ray { origin, direction: q - origin, tmin: 0.0, tmax: 1.0 });
            }
            sources.push(h.triangle);
        }
    }
    let hits = t.trace(&spawned, false, Accel::Bih, r)?;
    let rehits = hits.iter().zip(&sources).filter(|(h, s)| h.is_some_and(|h| h.triangle == **s)).count();
    let what = if transforms { "scale 1e-4..1e4, translation ±1e8, rotation" } else { "vertices log-uniform 1e-8..1e8" };
    Ok(outcome(if transforms { 11 } else { 10 }, b, variant, rehits as f64, 0.0, format!("re-hits of {} spawned rays ({what})", spawned.len())))
}

fn case_shadow(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    // A small convex sphere (r = 1e-3) far out, plus a large floor far away that sets the scene
    // extent (so a scene-relative epsilon is far larger than the sphere).
    let c = DVec3::new(10.0, 20.0, -5.0);
    let sphere = uv_sphere(12, 12, c, |_| 1e-3);
    let floor = mesh(
        vec![Vec3::new(-5000.0, -5000.0, -3000.0), Vec3::new(5000.0, -5000.0, -3000.0), Vec3::new(5000.0, 5000.0, -3000.0), Vec3::new(-5000.0, 5000.0, -3000.0)],
        vec![[0, 1, 2], [0, 2, 3]],
    );
    let scene = Scene {
        meshes: vec![sphere, floor],
        instances: vec![Instance { mesh: 0, object_to_world: Mat4::IDENTITY }, Instance { mesh: 1, object_to_world: Mat4::IDENTITY }],
        materials: vec![diffuse(0.5, 0.0)],
        ..Default::default()
    };
    let mut t = Tracer::new(&scene, BihParams::default(), b)?;
    let n = size.pick(20_000, 200_000);
    let mut rng = Rng::new(112);
    // Points on the sphere's inside, found by rays from the centre; pairs of them see each other.
    let probes: Vec<Ray> = (0..2 * n).map(|_| ray(v32(c), v32(rng.sphere()))).collect();
    let found: Vec<_> = probes.iter().map(|p| trace_scene_with(&t.data, p, Accel::Bih, false, r).0.map(|h| (*p, h))).collect();
    let mut shadow = Vec::new();
    for pair in found.chunks(2) {
        let (Some((ra, ha)), Some((rb, hb))) = (pair[0], pair[1]) else { continue };
        let (ha, hb) = (
            Hit { t: ha.t, triangle: ha.triangle, instance: ha.instance, u: ha.u, v: ha.v },
            Hit { t: hb.t, triangle: hb.triangle, instance: hb.instance, u: hb.u, v: hb.v },
        );
        let inward = v32(c) - ra.at(ha.t);
        let (oa, _) = spawn_point(&t.data, &ha, ha.u, ha.v, &ra, r.ray_offset, inward);
        let (ob, _) = spawn_point(&t.data, &hb, hb.u, hb.v, &rb, r.ray_offset, v32(c) - rb.at(hb.t));
        // pbrt's SpawnRayTo: both ends offset, tmax = 1 - ShadowEpsilon.
        shadow.push(Ray { origin: oa, direction: ob - oa, tmin: 0.0, tmax: 1.0 - 1e-4 });
    }
    let hits = t.trace(&shadow, true, Accel::Bih, r)?;
    let occluded = count(&hits, |h| h.is_some());
    Ok(outcome(12, b, variant, occluded as f64, 0.0, format!("false occlusions of {} shadow rays inside a convex sphere r=1e-3 (scene extent 1e4)", shadow.len())))
}

fn case_duplicates(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let copies = size.pick(1000, 100_000) as u32;
    let p = vec![Vec3::new(0.0, 0.0, 0.0), Vec3::new(1.0, 0.0, 0.0), Vec3::new(0.0, 1.0, 0.0)];
    let tris = vec![[0, 1, 2]; copies as usize];
    let params = BihParams::default();
    let mut t = Tracer::new(&scene_of(mesh(p, tris)), params, b)?;
    let depth = t.data.report.faces.depth;
    let n = size.pick(256, 1024);
    let mut rng = Rng::new(113);
    let rays: Vec<Ray> = (0..n).map(|_| {
        let target = Vec3::new(rng.range(0.05, 0.45) as f32, rng.range(0.05, 0.45) as f32, 0.0);
        let o = target + v32(rng.sphere() * 2.0);
        ray(o, target - o)
    }).collect();
    let a = t.trace(&rays, false, Accel::Bih, r)?;
    let again = t.trace(&rays, false, Accel::Bih, r)?;
    let key = |h: &Option<Hit>| h.map(|h| (h.t.to_bits(), h.triangle, h.instance));
    let differ = a.iter().zip(&again).filter(|(x, y)| key(x) != key(y)).count();
    let misses = count(&a, |h| h.is_none());
    // The winner must be the same triangle for every ray: the first one the traversal tests.
    let winners: std::collections::BTreeSet<u32> = a.iter().flatten().map(|h| h.triangle).collect();
    let bad = differ + misses + (depth > params.max_depth) as usize + winners.len().saturating_sub(1);
    Ok(outcome(13, b, variant, bad as f64, 0.0, format!("{copies} copies: depth {depth} (max {}), {differ} nondeterministic, {misses} misses, {} distinct winners", params.max_depth, winners.len())))
}

/// A soup whose vertices lie on a 1/4 grid, so BIH planes sit at exact, reachable coordinates.
fn grid_soup(seed: u64) -> Mesh {
    let mut rng = Rng::new(seed);
    let q = |rng: &mut Rng| (rng.range(0.0, 16.0) * 4.0).round() as f32 / 4.0;
    let mut p = Vec::new();
    let mut tris = Vec::new();
    for k in 0..400u32 {
        let base = Vec3::new(q(&mut rng), q(&mut rng), q(&mut rng));
        let axis = (k % 3) as usize;
        let mut a = base;
        let mut c = base;
        a[(axis + 1) % 3] += 0.5;
        c[(axis + 2) % 3] += 0.5;
        p.extend([base, a, c]);
        tris.push([3 * k, 3 * k + 1, 3 * k + 2]);
    }
    mesh(p, tris)
}

fn case_clip_plane(b: Backend, variant: &str, r: &Robustness, size: Size, negative_zero: bool) -> Result<Outcome> {
    let mut t = Tracer::new(&scene_of(grid_soup(114)), BihParams::default(), b)?;
    let n = size.pick(20_000, 200_000);
    let mut rng = Rng::new(if negative_zero { 115 } else { 114 });
    let q = |rng: &mut Rng| (rng.range(-1.0, 17.0) * 4.0).round() as f32 / 4.0;
    let rays: Vec<Ray> = (0..n)
        .map(|_| {
            let o = Vec3::new(q(&mut rng), q(&mut rng), q(&mut rng));
            let mut d = v32(rng.sphere());
            // Zero out one or two components; the origin lies on grid (= plane) coordinates there.
            let zeros = 1 + (rng.f64() < 0.5) as usize;
            let first = (rng.f64() * 3.0) as usize % 3;
            for z in 0..zeros {
                let axis = (first + z) % 3;
                d[axis] = if negative_zero && rng.f64() < 0.5 { -0.0 } else { 0.0 };
            }
            ray(o, d)
        })
        .collect();
    let (closest, any) = versus_brute(&mut t, &rays, r)?;
    let (case, what) = if negative_zero { (15, "d with ±0 components") } else { (14, "zero d components, origin on clip planes") };
    Ok(outcome(case, b, variant, (closest + any) as f64, 0.0, format!("BIH != brute force ({closest} closest, {any} shadow) of {n}, {what}")))
}

fn case_fan(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let count_tris = 1000u32;
    let mut p = Vec::new();
    let mut tris = Vec::new();
    for k in 0..count_tris {
        let a = k as f32 / count_tris as f32 * std::f32::consts::TAU;
        let rot = Quat::from_rotation_z(a) * Quat::from_rotation_x(a * 0.37);
        let c = [Vec3::new(1.0, 0.0, 0.0), Vec3::new(-0.5, 0.8, 0.0), Vec3::new(-0.5, -0.8, 0.0)];
        // Centroid exactly 0 before rotation; every triangle shares it.
        p.extend(c.map(|v| rot * v));
        tris.push([3 * k, 3 * k + 1, 3 * k + 2]);
    }
    let m = mesh(p, tris);
    let n = size.pick(4000, 40_000);
    let mut worst = 0;
    let mut notes = Vec::new();
    for depth in [4u32, 8, 32] {
        let params = BihParams { max_depth: depth, leaf_size: 4, ..BihParams::default() };
        let mut t = Tracer::new(&scene_of(m.clone()), params, b)?;
        let mut rng = Rng::new(116);
        let rays: Vec<Ray> = (0..n)
            .map(|_| {
                let o = v32(rng.sphere() * 3.0);
                ray(o, v32(rng.ball(0.5)) - o)
            })
            .collect();
        let (closest, any) = versus_brute(&mut t, &rays, r)?;
        let over = (t.data.report.faces.depth > depth) as usize;
        worst += closest + any + over;
        notes.push(format!("depth {depth}: tree {} , {closest}+{any} mismatches", t.data.report.faces.depth));
    }
    Ok(outcome(16, b, variant, worst as f64, 0.0, format!("{count_tris} triangles sharing a centroid; {}", notes.join("; "))))
}

fn case_flat(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let mut p = Vec::new();
    let mut tris = Vec::new();
    for j in 0..10u32 {
        for i in 0..10u32 {
            let base = p.len() as u32;
            let (x, y) = (i as f32, j as f32);
            p.extend([Vec3::new(x, y, 0.0), Vec3::new(x + 1.0, y, 0.0), Vec3::new(x + 1.0, y + 1.0, 0.0), Vec3::new(x, y + 1.0, 0.0)]);
            tris.push([base, base + 1, base + 2]);
            tris.push([base, base + 2, base + 3]);
        }
    }
    let mut t = Tracer::new(&scene_of(mesh(p, tris)), BihParams::default(), b)?;
    let n = size.pick(20_000, 200_000);
    let mut rng = Rng::new(117);
    let rays: Vec<Ray> = (0..n)
        .map(|k| {
            let phi = rng.range(0.0, std::f64::consts::TAU);
            let z = if k % 2 == 0 { 0.5 } else { 0.0 };
            ray(Vec3::new(rng.range(-2.0, 12.0) as f32, rng.range(-2.0, 12.0) as f32, z), Vec3::new(phi.cos() as f32, phi.sin() as f32, 0.0))
        })
        .collect();
    let hits = t.trace(&rays, false, Accel::Bih, r)?;
    let off_plane_hits = rays.iter().zip(&hits).filter(|(r, h)| r.origin.z != 0.0 && h.is_some()).count();
    let nan = count(&hits, |h| h.is_some_and(|h| !h.t.is_finite()));
    let in_plane = rays.iter().zip(&hits).filter(|(r, h)| r.origin.z == 0.0 && h.is_some()).count();
    Ok(outcome(17, b, variant, (off_plane_hits + nan) as f64, 0.0, format!("hits of rays parallel to a flat scene + NaN t, of {n} ({in_plane} in-plane rays hit, allowed)")))
}

fn case_overlap(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let mut rng = Rng::new(118);
    let mut p = Vec::new();
    let mut tris = Vec::new();
    for k in 0..500u32 {
        // Large triangles over the unit cube: BIH children overlap everywhere.
        for _ in 0..3 {
            p.push(v32(DVec3::new(rng.f64(), rng.f64(), rng.f64()) * 10.0));
        }
        tris.push([3 * k, 3 * k + 1, 3 * k + 2]);
    }
    let mut t = Tracer::new(&scene_of(mesh(p, tris)), BihParams::default(), b)?;
    let n = size.pick(20_000, 200_000);
    let rays: Vec<Ray> = (0..n).map(|_| ray(v32(rng.ball(15.0) + DVec3::splat(5.0)), v32(rng.sphere()))).collect();
    let (closest, any) = versus_brute(&mut t, &rays, r)?;
    Ok(outcome(18, b, variant, (closest + any) as f64, 0.0, format!("BIH != brute force ({closest} closest, {any} shadow) of {n}, 500 overlapping large triangles")))
}

fn case_nan_rays(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    let mut t = Tracer::new(&scene_of(jittered_sphere(3)), BihParams::default(), b)?;
    let n = size.pick(20_000, 200_000);
    let mut rng = Rng::new(119);
    let bad = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY];
    let rays: Vec<Ray> = (0..n)
        .map(|k| {
            let mut o = v32(rng.ball(0.05));
            let mut d = v32(rng.sphere());
            let v = bad[k % 3];
            match (k / 3) % 4 {
                0 => o[k % 3] = v,
                1 => d[k % 3] = v,
                2 => d = Vec3::splat(v),
                _ => {
                    o = Vec3::splat(v);
                    d[(k + 1) % 3] = v
                }
            }
            ray(o, d)
        })
        .collect();
    let start = Instant::now();
    let hits = t.trace(&rays, false, Accel::Bih, r)?;
    let any = t.trace(&rays, true, Accel::Bih, r)?;
    let seconds = start.elapsed().as_secs_f64();
    let reported = count(&hits, |h| h.is_some()) + count(&any, |h| h.is_some());
    let slow = (seconds > 30.0) as usize;
    Ok(outcome(19, b, variant, (reported + slow) as f64, 0.0, format!("hits reported for {n} NaN/Inf rays (closest + any), {seconds:.2} s (bound 30 s)")))
}

fn case_nan_vertices(b: Backend, variant: &str) -> Result<Outcome> {
    // strahl's policy (README): NaN/Inf input is a user error with one clear message, stricter
    // than Mitsuba's warning. Measured: 0 when the build refuses it cleanly and, with the bad
    // triangles dropped, the bounds are finite.
    let mut m = jittered_sphere(4);
    m.positions[5] = Vec3::new(f32::NAN, 0.0, 1.0);
    m.positions[9] = Vec3::new(0.0, f32::INFINITY, 1.0);
    let refused = match SceneData::build(&scene_of(m.clone()), &BihParams::default()) {
        Err(e) => e.to_string().contains("not finite"),
        Ok(_) => false,
    };
    let bad: Vec<u32> = vec![5, 9];
    m.triangles.retain(|t| !t.iter().any(|v| bad.contains(v)));
    m.triangle_materials.truncate(m.triangles.len());
    for v in &bad {
        m.positions[*v as usize] = Vec3::ZERO;
    }
    let dropped = SceneData::build(&scene_of(m), &BihParams::default())?;
    let finite = dropped.bounds.min.is_finite() && dropped.bounds.max.is_finite();
    let failures = (!refused) as usize + (!finite) as usize;
    Ok(outcome(20, b, variant, failures as f64, 0.0, "NaN/Inf vertices refused with a clear error; with them dropped the bounds stay finite (host-side; same on both backends)"))
}

/// Pixels and non-finite sample count of a square `w` × `w` render on `b`.
fn render(b: Backend, scene: &Scene, camera: Camera, w: u32, frames: u32, bounces: u32, r: &Robustness) -> Result<(Vec<Vec3>, u64)> {
    let data = SceneData::build(scene, &BihParams::default())?;
    match b {
        Backend::Cpu => {
            let tracer = PathTracer { params: data.frame_params(&camera, w, w, bounces, 7), data: &data, accel: Accel::Bih };
            let (img, bad) = tracer.render_with(frames, r);
            Ok((img.pixels, bad))
        }
        Backend::Gpu(ctx) => {
            let mut gpu = Renderer::new(ctx, data)?;
            gpu.set_robustness(*r);
            let settings = RenderSettings { width: w, height: w, frames, bounces, seed: 7, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
            let (img, stats) = gpu.render(&settings, |_| {})?;
            Ok((img.pixels, stats.non_finite_samples))
        }
    }
}

fn mean(p: &[Vec3]) -> f64 {
    p.iter().map(|c| (c.x + c.y + c.z) as f64 / 3.0).sum::<f64>() / p.len() as f64
}

fn case_emission(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    // Far from the origin (an ulp there is 2^-11) so that a scene-relative epsilon is below the
    // position error: leaks and self-shadowing then show in the mean.
    let c = DVec3::new(4096.0, 0.0, 0.0);
    let mut scene = scene_of(uv_sphere(24, 48, c, |_| 1.0));
    scene.materials = vec![diffuse(0.5, 0.5)];
    let camera = Camera::look_at(v32(c + DVec3::new(0.1, 0.2, 0.3)), v32(c + DVec3::new(0.0, 0.0, -1.0)), Vec3::Y, 1.4);
    let bounces = 5;
    let (w, frames) = (size.pick(16, 64) as u32, size.pick(64, 256) as u32);
    let (pixels, bad) = render(b, &scene, camera, w, frames, bounces, r)?;
    let expected = 1.0 - 0.5f64.powi(bounces as i32 + 1);
    let m = mean(&pixels);
    let err = (m - expected).abs() + if bad > 0 { 1.0 } else { 0.0 };
    Ok(outcome(21, b, variant, err, 0.025, format!("|mean - {expected}|, mean {m:.5}, {w}x{w} px x {frames} spp, D={bounces}, {bad} non-finite; sphere at x=4096")))
}

fn case_furnace(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    // A sphere of each material, albedo 1, in the default white environment: every path carries 1.
    let mut worst: f64 = 0.0;
    let mut notes = Vec::new();
    for (kind, name) in [(MaterialKind::Diffuse, "diffuse"), (MaterialKind::Mirror, "mirror"), (MaterialKind::Dielectric, "dielectric")] {
        let mut scene = scene_of(uv_sphere(24, 48, DVec3::ZERO, |_| 1.0));
        scene.materials = vec![Material { name: name.into(), kind, base_color: Vec3::ONE, base_color_texture: None, emission: Vec3::ZERO, ior: 1.5 }];
        scene.environment = Vec3::ONE;
        let camera = Camera::look_at(Vec3::new(0.0, 0.0, 3.0), Vec3::ZERO, Vec3::Y, 0.9);
        let (w, frames) = (size.pick(16, 48) as u32, size.pick(16, 64) as u32);
        let (pixels, bad) = render(b, &scene, camera, w, frames, 12, r)?;
        let m = mean(&pixels);
        worst = worst.max((m - 1.0).abs() + if bad > 0 { 1.0 } else { 0.0 });
        notes.push(format!("{name} {m:.4}"));
    }
    Ok(outcome(22, b, variant, worst, 0.05, format!("max |mean - 1| (white furnace): {}; Σf·cos/pdf and χ² are in tests/sampling.rs", notes.join(", "))))
}

fn case_regression(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    // The same render on the backend and on the CPU reference (same random streams); Blender's
    // criterion: a pixel fails when its tone-mapped value differs by more than 0.016; ≤ 1% may.
    let mut scene = scene_of(uv_sphere(16, 32, DVec3::new(0.0, 0.0, 0.0), |_| 1.0));
    let room = uv_sphere(8, 16, DVec3::ZERO, |_| 6.0);
    scene.meshes.push(room);
    scene.instances.push(Instance { mesh: 1, object_to_world: Mat4::IDENTITY });
    scene.materials = vec![diffuse(0.7, 0.0), diffuse(0.5, 1.0)];
    scene.meshes[1].triangle_materials.iter_mut().for_each(|m| *m = 1);
    let camera = Camera::look_at(Vec3::new(0.0, 0.5, 4.0), Vec3::ZERO, Vec3::Y, 0.9);
    let (w, frames) = (size.pick(32, 96) as u32, size.pick(8, 32) as u32);
    let (a, _) = render(b, &scene, camera, w, frames, 3, r)?;
    let (reference, _) = render(Backend::Cpu, &scene, camera, w, frames, 3, r)?;
    let tone = |v: f32| v.clamp(0.0, 1.0);
    let failed = a.iter().zip(&reference).filter(|(x, y)| (0..3).any(|i| (tone(x[i]) - tone(y[i])).abs() > 0.016)).count();
    let what = if matches!(b, Backend::Cpu) { "CPU against itself (determinism)" } else { "GPU against the CPU reference" };
    Ok(outcome(23, b, variant, failed as f64 / a.len() as f64, 0.01, format!("fraction of pixels off by > 0.016, {what}, {w}x{w} x {frames} spp")))
}

fn case_oracle(b: Backend, variant: &str, r: &Robustness, size: Size) -> Result<Outcome> {
    // A cluster of spheres and a room (the seed scenes' kind of geometry), random rays inside.
    let mut scene = Scene { materials: vec![diffuse(0.5, 0.0)], ..Default::default() };
    scene.meshes.push(uv_sphere(16, 32, DVec3::ZERO, |_| 1.0));
    scene.meshes.push(uv_sphere(6, 8, DVec3::ZERO, |_| 20.0));
    scene.instances.push(Instance { mesh: 1, object_to_world: Mat4::IDENTITY });
    let mut rng = Rng::new(124);
    for _ in 0..8 {
        let xf = Mat4::from_scale_rotation_translation(Vec3::splat(rng.range(0.5, 2.0) as f32), Quat::from_axis_angle(v32(rng.sphere()), rng.f32() * 6.0), v32(rng.ball(10.0)));
        scene.instances.push(Instance { mesh: 0, object_to_world: xf });
    }
    let mut t = Tracer::new(&scene, BihParams::default(), b)?;
    let n = size.pick(20_000, 200_000);
    let rays: Vec<Ray> = (0..n).map(|_| ray(v32(rng.ball(12.0)), v32(rng.sphere()))).collect();
    let hits = t.trace(&rays, false, Accel::Bih, r)?;
    let data = &t.data;
    let unexplained = rays
        .par_iter()
        .zip(hits.par_iter())
        .filter(|(ray, h)| {
            match (h, exact_closest_hit(data, ray)) {
                (None, None) => false,
                (Some(h), Some(e)) => h.triangle != e.triangle && (h.t as f64 - e.t).abs() > 1e-5 * e.t.max(1.0),
                // Inside a closed room every ray hits; a miss (or a hit the oracle lacks) is an error.
                _ => true,
            }
        })
        .count();
    Ok(outcome(24, b, variant, unexplained as f64 / n as f64, 2e-5, format!("rate of mismatches against the f64 brute force beyond the t error bound ({unexplained} of {n})")))
}

