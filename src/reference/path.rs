//! The path tracer of `glsl/path.glsl`, on the CPU: same estimator, same random stream layout.

use glam::{Vec2, Vec3, Vec4};
use rayon::prelude::*;
use std::f32::consts::PI;

use super::sampling::*;
use super::trace::{trace_scene_with, RefHit};
use crate::robust::{gamma, offset_ray_origin, RayOffset, Robustness};
use crate::geometry::Ray;
use crate::layout::{light, limits, material, FrameParams, GpuTexture};
use crate::render::{Accel, Image, SceneData};

struct Surface {
    position: Vec3,
    /// Absolute error bound of `position` per axis (error-bound ray offsets only).
    position_error: Vec3,
    geometric_normal: Vec3,
    shading_normal: Vec3,
    front_face: bool,
    base_color: Vec3,
    emission: Vec3,
    kind: u32,
    ior: f32,
}

fn rows(r: [[f32; 4]; 3]) -> [Vec4; 3] {
    r.map(Vec4::from)
}

fn transform_point(r: &[Vec4; 3], p: Vec3) -> Vec3 {
    Vec3::new(r[0].truncate().dot(p) + r[0].w, r[1].truncate().dot(p) + r[1].w, r[2].truncate().dot(p) + r[2].w)
}

fn transform_vector(r: &[Vec4; 3], d: Vec3) -> Vec3 {
    Vec3::new(r[0].truncate().dot(d), r[1].truncate().dot(d), r[2].truncate().dot(d))
}

fn srgb_to_linear(c: f32) -> f32 {
    if c > 0.04045 { ((c + 0.055) / 1.055).powf(2.4) } else { c / 12.92 }
}

fn fetch(data: &SceneData, tex: &GpuTexture, x: i32, y: i32) -> Vec3 {
    let (w, h) = (tex.width as i32, tex.height as i32);
    let (x, y) = (x.rem_euclid(w), y.rem_euclid(h));
    let t = data.texels[(tex.offset + y as u32 * tex.width + x as u32) as usize].to_le_bytes();
    Vec3::new(srgb_to_linear(t[0] as f32 / 255.0), srgb_to_linear(t[1] as f32 / 255.0), srgb_to_linear(t[2] as f32 / 255.0))
}

fn sample_texture(data: &SceneData, index: u32, uv: Vec2) -> Vec3 {
    let tex = &data.textures[index as usize];
    let p = uv * Vec2::new(tex.width as f32, tex.height as f32) - 0.5;
    let f = p - p.floor();
    let (x, y) = (p.x.floor() as i32, p.y.floor() as i32);
    let c00 = fetch(data, tex, x, y);
    let c10 = fetch(data, tex, x + 1, y);
    let c01 = fetch(data, tex, x, y + 1);
    let c11 = fetch(data, tex, x + 1, y + 1);
    c00.lerp(c10, f.x).lerp(c01.lerp(c11, f.x), f.y)
}

