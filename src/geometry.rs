//! Rays, boxes and the ray/triangle tests shared (line by line) with `glsl/intersect.glsl`.
//!
//! Two triangle tests exist (see [`crate::robust`]): Möller–Trumbore and the watertight test of
//! Woop, Benthin & Wald (2013) in pbrt-v4's form. [`intersect_triangle`] and [`Aabb::clip`] use the
//! robust defaults; the `_with` forms take the knobs explicitly.

use glam::{Mat4, Vec3};

use crate::robust::{gamma, Robustness, TriangleTest, SLAB_MARGIN};

/// A ray `origin + t * direction` for `t` in `[tmin, tmax]`. The direction need not be unit length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    pub origin: Vec3,
    pub direction: Vec3,
    pub tmin: f32,
    pub tmax: f32,
}

/// The CPU's form of a batch ray (the GPU layout's `GpuRay`: origin, tmin, direction, tmax).
impl From<&crate::layout::GpuRay> for Ray {
    fn from(r: &crate::layout::GpuRay) -> Self {
        Ray { origin: r.origin.into(), direction: r.direction.into(), tmin: r.tmin, tmax: r.tmax }
    }
}

impl Ray {
    pub fn new(origin: Vec3, direction: Vec3) -> Self {
        Ray { origin, direction, tmin: 0.0, tmax: f32::INFINITY }
    }

    /// The ray in another space; `t` keeps its meaning because the direction is not renormalised.
    pub fn transformed(&self, m: &Mat4) -> Ray {
        Ray { origin: m.transform_point3(self.origin), direction: m.transform_vector3(self.direction), ..*self }
    }

    pub fn at(&self, t: f32) -> Vec3 {
        self.origin + t * self.direction
    }
}

/// An axis-aligned box. `Aabb::EMPTY` (min = +∞, max = −∞) is the identity of `union`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
}

impl Default for Aabb {
    fn default() -> Self {
        Aabb::EMPTY
    }
}

impl Aabb {
    pub const EMPTY: Aabb = Aabb { min: Vec3::INFINITY, max: Vec3::NEG_INFINITY };

    pub fn from_points(points: impl IntoIterator<Item = Vec3>) -> Aabb {
        points.into_iter().fold(Aabb::EMPTY, |b, p| b.grow(p))
    }

    pub fn grow(self, p: Vec3) -> Aabb {
        Aabb { min: self.min.min(p), max: self.max.max(p) }
    }

    pub fn union(self, o: Aabb) -> Aabb {
        Aabb { min: self.min.min(o.min), max: self.max.max(o.max) }
    }

    pub fn is_empty(&self) -> bool {
        !(self.min.cmple(self.max).all())
    }

    pub fn center(&self) -> Vec3 {
        0.5 * (self.min + self.max)
    }

    pub fn extent(&self) -> Vec3 {
        self.max - self.min
    }

    /// The bounds of this box's eight corners after an affine transform.
    pub fn transformed(&self, m: &Mat4) -> Aabb {
        if self.is_empty() {
            return *self;
        }
        Aabb::from_points((0..8).map(|i| {
            let c = Vec3::new(
                if i & 1 == 0 { self.min.x } else { self.max.x },
                if i & 2 == 0 { self.min.y } else { self.max.y },
                if i & 4 == 0 { self.min.z } else { self.max.z },
            );
            m.transform_point3(c)
        }))
    }

    /// The parametric interval `[t0, t1]` in which `ray` is inside the box (slab test), if any,
    /// with the default (robust) slab margin.
    pub fn clip(&self, ray: &Ray) -> Option<(f32, f32)> {
        self.clip_with(ray, Robustness::default().slab_margin)
    }

    /// The slab test; with `margin`, each axis' entry distance shrinks and exit distance grows by
    /// [`SLAB_MARGIN`] (Ize 2013, sized for the GPU's 2.5-ulp division). The distances are
    /// `(b − o)·(1/d)`, never an FMA form, as Ize requires.
    pub fn clip_with(&self, ray: &Ray, margin: bool) -> Option<(f32, f32)> {
        let inv = ray.direction.recip();
        let a = (self.min - ray.origin) * inv;
        let b = (self.max - ray.origin) * inv;
        // 0 * inf = NaN: the direction is zero on an axis and the origin lies in a face plane,
        // so the ray runs inside the (closed) slab: that axis does not bound t at all.
        let on_face = a.is_nan_mask() | b.is_nan_mask();
        let (mut lo, mut hi) = (a.min(b), a.max(b));
        if margin {
            lo = Vec3::new(widen_down(lo.x), widen_down(lo.y), widen_down(lo.z));
            hi = Vec3::new(widen_up(hi.x), widen_up(hi.y), widen_up(hi.z));
        }
        let lo = Vec3::select(on_face, Vec3::NEG_INFINITY, lo);
        let hi = Vec3::select(on_face, Vec3::INFINITY, hi);
        let t0 = lo.max_element().max(ray.tmin);
        let t1 = hi.min_element().min(ray.tmax);
        (t0 <= t1).then_some((t0, t1))
    }
}

