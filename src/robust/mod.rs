//! Numerical-robustness settings shared by the GPU kernels (as specialization constants) and the
//! CPU reference (as plain arguments), plus the error constants they are sized from.
//!
//! Each knob exists so its cost can be measured (`strahl accuracy`) and its benefit demonstrated
//! (`strahl selftest`, `tests/hard_cases.rs`). [`Robustness::default`] is the robust choice for
//! every knob; [`Robustness::fast`] turns every one off, as strahl did before.
//!
//! References:
//! - S. Woop, C. Benthin, I. Wald, "Watertight Ray/Triangle Intersection", JCGT 2(1), 2013.
//! - T. Ize, "Robust BVH Ray Traversal", JCGT 2(2), 2013 (slab margins of 1 + 2γ(3)).
//! - C. Wächter, N. Binder, "A Fast and Robust Method for Avoiding Self-Intersection",
//!   Ray Tracing Gems ch. 6, 2019.
//! - M. Pharr, W. Jakob, G. Humphreys, pbrt-v4 (2023), sections 6.8 (floating-point error,
//!   `OffsetRayOrigin`) and 6.5.3 (`IntersectTriangle`).

pub mod selftest;

use crate::layout::spec;

/// The unit roundoff of f32: half an ulp of 1.
pub const UNIT_ROUNDOFF: f32 = f32::EPSILON * 0.5;

/// Higham's γ(n) = n·u / (1 − n·u): the relative error bound of n chained roundings (pbrt-v4 eq. 6.28).
pub const fn gamma(n: u32) -> f32 {
    let nu = n as f32 * UNIT_ROUNDOFF;
    nu / (1.0 - nu)
}

/// Relative margin by which BIH/slab intervals are widened on each side.
///
/// Ize (2013) grows t_far by 1 + 2γ(3) for IEEE-exact arithmetic (one reciprocal, one subtraction,
/// one multiplication). Vulkan only promises 2.5 ulp (5 u) for a GPU division, so the plane distance
/// `(plane − o)·(1/d)` carries up to 5u + u + u = 7u; we round up to γ(8) per side (4 ulp), applied to
/// both the entry (shrunk) and exit (grown) distance.
pub const SLAB_MARGIN: f32 = gamma(8);

/// Which ray/triangle test runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum TriangleTest {
    /// Möller & Trumbore 1997: fast, but rays through shared edges and vertices can slip through.
    MollerTrumbore,
    /// Woop, Benthin & Wald 2013 (pbrt-v4's form): edge functions in a ray-aligned sheared frame;
    /// the neighbours of an edge compute the same edge function, so no ray can pass between them.
    #[default]
    Watertight,
}

/// How a secondary ray's origin leaves the surface.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum RayOffset {
    /// The hit point itself (self-intersection is left to the triangle test).
    None,
    /// `FrameParams::ray_epsilon` (scene extent × 1e-5) along the geometric normal: fails both for
    /// geometry far from the origin (too small) and for tiny geometry (too large).
    Fixed,
    /// pbrt-v4 `OffsetRayOrigin`: the hit point recomputed from barycentrics with its error bound
    /// (γ(7)·Σ|bᵢpᵢ|, then through the instance transform), moved along the normal by the bound's
    /// projection and rounded away from the surface.
    #[default]
    ErrorBound,
}

impl RayOffset {
    pub const ALL: [RayOffset; 3] = [RayOffset::None, RayOffset::Fixed, RayOffset::ErrorBound];

    pub fn name(self) -> &'static str {
        match self {
            RayOffset::None => "none",
            RayOffset::Fixed => "fixed",
            RayOffset::ErrorBound => "error-bound",
        }
    }
}