fn surface_at(data: &SceneData, hit: &RefHit, origin: Vec3, direction: Vec3, offset: RayOffset) -> Surface {
    let inst = &data.instances[hit.instance as usize];
    let w2o = rows([inst.world_to_object_0, inst.world_to_object_1, inst.world_to_object_2]);
    let tp = &data.triangle_positions[hit.triangle as usize];
    let tri = &data.triangles[hit.triangle as usize];
    let mat = &data.materials[tri.material as usize];
    let to_world_normal = |n: Vec3| n.x * w2o[0].truncate() + n.y * w2o[1].truncate() + n.z * w2o[2].truncate();
    let [p0, p1, p2] = tp.corners();
    // The inverse transpose keeps a mirrored instance's front side (glsl/path.glsl says why).
    let mut ng = to_world_normal((p1 - p0).cross(p2 - p0)).normalize();
    let w = 1.0 - hit.u - hit.v;
    let (a, b, c) = (&data.vertices[tri.v0 as usize], &data.vertices[tri.v1 as usize], &data.vertices[tri.v2 as usize]);
    let ns = to_world_normal(w * Vec3::from(a.normal) + hit.u * Vec3::from(b.normal) + hit.v * Vec3::from(c.normal));
    let front_face = ng.dot(direction) < 0.0;
    if !front_face {
        ng = -ng;
    }
    let len = ns.length();
    let mut ns = if len > 0.0 { ns / len } else { ng };
    if ns.dot(ng) < 0.0 {
        ns = -ns;
    }
    let mut base_color = Vec3::from(mat.base_color);
    if mat.base_color_texture != limits::NONE {
        let uv = w * Vec2::from(a.uv) + hit.u * Vec2::from(b.uv) + hit.v * Vec2::from(c.uv);
        base_color *= sample_texture(data, mat.base_color_texture, uv);
    }
    let (mut position, mut position_error) = (origin + hit.t * direction, Vec3::ZERO);
    if offset == RayOffset::ErrorBound {
        // pbrt-v4: the barycentric point with its bound γ(7)·Σ|bᵢpᵢ|, then through the transform.
        let o2w = rows([inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2]);
        let bw = 1.0 - hit.u - hit.v;
        let po = bw * p0 + hit.u * p1 + hit.v * p2;
        let eo = gamma(7) * ((bw * p0).abs() + (hit.u * p1).abs() + (hit.v * p2).abs());
        position = transform_point(&o2w, po);
        for i in 0..3 {
            let m = o2w[i].truncate().abs();
            position_error[i] = gamma(3) * (m.dot(po.abs()) + o2w[i].w.abs()) + (1.0 + gamma(3)) * m.dot(eo);
        }
    }
    Surface {
        position,
        position_error,
        geometric_normal: ng,
        shading_normal: ns,
        front_face,
        base_color,
        emission: mat.emission.into(),
        kind: mat.kind,
        ior: mat.ior,
    }
}

/// The CPU path tracer over `data` with the frame constants `params`.
pub struct PathTracer<'a> {
    pub data: &'a SceneData,
    pub params: FrameParams,
    pub accel: Accel,
}

/// The robustness knobs a CPU render uses (the GPU's `Variant::robustness`).
type Knobs<'r> = &'r Robustness;

/// Russian roulette's survival probability q = clamp(max component of the throughput, RR_Q_MIN,
/// RR_Q_MAX), as `glsl/path.glsl` computes it (see the reasoning and references there).
pub const RR_Q_MIN: f32 = 0.05;
pub const RR_Q_MAX: f32 = 0.95;

/// The survival probability of a path with `throughput` at a roulette (mirrors `glsl/path.glsl`).
pub fn roulette_probability(throughput: Vec3) -> f32 {
    throughput.max_element().clamp(RR_Q_MIN, RR_Q_MAX)
}