/// A ray/triangle intersection: distance and barycentrics of `p1` (u) and `p2` (v).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TriangleHit {
    pub t: f32,
    pub u: f32,
    pub v: f32,
}

/// `t` moved down by the relative slab margin (multiplicative, so ±∞ stay ±∞ and NaN stays NaN).
#[inline]
pub fn widen_down(t: f32) -> f32 {
    t * if t > 0.0 { 1.0 - SLAB_MARGIN } else { 1.0 + SLAB_MARGIN }
}

/// `t` moved up by the relative slab margin.
#[inline]
pub fn widen_up(t: f32) -> f32 {
    t * if t > 0.0 { 1.0 + SLAB_MARGIN } else { 1.0 - SLAB_MARGIN }
}

/// The default (robust) ray/triangle test: watertight with the f64 fallback.
pub fn intersect_triangle(ray: &Ray, p0: Vec3, p1: Vec3, p2: Vec3, tmax: f32) -> Option<TriangleHit> {
    intersect_triangle_with(&Robustness::default(), ray, p0, p1, p2, tmax)
}

/// The ray/triangle test `r` selects.
#[inline]
pub fn intersect_triangle_with(r: &Robustness, ray: &Ray, p0: Vec3, p1: Vec3, p2: Vec3, tmax: f32) -> Option<TriangleHit> {
    match r.triangle {
        TriangleTest::MollerTrumbore => intersect_triangle_mt(ray, p0, p1, p2, tmax),
        TriangleTest::Watertight => intersect_triangle_watertight(ray, p0, p1, p2, tmax, r.f64_fallback),
    }
}

/// Index of the largest component (pbrt-v4 `MaxComponentIndex`; ties go to the later axis).
#[inline]
fn max_component_index(v: Vec3) -> usize {
    if v.x > v.y {
        if v.x > v.z { 0 } else { 2 }
    } else if v.y > v.z {
        1
    } else {
        2
    }
}

/// Whether a triangle has exactly zero area in f32 (collinear or repeated corners): such a
/// triangle is never hit (pbrt-v4), and the scene data leaves it out of every hierarchy.
pub fn zero_area(p0: Vec3, p1: Vec3, p2: Vec3) -> bool {
    (p2 - p0).cross(p1 - p0) == Vec3::ZERO
}

