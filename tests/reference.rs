//! GPU renders against the CPU reference path tracer, and determinism.
//!
//! Statistical bound: each image is split into 4x3 blocks; for each block and channel, the mean
//! of 12 independent GPU renders (seeds 0..12) and of 12 independent CPU renders (seeds
//! 100..112) must agree to |z| < 6 under Welch's test using the spread between renders, and so
//! must the whole-image means. The estimator is unbiased on both sides, so a
//! difference in what they compute (not just noise) shows up as a large z.

mod common;

use glam::Vec3;
use strahl::bih::BihParams;
use strahl::reference::PathTracer;
use strahl::render::{Accel, Image, NodeMemory, RenderSettings, Renderer, SceneData};
use strahl::scene::Scene;

const RUNS: u32 = 12;
fn runs() -> u32 { std::env::var("STRAHL_REFERENCE_RUNS").ok().and_then(|v| v.parse().ok()).unwrap_or(RUNS) }
const W: u32 = 32;
const H: u32 = 24;

fn compare_with_reference(name: &str, scene: &Scene, bounces: u32, frames: u32) {
    let ctx = common::context();
    let camera = scene.camera(None).unwrap();
    let data = SceneData::build(scene, &BihParams::default()).unwrap();
    let mut renderer = Renderer::new(&ctx, data.clone()).unwrap();
    let mut gpu = Vec::new();
    let mut cpu = Vec::new();
    for run in 0..runs() {
        let settings = RenderSettings { width: W, height: H, frames, bounces, seed: run, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
        let (img, stats) = renderer.render(&settings, |_| {}).unwrap();
        assert_eq!(stats.non_finite_samples, 0, "{name}: NaN samples on the GPU");
        gpu.push(common::block_means(&img));
        let tracer = PathTracer { data: &data, params: data.frame_params(&camera, W, H, bounces, 100 + run), accel: Accel::Bih };
        let (img, bad) = tracer.render(frames);
        assert_eq!(bad, 0, "{name}: NaN samples on the CPU");
        cpu.push(common::block_means(&img));
    }
    let (gm, gv) = common::mean_and_var(&gpu);
    let (cm, cv) = common::mean_and_var(&cpu);
    let n = runs() as f32;
    let mut worst = 0.0f32;
    for b in 0..gm.len() {
        for c in 0..3 {
            let se = ((gv[b][c] + cv[b][c]) / n).sqrt().max(1e-6);
            let z = (gm[b][c] - cm[b][c]) / se;
            worst = worst.max(z.abs());
            assert!(z.abs() < 6.0, "{name}: block {b} channel {c}: GPU {} vs CPU {} (z = {z})", gm[b][c], cm[b][c]);
        }
    }
    // The whole image as one block: the sharpest test of a global bias.
    let whole = |runs: &[Vec<Vec3>]| runs.iter().map(|r| vec![r.iter().sum::<Vec3>() / r.len() as f32]).collect::<Vec<_>>();
    let (g, gv1) = common::mean_and_var(&whole(&gpu));
    let (c, cv1) = common::mean_and_var(&whole(&cpu));
    let z = (g[0] - c[0]) / ((gv1[0] + cv1[0]) / n).max(Vec3::splat(1e-12)).powf(0.5);
    eprintln!("{name}: GPU mean {}, CPU mean {}, worst block |z| {worst:.2}, image z {z}", g[0], c[0]);
    assert!(z.abs().max_element() < 6.0, "{name}: image means {} vs {} (z = {z})", g[0], c[0]);
    drop(renderer);
    common::assert_validation_clean(&ctx);
}

fn seed_scene(name: &str) -> Scene {
    Scene::load(format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR")).as_ref()).unwrap()
}

#[test]
fn gpu_matches_cpu_reference_in_the_furnace_box() {
    compare_with_reference("furnace", &common::furnace_box(0.5), 3, 2);
}

#[test]
fn gpu_matches_cpu_reference_in_seed_scenes() {
    for name in ["cube", "monkey", "spheres2"] {
        compare_with_reference(name, &seed_scene(name), 5, 4);
    }
}

#[test]
fn renders_repeat_bit_for_bit_and_depend_on_the_seed() {
    let ctx = common::context();
    let scene = seed_scene("spheres1");
    let camera = scene.camera(None).unwrap();
    let mut renderer = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    let mut s = RenderSettings { width: 24, height: 16, frames: 3, bounces: 5, seed: 42, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
    let (a, _) = renderer.render(&s, |_| {}).unwrap();
    let (b, _) = renderer.render(&s, |_| {}).unwrap();
    let bits = |i: &Image| i.pixels.iter().flat_map(|p| p.to_array().map(f32::to_bits)).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b), "same seed, same device: bit-identical");
    s.seed = 43;
    let (c, _) = renderer.render(&s, |_| {}).unwrap();
    assert_ne!(bits(&a), bits(&c), "another seed gives another image");
    // Tile shape changes the dispatch, not the image: each pixel owns its random stream.
    s.seed = 42;
    s.tile = (16, 4);
    let (d, _) = renderer.render(&s, |_| {}).unwrap();
    assert_eq!(bits(&a), bits(&d));
}

fn shared_model(rel: &str) -> Option<Scene> {
    let path = format!("{}/../shared/models/{rel}", env!("CARGO_MANIFEST_DIR"));
    if !std::path::Path::new(&path).exists() {
        eprintln!("skipping {rel}: ../shared/models is not present");
        return None;
    }
    Some(Scene::load(path.as_ref()).unwrap())
}

#[test]
fn gpu_matches_cpu_reference_on_textured_and_instanced_models() {
    // Textures (bilinear sRGB fetches), glTF cameras, the default environment, instancing.
    for rel in ["Duck/glTF-Binary/Duck.glb", "BoxTextured/glTF/BoxTextured.gltf", "SimpleMeshes/glTF/SimpleMeshes.gltf"] {
        if let Some(scene) = shared_model(rel) {
            compare_with_reference(rel, &scene, 3, 2);
        }
    }
}

#[test]
fn every_shared_model_renders_without_nan() {
    let ctx = common::context();
    let dir = format!("{}/../shared/models", env!("CARGO_MANIFEST_DIR"));
    let Ok(models) = std::fs::read_dir(&dir) else {
        eprintln!("skipping: {dir} is not present");
        return;
    };
    let mut rendered = 0;
    for model in models {
        let model = model.unwrap().path();
        for variant in ["glTF", "glTF-Binary", "glTF-Embedded"] {
            let Ok(files) = std::fs::read_dir(model.join(variant)) else { continue };
            for f in files {
                let f = f.unwrap().path();
                if !matches!(f.extension().and_then(|e| e.to_str()), Some("gltf") | Some("glb")) {
                    continue;
                }
                let scene = Scene::load(&f).unwrap();
                let camera = scene.camera(None).unwrap();
                let mut r = Renderer::new(&ctx, SceneData::build(&scene, &strahl::bih::BihParams::default()).unwrap()).unwrap();
                let s = RenderSettings { width: 16, height: 12, frames: 1, bounces: 3, seed: 0, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
                let (img, stats) = r.render(&s, |_| {}).unwrap();
                assert_eq!(stats.non_finite_samples, 0, "{}", f.display());
                assert!(img.pixels.iter().all(|p| p.is_finite() && p.min_element() >= 0.0), "{}", f.display());
                assert!(img.mean().max_element() > 0.0, "{}: black image", f.display());
                rendered += 1;
            }
        }
    }
    assert!(rendered >= 20, "rendered {rendered} model files");
    common::assert_validation_clean(&ctx);
}