/// Every robustness knob. `Default` is robust; see the module documentation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Robustness {
    pub triangle: TriangleTest,
    /// Watertight only: decide in f64 a t within its own f32 error bound (0 < t ≤ Δt), which
    /// f32 can't tell from a hit at or behind the origin and pbrt-v4 rejects (a ray leaving a wall
    /// at the floor's seam then passes through the floor). On the GPU this needs `shaderFloat64`
    /// (the renderer clears it where the device lacks it, leaving pbrt-v4's answer: a miss).
    /// Edge functions that round to 0 get their exact sign either way, in f32
    /// ([`crate::geometry::exact_edge`]).
    pub f64_fallback: bool,
    /// Widen every slab / BIH plane interval by [`SLAB_MARGIN`] (Ize 2013).
    pub slab_margin: bool,
    pub ray_offset: RayOffset,
    /// Rays with a NaN or infinite origin or direction report no hit without traversal.
    pub reject_non_finite: bool,
}

impl Default for Robustness {
    fn default() -> Self {
        Robustness { triangle: TriangleTest::Watertight, f64_fallback: true, slab_margin: true, ray_offset: RayOffset::ErrorBound, reject_non_finite: true }
    }
}

impl Robustness {
    /// Every knob off: Möller–Trumbore, no margin, fixed epsilon (strahl's original behaviour).
    pub fn fast() -> Robustness {
        Robustness { triangle: TriangleTest::MollerTrumbore, f64_fallback: false, slab_margin: false, ray_offset: RayOffset::Fixed, reject_non_finite: false }
    }

    /// A short name for tables: "robust", "fast", or the differing knobs.
    pub fn name(&self) -> String {
        if *self == Robustness::default() {
            return "robust".into();
        }
        if *self == Robustness::fast() {
            return "fast".into();
        }
        format!(
            "{}{}/{}/offset-{}{}",
            match self.triangle { TriangleTest::MollerTrumbore => "mt", TriangleTest::Watertight => "watertight" },
            if self.triangle == TriangleTest::Watertight { if self.f64_fallback { "+f64" } else { "+f32" } } else { "" },
            if self.slab_margin { "margin" } else { "no-margin" },
            self.ray_offset.name(),
            if self.reject_non_finite { "" } else { "/no-reject" }
        )
    }

    /// `(constant id, value)` pairs for the kernels (ids 32..47 belong to this module).
    pub fn specialization(&self) -> Vec<(u32, u32)> {
        vec![
            (spec::WATERTIGHT, (self.triangle == TriangleTest::Watertight) as u32),
            (spec::WATERTIGHT_F64, self.f64_fallback as u32),
            (spec::SLAB_MARGIN, self.slab_margin as u32),
            (spec::RAY_OFFSET, self.ray_offset as u32),
            (spec::REJECT_NON_FINITE, self.reject_non_finite as u32),
        ]
    }
}

/// The next representable f32 above `v` (pbrt-v4 `NextFloatUp`); mirrored in `glsl/robust.glsl`.
pub fn next_float_up(v: f32) -> f32 {
    if v.is_infinite() && v > 0.0 {
        return v;
    }
    let v = if v == -0.0 { 0.0 } else { v };
    let bits = v.to_bits();
    f32::from_bits(if v >= 0.0 { bits + 1 } else { bits - 1 })
}

/// The next representable f32 below `v` (pbrt-v4 `NextFloatDown`).
pub fn next_float_down(v: f32) -> f32 {
    if v.is_infinite() && v < 0.0 {
        return v;
    }
    let v = if v == 0.0 { -0.0 } else { v };
    let bits = v.to_bits();
    f32::from_bits(if v > 0.0 { bits - 1 } else { bits + 1 })
}

/// pbrt-v4 `OffsetRayOrigin`: moves `p` (with absolute error bound `err` per axis) along the unit
/// normal `n` (towards `side` = ±1) far enough that the exact point lies behind, then rounds each
/// moved coordinate one more ulp away from the surface.
pub fn offset_ray_origin(p: glam::Vec3, err: glam::Vec3, n: glam::Vec3, side: f32) -> glam::Vec3 {
    let d = n.abs().dot(err);
    let offset = d * side * n;
    let po = p + offset;
    let round = |v: f32, o: f32| if o > 0.0 { next_float_up(v) } else if o < 0.0 { next_float_down(v) } else { v };
    glam::Vec3::new(round(po.x, offset.x), round(po.y, offset.y), round(po.z, offset.z))
}