/// Watertight ray/triangle test (Woop, Benthin & Wald 2013; pbrt-v4 `IntersectTriangle`),
/// two-sided, accepting `t` in `(tmin, tmax)`; u, v weight p1 and p2.
///
/// The triangle is moved into a frame where the ray starts at the origin and runs along +z
/// (translate by −o, permute so z is the dominant axis, shear x and y). The 2D edge functions of
/// that frame are computed from the same two vertices, in the same order, by both triangles that
/// share an edge, so a ray can't slip between them. An edge function that rounds to exactly 0 is
/// recomputed with its exact sign ([`exact_edge`], in f32 with FMA, where pbrt-v4 uses f64); only
/// where its products are below 2^-64 does a zero stay, counted as "on the edge", which is
/// conservative: both neighbours report the hit.
/// The final `t > ΔT` test is pbrt-v4's conservative bound on t's rounding error, so that a hit
/// behind or at the origin is never reported (this is what lets error-bound ray offsets work);
/// with `f64_fallback` a t within that bound is decided in f64 instead of rejected.
///
/// `glsl/intersect.glsl` mirrors this operation for operation (`precise` forbids contraction).
pub fn intersect_triangle_watertight(ray: &Ray, p0: Vec3, p1: Vec3, p2: Vec3, tmax: f32, f64_fallback: bool) -> Option<TriangleHit> {
    let o = ray.origin;
    let dir = ray.direction;
    // pbrt-v4: a triangle of zero area (collinear or repeated vertices) is never hit. Without
    // this, rounding can give such a triangle a tiny non-zero det in the sheared frame. (The
    // GPU never sees one: `SceneData::build` leaves them out.)
    if zero_area(p0, p1, p2) {
        return None;
    }
    let kz = max_component_index(dir.abs());
    let kx = if kz == 2 { 0 } else { kz + 1 };
    let ky = if kx == 2 { 0 } else { kx + 1 };
    let d = Vec3::new(dir[kx], dir[ky], dir[kz]);
    let a = p0 - o;
    let b = p1 - o;
    let c = p2 - o;
    let (mut ax, mut ay, mut az) = (a[kx], a[ky], a[kz]);
    let (mut bx, mut by, mut bz) = (b[kx], b[ky], b[kz]);
    let (mut cx, mut cy, mut cz) = (c[kx], c[ky], c[kz]);
    let max_z_raw = az.abs().max(bz.abs()).max(cz.abs());
    let sx = -d.x / d.z;
    let sy = -d.y / d.z;
    let sz = 1.0 / d.z;
    ax += sx * az;
    ay += sy * az;
    bx += sx * bz;
    by += sy * bz;
    cx += sx * cz;
    cy += sy * cz;
    let mut e0 = bx * cy - by * cx;
    let mut e1 = cx * ay - cy * ax;
    let mut e2 = ax * by - ay * bx;
    // A zero has no sign in f32: all three again with their exact signs (pbrt-v4 uses f64; see
    // `exact_edge`). A nonzero rounded difference has the exact sign already.
    if e0 == 0.0 || e1 == 0.0 || e2 == 0.0 {
        e0 = exact_edge(bx, cy, by, cx);
        e1 = exact_edge(cx, ay, cy, ax);
        e2 = exact_edge(ax, by, ay, bx);
    }
    if (e0 < 0.0 || e1 < 0.0 || e2 < 0.0) && (e0 > 0.0 || e1 > 0.0 || e2 > 0.0) {
        return None;
    }
    let det = e0 + e1 + e2;
    // Also rejects NaN (degenerate or non-finite input): the comparison is false.
    if !(det.abs() > 0.0) {
        return None;
    }
    az *= sz;
    bz *= sz;
    cz *= sz;
    let t_scaled = e0 * az + e1 * bz + e2 * cz;
    let inv_det = 1.0 / det;
    let t = t_scaled * inv_det;
    if !(t > ray.tmin && t < tmax) {
        return None;
    }
    // pbrt-v4's conservative error bound on t (its section 6.8.4), with one refinement: pbrt
    // bounds the shear term |s·z| of x' = x + s·z by max|z'| (assuming |d| <= 1), which for rays
    // grazing a triangle exceeds the triangle's whole projected size and rejects real hits (case
    // 5 of HARD_CASES.md). We bound it by |s|·max|z| directly, doubled because |x| <= |x'| + |s·z|,
    // and use γ(8) for the GPU's 2.5-ulp division of s.
    let max_zt = az.abs().max(bz.abs()).max(cz.abs());
    let delta_z = gamma(3) * max_zt;
    let max_xt = ax.abs().max(bx.abs()).max(cx.abs());
    let max_yt = ay.abs().max(by.abs()).max(cy.abs());
    let delta_x = gamma(8) * (max_xt + 2.0 * sx.abs() * max_z_raw);
    let delta_y = gamma(8) * (max_yt + 2.0 * sy.abs() * max_z_raw);
    let delta_e = 2.0 * (gamma(2) * max_xt * max_yt + delta_y * max_xt + delta_x * max_yt);
    let max_e = e0.abs().max(e1.abs()).max(e2.abs());
    let delta_t = 3.0 * (gamma(3) * max_e * max_zt + delta_e * max_zt + delta_z * max_e) * inv_det.abs();
    if t > delta_t {
        return Some(TriangleHit { t, u: e1 * inv_det, v: e2 * inv_det });
    }
    // 0 < t <= ΔT: f32 can't tell a hit just ahead of the origin from one at or behind it. pbrt-v4
    // rejects it, which is right for the surface a ray leaves (its offset origin is behind that
    // plane) but loses real crossings of another surface the origin sits next to: a ray leaving a
    // wall at the floor's seam, 2.6e-6 above the floor and heading into it, passes through it
    // (docs/accuracy.md, "Rays that start next to another surface"). With f64, recompute t from the
    // same f32 inputs and decide against ΔT at f64's unit roundoff instead.
    if !f64_fallback {
        return None;
    }
    let t64 = watertight_t_f64(o, dir, p0, p1, p2, [kx, ky, kz]);
    if t64 > delta_t as f64 * F64_BOUND_SCALE && (t64 as f32) > ray.tmin && (t64 as f32) < tmax {
        Some(TriangleHit { t: t64 as f32, u: e1 * inv_det, v: e2 * inv_det })
    } else {
        None
    }
}

