//! GPU renders on lavapipe against known answers.

mod common;

use strahl::bih::BihParams;
use strahl::render::{Accel, NodeMemory, RenderSettings, Renderer, SceneData};

fn settings(scene: &strahl::scene::Scene, bounces: u32, frames: u32) -> RenderSettings {
    RenderSettings { width: 32, height: 24, frames, bounces, seed: 7, accel: Accel::Bih, nodes: NodeMemory::Storage, camera: scene.cameras[0], tile: (8, 8) }
}

#[test]
fn closed_box_furnace_sums_the_geometric_series() {
    let ctx = common::context();
    let scene = common::furnace_box(0.5);
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    let mut renderer = Renderer::new(&ctx, data).unwrap();
    for bounces in [0u32, 1, 2, 5] {
        let (image, stats) = renderer.render(&settings(&scene, bounces, 96), |_| {}).unwrap();
        let expected: f32 = (0..=bounces).map(|k| 0.5f32.powi(k as i32)).sum();
        let mean = image.mean();
        eprintln!("bounces {bounces}: mean {mean} expected {expected}");
        assert_eq!(stats.non_finite_samples, 0);
        for c in mean.to_array() {
            assert!((c - expected).abs() < 0.0025 * expected, "bounces {bounces}: mean {c}, expected {expected}");
        }
    }
    drop(renderer);
    common::assert_validation_clean(&ctx);
}

/// A 20 m floor of albedo `albedo` seen straight down from 0.5 m, lit by `light` only.
fn lit_floor(light: strahl::scene::PunctualLight, albedo: f32) -> strahl::scene::Scene {
    use glam::{Mat4, Vec3};
    use strahl::scene::*;
    let floor = Mesh {
        name: "floor".into(),
        positions: vec![Vec3::new(-10., 0., -10.), Vec3::new(10., 0., -10.), Vec3::new(10., 0., 10.), Vec3::new(-10., 0., 10.)],
        normals: vec![],
        uvs: vec![],
        triangles: vec![[0, 2, 1], [0, 3, 2]],
        triangle_materials: vec![0, 0],
    };
    Scene {
        meshes: vec![floor],
        instances: vec![Instance { mesh: 0, object_to_world: Mat4::IDENTITY }],
        materials: vec![Material { base_color: Vec3::splat(albedo), ..Default::default() }],
        lights: vec![light],
        cameras: vec![Camera { position: Vec3::new(0.0, 0.5, 0.0), forward: Vec3::NEG_Y, up: Vec3::Z, yfov: 0.05 }],
        ..Default::default()
    }
}

#[test]
fn punctual_lights_give_the_analytic_radiance() {
    use glam::Vec3;
    use strahl::scene::PunctualLight;
    let ctx = common::context();
    // Point light of intensity I at height h above a Lambertian floor: L = (albedo / pi) I / h^2.
    // Directional light of irradiance E straight down: L = (albedo / pi) E. The camera sees a
    // tiny patch right below, so cos = 1 and d = h there (to 0.1%).
    let cases = [
        (PunctualLight::Point { position: Vec3::new(0.0, 2.0, 0.0), intensity: Vec3::new(4.0, 8.0, 2.0) }, Vec3::new(4.0, 8.0, 2.0) / 4.0),
        (PunctualLight::Directional { direction: Vec3::NEG_Y, irradiance: Vec3::new(1.0, 0.5, 2.0) }, Vec3::new(1.0, 0.5, 2.0)),
    ];
    for (light, irradiance) in cases {
        let scene = lit_floor(light, 0.5);
        let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
        // One bounce: direct light only, which for a delta light has no variance.
        let (img, _) = r.render(&settings(&scene, 1, 2), |_| {}).unwrap();
        let expected = irradiance * 0.5 / std::f32::consts::PI;
        let got = img.mean();
        eprintln!("{light:?}: {got} expected {expected}");
        assert!((got - expected).abs().max_element() < 2e-3 * expected.max_element(), "{light:?}: {got} vs {expected}");
        // Zero bounces: the light itself is invisible (no emitter is seen directly).
        let (dark, _) = r.render(&settings(&scene, 0, 1), |_| {}).unwrap();
        assert_eq!(dark.mean(), Vec3::ZERO);
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn ray_counts_are_exact() {
    use strahl::render::RayTotals;
    let ctx = common::context();
    let n = 32 * 24 * 3u64; // pixels x frames
    // Closed furnace box: every path casts its camera ray and exactly B continuation rays.
    let scene = common::furnace_box(0.5);
    let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    let (_, stats) = r.render(&settings(&scene, 4, 3), |_| {}).unwrap();
    assert_eq!((stats.rays.camera, stats.rays.bounce), (n, 4 * n));
    assert!(stats.rays.shadow > 0 && stats.rays.shadow <= 4 * n);
    drop(r);
    // A floor under a point light, seen from above: camera ray, one shadow ray (never culled:
    // the light is straight above), one bounce ray that escapes. Exactly 3 rays per sample.
    let scene = lit_floor(strahl::scene::PunctualLight::Point { position: glam::Vec3::new(0.0, 2.0, 0.0), intensity: glam::Vec3::ONE }, 0.5);
    let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    // The über-pipeline casts every ray the estimator defines; the specialised default may skip
    // a final bounce ray that cannot reach an emitter (tests/effects.rs covers that).
    r.set_effect_mode(strahl::scene::effects::EffectMode::All);
    for bounces in [1, 3] {
        let (_, stats) = r.render(&settings(&scene, bounces, 3), |_| {}).unwrap();
        assert_eq!(stats.rays, RayTotals { camera: n, bounce: n, shadow: n }, "bounces {bounces}");
    }
    // Zero bounces: camera rays only.
    let (_, stats) = r.render(&settings(&scene, 0, 3), |_| {}).unwrap();
    assert_eq!(stats.rays, RayTotals { camera: n, bounce: 0, shadow: 0 });
    drop(r);
    common::assert_validation_clean(&ctx);
}
