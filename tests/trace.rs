//! GPU traversal against the CPU reference on random rays: every seed scene, every `--accel`
//! mode, both node memories. Stated tolerance: t agrees within 1e-4 relative; the triangle id
//! agrees except where two triangles are hit at the same t (shared edges, where rounding picks
//! either); hit/miss disagrees on at most 0.1% of rays (rays grazing a silhouette edge).

mod common;

use glam::Vec3;
use strahl::bih::BihParams;
use strahl::geometry::Ray;
use strahl::layout::{limits, GpuRay};
use strahl::reference::trace_scene;
use strahl::render::{Accel, NodeMemory, Renderer, SceneData};
use strahl::scene::Scene;

const SEED_SCENES: [&str; 8] = ["base", "cube", "monkey", "spheres1", "spheres2", "spheres3", "spheres4", "spheres5"];

/// xorshift32, enough for test rays.
struct Rng(u32);
impl Rng {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 17;
        self.0 ^= self.0 << 5;
        (self.0 >> 8) as f32 / 16777216.0
    }
    fn unit(&mut self) -> Vec3 {
        loop {
            let v = Vec3::new(self.next(), self.next(), self.next()) * 2.0 - 1.0;
            let l = v.length();
            if l > 0.05 && l <= 1.0 {
                return v / l;
            }
        }
    }
}

/// Rays from random points in the scene's box (and from the camera) in random directions.
pub fn random_rays(data: &SceneData, camera: Vec3, n: usize, seed: u32) -> Vec<Ray> {
    let mut rng = Rng(seed | 1);
    let (lo, hi) = (data.bounds.min, data.bounds.max);
    (0..n)
        .map(|i| {
            let origin = if i % 4 == 0 { camera } else { lo + (hi - lo) * Vec3::new(rng.next(), rng.next(), rng.next()) };
            let mut d = rng.unit();
            if i % 16 == 1 {
                d = Vec3::new(d.x, 0.0, 0.0).normalize_or(Vec3::X); // axis-aligned: exact zeros
            }
            Ray { origin, direction: d, tmin: 0.0, tmax: f32::INFINITY }
        })
        .collect()
}

fn compare(name: &str, renderer: &mut Renderer, rays: &[Ray], accel: Accel, nodes: NodeMemory) {
    let gpu_rays: Vec<GpuRay> = rays.iter().map(|r| GpuRay { origin: r.origin.into(), tmin: r.tmin, direction: r.direction.into(), tmax: r.tmax }).collect();
    let hits = renderer.trace(&gpu_rays, accel, nodes, false).unwrap();
    let data = renderer.data();
    let (mut id_mismatch, mut hit_miss, mut hits_seen) = (0, 0, 0);
    for (ray, gpu) in rays.iter().zip(&hits) {
        let (cpu, _) = trace_scene(data, ray, accel, false);
        match cpu {
            None => {
                if gpu.instance != limits::NONE {
                    hit_miss += 1;
                }
            }
            Some(c) => {
                hits_seen += 1;
                if gpu.instance == limits::NONE {
                    hit_miss += 1;
                    continue;
                }
                assert!((gpu.t - c.t).abs() <= 1e-4 * c.t.max(1e-3), "{name} {accel:?}: t {} (GPU) vs {} (CPU) for {ray:?}", gpu.t, c.t);
                if gpu.triangle != c.triangle || gpu.instance != c.instance {
                    id_mismatch += 1;
                }
            }
        }
    }
    eprintln!("{name} {accel:?} {nodes:?}: {} rays, {hits_seen} hits, {id_mismatch} same-t id differences, {hit_miss} hit/miss differences", rays.len());
    assert!(hits_seen > rays.len() / 2, "{name}: most rays should hit a closed room");
    assert!(hit_miss as f64 <= 1e-3 * rays.len() as f64, "{name} {accel:?}: {hit_miss} hit/miss disagreements");
    assert!(id_mismatch as f64 <= 1e-3 * rays.len() as f64, "{name} {accel:?}: {id_mismatch} triangle id disagreements");
}