/// ΔT's terms are each a γ(n) ≈ n·u times magnitudes that are the same in f32 and f64, so f64's
/// bound is ΔT × (u_f64 / u_f32) = ΔT × 2^-29; doubled to cover the terms of second order.
const F64_BOUND_SCALE: f64 = 2.0 / (1u64 << 29) as f64;

/// The watertight test's t in f64 from its f32 inputs (exact there): the same translation,
/// permutation, shear and edge functions, rounded at f64's unit roundoff (2^-53) instead of f32's.
/// `glsl/intersect.glsl` mirrors it.
fn watertight_t_f64(o: Vec3, dir: Vec3, p0: Vec3, p1: Vec3, p2: Vec3, [kx, ky, kz]: [usize; 3]) -> f64 {
    let f = |v: Vec3| [v.x as f64, v.y as f64, v.z as f64];
    let (o, dir) = (f(o), f(dir));
    let (sx, sy, sz) = (-dir[kx] / dir[kz], -dir[ky] / dir[kz], 1.0 / dir[kz]);
    let sheared = |p: Vec3| {
        let p = f(p);
        let (x, y, z) = (p[kx] - o[kx], p[ky] - o[ky], p[kz] - o[kz]);
        (x + sx * z, y + sy * z, z * sz)
    };
    let (ax, ay, az) = sheared(p0);
    let (bx, by, bz) = sheared(p1);
    let (cx, cy, cz) = sheared(p2);
    let e0 = bx * cy - by * cx;
    let e1 = cx * ay - cy * ax;
    let e2 = ax * by - ay * bx;
    (e0 * az + e1 * bz + e2 * cz) / (e0 + e1 + e2)
}

/// Products below this (2^-64) may have rounding errors that are subnormal, which a GPU may
/// flush to zero (2^-126 = 2^-64 · 2^-62, and a product's rounding error is at least 2^-47 of it).
/// `exact_edge` in glsl/intersect.glsl has the same literal.
pub const EXACT_EDGE_MIN: f32 = 5.421011e-20;

/// `a·d − b·c` with its sign exact, in f32: Kahan's 2×2 determinant with fused multiply-adds.
/// `w = b·c` rounded; `f = w − b·c` is its rounding error, exact in one FMA; `e = a·d − w`
/// rounded once. Jeannerod, Louvet & Muller (2013, "Further analysis of Kahan's algorithm for the
/// accurate computation of 2×2 determinants", Math. Comp. 82) bound the relative error of `e + f`
/// by 2u, so it is 0 exactly where `a·d − b·c` is and has its sign elsewhere — what the watertight
/// test needs of an edge function that rounds to 0, without f64. Where a product is below
/// [`EXACT_EDGE_MIN`] it answers 0 ("on the edge": the conservative answer, both neighbours hit).
/// `glsl/intersect.glsl` mirrors it.
#[inline]
pub fn exact_edge(a: f32, d: f32, b: f32, c: f32) -> f32 {
    let w = b * c;
    if (a * d).abs().max(w.abs()) < EXACT_EDGE_MIN {
        return 0.0;
    }
    let e = a.mul_add(d, -w);
    let f = (-b).mul_add(c, w);
    e + f
}

/// Möller–Trumbore (1997) ray/triangle test, two-sided, accepting `t` in `(tmin, tmax)`.
///
/// Mirrors `intersect_triangle_mt` in `glsl/intersect.glsl` operation for operation so that the
/// CPU reference and the GPU agree to rounding.
pub fn intersect_triangle_mt(ray: &Ray, p0: Vec3, p1: Vec3, p2: Vec3, tmax: f32) -> Option<TriangleHit> {
    let e1 = p1 - p0;
    let e2 = p2 - p0;
    let pvec = ray.direction.cross(e2);
    let det = e1.dot(pvec);
    if det == 0.0 || !det.is_finite() {
        return None;
    }
    let inv_det = 1.0 / det;
    let tvec = ray.origin - p0;
    let u = tvec.dot(pvec) * inv_det;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let qvec = tvec.cross(e1);
    let v = ray.direction.dot(qvec) * inv_det;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(qvec) * inv_det;
    (t > ray.tmin && t < tmax).then_some(TriangleHit { t, u, v })
}

/// The shared triangle record (`crate::layout`), whose corners are padded to 16 bytes.
impl crate::layout::TrianglePositions {
    pub fn new([p0, p1, p2]: [Vec3; 3]) -> Self {
        Self { p0: p0.extend(0.0).into(), p1: p1.extend(0.0).into(), p2: p2.extend(0.0).into() }
    }

    /// The three corners.
    pub fn corners(&self) -> [Vec3; 3] {
        [self.p0, self.p1, self.p2].map(|p| Vec3::new(p[0], p[1], p[2]))
    }
}
