//! Rays, boxes and the ray/triangle test shared (line by line) with `glsl/intersect.glsl`.

use glam::{Mat4, Vec3};

/// A ray `origin + t * direction` for `t` in `[tmin, tmax]`. The direction need not be unit length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ray {
    pub origin: Vec3,
    pub direction: Vec3,
    pub tmin: f32,
    pub tmax: f32,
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

    /// The parametric interval `[t0, t1]` in which `ray` is inside the box (slab test), if any.
    pub fn clip(&self, ray: &Ray) -> Option<(f32, f32)> {
        let inv = ray.direction.recip();
        let a = (self.min - ray.origin) * inv;
        let b = (self.max - ray.origin) * inv;
        // 0 * inf = NaN: the direction is zero on an axis and the origin lies in a face plane,
        // so the ray runs inside the (closed) slab: that axis does not bound t at all.
        let on_face = a.is_nan_mask() | b.is_nan_mask();
        let lo = Vec3::select(on_face, Vec3::NEG_INFINITY, a.min(b));
        let hi = Vec3::select(on_face, Vec3::INFINITY, a.max(b));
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

/// Möller–Trumbore (1997) ray/triangle test, two-sided, accepting `t` in `(tmin, tmax)`.
///
/// Mirrors `intersect_triangle` in `glsl/intersect.glsl` operation for operation so that the CPU
/// reference and the GPU agree to rounding.
pub fn intersect_triangle(ray: &Ray, p0: Vec3, p1: Vec3, p2: Vec3, tmax: f32) -> Option<TriangleHit> {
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