#[test]
fn gpu_hits_equal_cpu_hits_in_every_seed_scene_and_accel_mode() {
    let ctx = common::context();
    for name in SEED_SCENES {
        let path = format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        let scene = Scene::load(path.as_ref()).unwrap();
        let camera = scene.camera(None).unwrap();
        let data = SceneData::build(&scene, &BihParams::default()).unwrap();
        let rays = random_rays(&data, camera.position, 4096, 0x5eed ^ name.len() as u32);
        let fits_uniform = data.nodes.len() <= limits::UNIFORM_NODES as usize;
        let mut renderer = Renderer::new(&ctx, data).unwrap();
        for accel in Accel::ALL {
            compare(name, &mut renderer, &rays, accel, NodeMemory::Storage);
        }
        if fits_uniform {
            compare(name, &mut renderer, &rays, Accel::Bih, NodeMemory::Uniform);
        }
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn every_accel_mode_finds_the_same_closest_hits_on_the_cpu() {
    // BIH equals brute force at the scene level: the `linear` mode is the brute force.
    for name in ["monkey", "spheres3"] {
        let path = format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        let scene = Scene::load(path.as_ref()).unwrap();
        let sah = BihParams { split: strahl::bih::Split::Sah, ..BihParams::default() };
        for params in [BihParams::default(), BihParams { max_depth: 3, leaf_size: 1, ..sah }, BihParams { max_depth: 12, leaf_size: 16, ..BihParams::default() }, sah] {
            let data = SceneData::build(&scene, &params).unwrap();
            let rays = random_rays(&data, scene.camera(None).unwrap().position, 2000, 99);
            for ray in &rays {
                let (brute, _) = trace_scene(&data, ray, Accel::Linear, false);
                for accel in [Accel::Bih, Accel::Faces, Accel::Objects] {
                    let (h, _) = trace_scene(&data, ray, accel, false);
                    assert_eq!(h.map(|h| h.t), brute.map(|h| h.t), "{name} {accel:?} {params:?}");
                }
                // Any-hit agrees with closest-hit on whether something is there.
                let (any, _) = trace_scene(&data, ray, Accel::Bih, true);
                assert_eq!(any.is_some(), brute.is_some());
            }
        }
    }
}

/// The clock lead's recording path — untimed dispatches, each followed by a barrier, then the
/// timed one, in one command buffer (`Renderer::trace_timed` on a GPU) — keeps the hits and is
/// validation-clean. lavapipe has no lead of its own (a CPU device has no clock governor), so
/// the test gives it one.
#[test]
fn timed_traces_after_a_clock_lead_keep_their_hits_and_stay_validation_clean() {
    let mut ctx = common::context();
    assert_eq!(ctx.info.clock_lead_seconds, 0.0, "a CPU device gets no lead");
    let scene = Scene::load(std::path::Path::new(&common::scene_file("cube"))).unwrap();
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    let camera = scene.camera(None).unwrap().position;
    let rays: Vec<GpuRay> = random_rays(&data, camera, 2048, 7).iter().map(|r| GpuRay { origin: r.origin.into(), tmin: r.tmin, direction: r.direction.into(), tmax: r.tmax }).collect();
    let plain = Renderer::new(&ctx, data.clone()).unwrap().trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
    ctx.info.clock_lead_seconds = 0.002;
    let mut renderer = Renderer::new(&ctx, data).unwrap();
    let (hits, times) = renderer.trace_timed(&rays, Accel::Bih, NodeMemory::Storage, false, 3).unwrap();
    assert_eq!(hits, plain, "the lead changes no hit");
    assert_eq!(times.len(), 3);
    assert!(times.iter().all(|t| t.is_finite() && *t > 0.0), "{times:?}");
    drop(renderer);
    common::assert_validation_clean(&ctx);
}
