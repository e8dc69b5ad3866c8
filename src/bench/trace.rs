//! `strahl bench --trace`: trace-only throughput on fixed ray batches, in Mrays/s — the unit of
//! the published anchors (Aila & Laine 2009; Ylitie et al. 2017).
//!
//! Batches, per scene at W×H: one pinhole camera ray per pixel centre (closest hit); from every
//! camera hit one cosine-distributed direction about the facing normal, traced as a diffuse
//! bounce (closest hit) and as an ambient-occlusion/shadow ray (any hit, t ≤ 10% of the scene
//! diagonal). Only the dispatch is timed (GPU timestamps), median of repeats after a warm-up.

use glam::{Vec3, Vec4};
use serde::Serialize;

use crate::bih::BihParams;
use crate::error::Result;
use crate::gpu::Context;
use crate::layout::{limits, GpuHit, GpuRay};
use crate::reference::sampling::{pcg_hash, sample_cosine};
use crate::render::{Accel, NodeMemory, Renderer, SceneData};
use crate::scene::Scene;

#[derive(Clone, Debug, Serialize)]
pub struct TraceRow {
    pub scene: String,
    pub triangles: u64,
    pub accel: String,
    /// `camera`, `diffuse` or `ao`.
    pub batch: String,
    /// `closest` or `any`.
    pub query: String,
    pub rays: u64,
    pub hits: u64,
    pub median_ms: f64,
    pub mrays_per_second: f64,
    pub repeat_ms: Vec<f64>,
}

fn gpu_ray(origin: Vec3, direction: Vec3, tmax: f32) -> GpuRay {
    GpuRay { origin: origin.into(), tmin: 0.0, direction: direction.into(), tmax }
}

/// Camera rays through pixel centres.
pub fn camera_rays(data: &SceneData, camera: &crate::scene::Camera, width: u32, height: u32) -> Vec<GpuRay> {
    let p = data.frame_params(camera, width, height, 0, 0);
    let (f, r, u) = (Vec3::from(p.camera_forward), Vec3::from(p.camera_right), Vec3::from(p.camera_up));
    (0..height)
        .flat_map(|y| (0..width).map(move |x| (x, y)))
        .map(|(x, y)| {
            let nx = (x as f32 + 0.5) / width as f32 * 2.0 - 1.0;
            let ny = (y as f32 + 0.5) / height as f32 * 2.0 - 1.0;
            gpu_ray(camera.position, f + nx * r - ny * u, f32::INFINITY)
        })
        .collect()
}

/// The world-space hit point and unit geometric normal facing the ray.
pub fn hit_frame(data: &SceneData, ray: &GpuRay, hit: &GpuHit) -> (Vec3, Vec3) {
    let inst = &data.instances[hit.instance as usize];
    let rows = [inst.world_to_object_0, inst.world_to_object_1, inst.world_to_object_2].map(|r| Vec4::from(r).truncate());
    let t = &data.triangle_positions[hit.triangle as usize];
    let n = (Vec3::from(t.p1) - Vec3::from(t.p0)).cross(Vec3::from(t.p2) - Vec3::from(t.p0));
    let mut n = (n.x * rows[0] + n.y * rows[1] + n.z * rows[2]).normalize();
    let d = Vec3::from(ray.direction);
    if n.dot(d) > 0.0 {
        n = -n;
    }
    (Vec3::from(ray.origin) + hit.t * d, n)
}

/// Secondary rays from every camera hit: cosine-distributed about the facing normal, with
/// origins offset by the renderer's epsilon.
pub fn secondary_rays(data: &SceneData, camera: &[GpuRay], hits: &[GpuHit], tmax: f32) -> Vec<GpuRay> {
    let eps = (data.bounds.extent().length() * 1e-5).max(1e-6);
    camera
        .iter()
        .zip(hits)
        .enumerate()
        .filter(|(_, (_, h))| h.instance != limits::NONE)
        .map(|(i, (r, h))| {
            let (p, n) = hit_frame(data, r, h);
            let a = pcg_hash(i as u32 ^ 0x9e37_79b9);
            let b = pcg_hash(a);
            let u = |x: u32| (x >> 8) as f32 / 16_777_216.0;
            gpu_ray(p + eps * n, sample_cosine(n, u(a), u(b)), tmax)
        })
        .collect()
}

/// Measures every batch of every scene.
pub fn run(ctx: &Context, scenes: &[std::path::PathBuf], width: u32, height: u32, repeats: u32, accel: Accel, mut progress: impl FnMut(&str)) -> Result<Vec<TraceRow>> {
    let mut rows = Vec::new();
    for path in scenes {
        let scene = Scene::load(path)?;
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        progress(&name);
        let camera = scene.camera(None)?;
        let triangles = scene.stats().triangles;
        let data = SceneData::build(&scene, &BihParams::default())?;
        let ao_tmax = 0.1 * data.bounds.extent().length();
        let mut renderer = Renderer::new(ctx, data.clone())?;
        let cam = camera_rays(&data, &camera, width, height);
        let mut batches: Vec<(&str, Vec<GpuRay>, bool)> = Vec::new();
        let (cam_hits, _) = renderer.trace_timed(&cam, accel, NodeMemory::Storage, false, 1)?;
        batches.push(("camera", cam.clone(), false));
        batches.push(("diffuse", secondary_rays(&data, &cam, &cam_hits, f32::INFINITY), false));
        batches.push(("ao", secondary_rays(&data, &cam, &cam_hits, ao_tmax), true));
        for (batch, rays, any) in batches {
            // One untimed pass warms caches and clocks; then the timed repeats.
            let (hits, mut times) = renderer.trace_timed(&rays, accel, NodeMemory::Storage, any, repeats + 1)?;
            times.remove(0);
            let mut sorted = times.clone();
            sorted.sort_by(|a, b| a.total_cmp(b));
            let median = sorted[sorted.len() / 2];
            rows.push(TraceRow {
                scene: name.clone(),
                triangles,
                accel: accel.name().into(),
                batch: batch.into(),
                query: if any { "any" } else { "closest" }.into(),
                rays: rays.len() as u64,
                hits: hits.iter().filter(|h| h.instance != limits::NONE).count() as u64,
                median_ms: median * 1e3,
                mrays_per_second: rays.len() as f64 / median / 1e6,
                repeat_ms: times.iter().map(|t| t * 1e3).collect(),
            });
        }
    }
    Ok(rows)
}

pub fn markdown(rows: &[TraceRow]) -> String {
    let mut s = String::from("| scene | triangles | accel | batch | query | rays | hits | median ms | Mrays/s |\n|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        s += &format!("| {} | {} | {} | {} | {} | {} | {} | {:.3} | {:.1} |\n", r.scene, r.triangles, r.accel, r.batch, r.query, r.rays, r.hits, r.median_ms, r.mrays_per_second);
    }
    s
}