impl PathTracer<'_> {
    fn offset(&self, s: &Surface, side: f32, r: Knobs) -> Vec3 {
        match r.ray_offset {
            RayOffset::None => s.position,
            RayOffset::Fixed => s.position + side * self.params.ray_epsilon * s.geometric_normal,
            RayOffset::ErrorBound => offset_ray_origin(s.position, s.position_error, s.geometric_normal, side),
        }
    }

    fn occluded(&self, origin: Vec3, direction: Vec3, tmax: f32, r: Knobs) -> bool {
        trace_scene_with(self.data, &Ray { origin, direction, tmin: 0.0, tmax }, self.accel, true, r).0.is_some()
    }

    fn choose_light(&self, u: f32) -> usize {
        self.data.lights.partition_point(|l| l.cdf <= u).min(self.data.lights.len() - 1)
    }

    fn light_pdf(&self, emission: Vec3, dist: f32, cos_light: f32) -> f32 {
        let area_pdf = PI * luminance(emission) / self.params.light_weight_total;
        area_pdf * dist * dist / cos_light.max(1e-12)
    }

    fn direct_light(&self, s: &Surface, rng: &mut u32, r: Knobs) -> Vec3 {
        if self.data.lights.is_empty() {
            return Vec3::ZERO;
        }
        let l = &self.data.lights[self.choose_light(rng_next(rng))];
        let u1 = rng_next(rng);
        let u2 = rng_next(rng);
        let origin = self.offset(s, 1.0, r);
        let f = s.base_color / PI;
        if l.kind == light::TRIANGLE {
            let inst = &self.data.instances[l.instance as usize];
            let o2w = rows([inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2]);
            let tp = &self.data.triangle_positions[l.triangle as usize];
            let [p0, p1, p2] = tp.corners();
            let (b1, b2) = sample_triangle(u1, u2);
            let p_obj = (1.0 - b1 - b2) * p0 + b1 * p1 + b2 * p2;
            let p = transform_point(&o2w, p_obj);
            let nl = transform_vector(&o2w, p1 - p0).cross(transform_vector(&o2w, p2 - p0)).normalize();
            let to_light = p - origin;
            let dist = to_light.length();
            let wi = to_light / dist;
            let cos_surface = s.shading_normal.dot(wi);
            let cos_light = nl.dot(wi).abs();
            if cos_surface <= 0.0 || s.geometric_normal.dot(wi) <= 0.0 || cos_light <= 0.0 {
                return Vec3::ZERO;
            }
            let blocked = if r.ray_offset == RayOffset::ErrorBound {
                // pbrt-v4 SpawnRayTo: offset the light point by its own error bound too.
                let e_obj = gamma(7) * (((1.0 - b1 - b2) * p0).abs() + (b1 * p1).abs() + (b2 * p2).abs());
                let mut e_w = Vec3::ZERO;
                for i in 0..3 {
                    let m = o2w[i].truncate().abs();
                    e_w[i] = gamma(3) * (m.dot(p_obj.abs()) + o2w[i].w.abs()) + (1.0 + gamma(3)) * m.dot(e_obj);
                }
                let side = if nl.dot(origin - p) >= 0.0 { 1.0 } else { -1.0 };
                let target = offset_ray_origin(p, e_w, nl, side);
                self.occluded(origin, target - origin, 1.0 - 1e-4, r)
            } else {
                self.occluded(origin, wi, dist * (1.0 - 1e-4), r)
            };
            if blocked {
                return Vec3::ZERO;
            }
            let emission = Vec3::from(self.data.materials[self.data.triangles[l.triangle as usize].material as usize].emission);
            let pdf = self.light_pdf(emission, dist, cos_light);
            let weight = power_heuristic(pdf, cos_surface / PI);
            return f * emission * cos_surface * weight / pdf;
        }
        let (wi, tmax, radiance) = if l.kind == light::POINT {
            let to_light = Vec3::from(l.vector) - origin;
            let dist = to_light.length();
            (to_light / dist, dist, Vec3::from(l.power) / (dist * dist))
        } else {
            (-Vec3::from(l.vector), f32::INFINITY, Vec3::from(l.power))
        };
        let cos_surface = s.shading_normal.dot(wi);
        if cos_surface <= 0.0 || s.geometric_normal.dot(wi) <= 0.0 || self.occluded(origin, wi, tmax, r) {
            return Vec3::ZERO;
        }
        f * radiance * cos_surface / l.select_pdf
    }

    /// One path sample, as `trace_path` in `glsl/path.glsl`.
    pub fn trace_path(&self, origin: Vec3, direction: Vec3, rng: &mut u32) -> Vec3 {
        self.trace_path_with(origin, direction, rng, &Robustness::default())
    }

    /// [`PathTracer::trace_path`] with the robustness knobs `r`.
    pub fn trace_path_with(&self, origin: Vec3, direction: Vec3, rng: &mut u32, r: Knobs) -> Vec3 {
        self.trace_path_with_roulette(origin, direction, rng, r, None)
    }

    /// [`PathTracer::trace_path_with`] with Russian roulette after `roulette` bounce rays (None:
    /// off), as `Renderer::set_russian_roulette` compiles it into the GPU kernel.
    pub fn trace_path_with_roulette(&self, mut origin: Vec3, mut direction: Vec3, rng: &mut u32, r: Knobs, roulette: Option<u32>) -> Vec3 {
        let mut radiance = Vec3::ZERO;
        let mut throughput = Vec3::ONE;
        let mut specular = true;
        let mut bsdf_pdf = 0.0;
        let mut depth = 0;
        loop {
            let (hit, _) = trace_scene_with(self.data, &Ray { origin, direction, tmin: 0.0, tmax: f32::INFINITY }, self.accel, false, r);
            let Some(hit) = hit else {
                radiance += throughput * Vec3::from(self.params.environment);
                break;
            };
            let s = surface_at(self.data, &hit, origin, direction, r.ray_offset);
            if s.emission != Vec3::ZERO {
                let mut weight = 1.0;
                if !specular {
                    let dist = hit.t * direction.length();
                    let cos_light = s.geometric_normal.dot(direction).abs() / direction.length();
                    weight = power_heuristic(bsdf_pdf, self.light_pdf(s.emission, dist, cos_light));
                }
                radiance += throughput * s.emission * weight;
            }
            if depth >= self.params.bounces {
                break;
            }
            let d = direction.normalize();
            if s.kind == material::DIFFUSE {
                radiance += throughput * self.direct_light(&s, rng, r);
                let u1 = rng_next(rng);
                let u2 = rng_next(rng);
                let wi = sample_cosine(s.shading_normal, u1, u2);
                if wi.dot(s.geometric_normal) <= 0.0 {
                    break;
                }
                throughput *= s.base_color;
                bsdf_pdf = wi.dot(s.shading_normal) / PI;
                specular = false;
                origin = self.offset(&s, 1.0, r);
                direction = wi;
            } else if s.kind == material::MIRROR {
                throughput *= s.base_color;
                specular = true;
                origin = self.offset(&s, 1.0, r);
                direction = d - 2.0 * d.dot(s.shading_normal) * s.shading_normal;
                if direction.dot(s.geometric_normal) <= 0.0 {
                    break;
                }
            } else {
                let eta = if s.front_face { 1.0 / s.ior } else { s.ior };
                let cos_i = -d.dot(s.shading_normal);
                let (reflectance, cos_t) = fresnel_dielectric(cos_i, eta);
                throughput *= s.base_color;
                specular = true;
                if rng_next(rng) < reflectance {
                    origin = self.offset(&s, 1.0, r);
                    direction = d - 2.0 * d.dot(s.shading_normal) * s.shading_normal;
                } else {
                    origin = self.offset(&s, -1.0, r);
                    direction = (eta * d + (eta * cos_i - cos_t) * s.shading_normal).normalize();
                }
            }
            if throughput == Vec3::ZERO {
                break;
            }
            // Russian roulette on bounce ray depth + 1 (glsl/path.glsl): unbiased, see there.
            if roulette.is_some_and(|start| depth >= start) {
                let q = roulette_probability(throughput);
                if rng_next(rng) >= q {
                    break;
                }
                throughput /= q;
            }
            depth += 1;
        }
        radiance
    }

    /// Renders `frames` frames as `render.comp` does (same pixel jitter and random streams),
    /// in parallel over rows; non-finite samples are dropped and counted.
    pub fn render(&self, frames: u32) -> (Image, u64) {
        self.render_with(frames, &Robustness::default())
    }

    /// [`PathTracer::render`] with the robustness knobs `r`.
    pub fn render_with(&self, frames: u32, r: Knobs) -> (Image, u64) {
        self.render_with_roulette(frames, r, None)
    }

    /// [`PathTracer::render_with`] with Russian roulette after `roulette` bounce rays (None: off).
    pub fn render_with_roulette(&self, frames: u32, r: Knobs, roulette: Option<u32>) -> (Image, u64) {
        let (w, h) = (self.params.width, self.params.height);
        let p = &self.params;
        let rows: Vec<(Vec<Vec3>, u64)> = (0..h)
            .into_par_iter()
            .map(|y| {
                let mut bad = 0;
                let row = (0..w)
                    .map(|x| {
                        let index = y * w + x;
                        let mut sum = Vec3::ZERO;
                        for frame in 0..frames {
                            let mut rng = rng_init(p.seed, frame, index);
                            let jx = rng_next(&mut rng);
                            let jy = rng_next(&mut rng);
                            let ndc = Vec2::new((x as f32 + jx) / w as f32, (y as f32 + jy) / h as f32) * 2.0 - 1.0;
                            let dir = Vec3::from(p.camera_forward) + ndc.x * Vec3::from(p.camera_right) - ndc.y * Vec3::from(p.camera_up);
                            let l = self.trace_path_with_roulette(p.camera_origin.into(), dir, &mut rng, r, roulette);
                            if l.is_finite() { sum += l } else { bad += 1 }
                        }
                        sum / frames as f32
                    })
                    .collect();
                (row, bad)
            })
            .collect();
        let bad = rows.iter().map(|r| r.1).sum();
        (Image { width: w, height: h, pixels: rows.into_iter().flat_map(|r| r.0).collect() }, bad)
    }
}
