//! Random numbers and sampling, mirroring `glsl/sampling.glsl` bit for bit where integer math
//! is involved (the random streams of a pixel are the same on CPU and GPU).

use glam::Vec3;
use std::f32::consts::PI;

/// PCG hash (Jarzynski & Olano 2020).
pub fn pcg_hash(x: u32) -> u32 {
    let state = x.wrapping_mul(747796405).wrapping_add(2891336453);
    let word = ((state >> ((state >> 28) + 4)) ^ state).wrapping_mul(277803737);
    (word >> 22) ^ word
}

pub fn rng_init(seed: u32, frame: u32, pixel: u32) -> u32 {
    pcg_hash(pixel ^ pcg_hash(frame ^ pcg_hash(seed)))
}

/// A float in [0, 1) from the top 24 bits of the next hash.
pub fn rng_next(state: &mut u32) -> f32 {
    *state = pcg_hash(*state);
    (*state >> 8) as f32 * (1.0 / 16777216.0)
}

/// Duff et al. 2017 orthonormal basis around unit `n`.
pub fn onb(n: Vec3) -> (Vec3, Vec3) {
    let s = if n.z >= 0.0 { 1.0 } else { -1.0 };
    let a = -1.0 / (s + n.z);
    let c = n.x * n.y * a;
    (Vec3::new(1.0 + s * n.x * n.x * a, s * c, -s * n.x), Vec3::new(c, s + n.y * n.y * a, -n.y))
}

/// Cosine-weighted direction around `n`; pdf = cos / pi.
pub fn sample_cosine(n: Vec3, u1: f32, u2: f32) -> Vec3 {
    let r = u1.sqrt();
    let phi = 2.0 * PI * u2;
    let (t, b) = onb(n);
    let z = (1.0 - u1).max(0.0).sqrt();
    (r * phi.cos() * t + r * phi.sin() * b + z * n).normalize()
}

/// Uniform barycentrics (of p1, p2) on a triangle.
pub fn sample_triangle(u1: f32, u2: f32) -> (f32, f32) {
    let su = u1.sqrt();
    (su * (1.0 - u2), su * u2)
}

pub fn luminance(c: Vec3) -> f32 {
    c.dot(Vec3::new(0.2126, 0.7152, 0.0722))
}

/// Fresnel reflectance of a smooth dielectric and the transmitted cosine; eta = n_i / n_t.
pub fn fresnel_dielectric(cos_i: f32, eta: f32) -> (f32, f32) {
    let sin2_t = eta * eta * (1.0 - cos_i * cos_i).max(0.0);
    if sin2_t >= 1.0 {
        return (1.0, 0.0);
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    (0.5 * (rs * rs + rp * rp), cos_t)
}

/// Veach's power heuristic (beta = 2).
pub fn power_heuristic(a: f32, b: f32) -> f32 {
    let a2 = a * a;
    a2 / (a2 + b * b)
}
