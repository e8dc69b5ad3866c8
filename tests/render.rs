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

/// Mean over all pixels and channels, and its standard error from the spread of the pixels: in the
/// closed furnace box every pixel has the same expectation, so the pixels are independent
/// estimates of one number.
fn furnace_mean_and_se(img: &strahl::render::Image) -> (f64, f64) {
    let values: Vec<f64> = img.pixels.iter().map(|p| (p.x + p.y + p.z) as f64 / 3.0).collect();
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// Russian roulette (glsl/path.glsl) keeps the closed box's 1 + 0.5 + … + 0.5^B within the same
/// 0.25% bound as the plain estimator, and within 6 standard errors, and it casts fewer bounce
/// rays, as many as its survival probabilities predict. In the box the throughput entering the
/// roulette after `start` bounce rays is exactly 0.5^(start+1), so q is 0.5^(start+1) at the first
/// roulette and 0.5 at each later one: a path casts start + X bounce rays, with
/// P(X ≥ j) = 0.5^(start+j) (0.5^(start+1) for j = 1, halving after).
#[test]
fn russian_roulette_keeps_the_furnace_sum_and_casts_fewer_rays() {
    let ctx = common::context();
    let scene = common::furnace_box(0.5);
    let mut renderer = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    for (bounces, start) in [(2u32, 1u32), (5, 2)] {
        // 64×48 × 160 samples: the roulette's extra variance (σ ≈ 0.65 per sample for B = 5,
        // start 2) leaves the 0.25% bound more than 5 standard errors wide.
        let s = RenderSettings { width: 64, height: 48, frames: 160, ..settings(&scene, bounces, 1) };
        let paths = (s.width * s.height * s.frames) as f64;
        renderer.set_russian_roulette(None);
        let (_, off) = renderer.render(&s, |_| {}).unwrap();
        renderer.set_russian_roulette(Some(start));
        let (img, on) = renderer.render(&s, |_| {}).unwrap();
        let expected: f64 = (0..=bounces).map(|k| 0.5f64.powi(k as i32)).sum();
        let (mean, se) = furnace_mean_and_se(&img);
        let z = (mean - expected) / se;
        // Bounce rays per path: start + X; E[X] = Σ_j P(X ≥ j), E[X²] = Σ_j (2j − 1) P(X ≥ j).
        let survive: Vec<f64> = (1..=bounces - start).map(|j| 0.5f64.powi((start + j) as i32)).collect();
        let ex: f64 = survive.iter().sum();
        let ex2: f64 = survive.iter().enumerate().map(|(j, p)| (2 * j + 1) as f64 * p).sum();
        let expected_rays = paths * (start as f64 + ex);
        let rays_sigma = (paths * (ex2 - ex * ex)).sqrt();
        eprintln!(
            "B {bounces}, roulette after {start}: mean {mean:.5} expected {expected:.5} (z {z:.2}, se {se:.2e}); bounce rays {} (expected {expected_rays:.0} ± {rays_sigma:.0}), without roulette {}; shadow rays {} vs {}",
            on.rays.bounce, off.rays.bounce, on.rays.shadow, off.rays.shadow
        );
        assert_eq!(on.non_finite_samples, 0);
        assert!((mean - expected).abs() < 0.0025 * expected, "B {bounces}, roulette after {start}: mean {mean}, expected {expected}");
        assert!(z.abs() < 6.0, "B {bounces}, roulette after {start}: mean {mean}, expected {expected}, z = {z}");
        assert_eq!(on.rays.camera, off.rays.camera);
        // Without roulette every path casts B bounce rays, but for a handful that end early (4 of
        // 983040 here at B = 2: a bounce origin offset next to the box's edges can leave the box),
        // so the plain count is bounded, not exact, at this sample count.
        let full = bounces as u64 * paths as u64;
        assert!(off.rays.bounce <= full && off.rays.bounce as f64 > 0.9999 * full as f64, "without roulette: {} bounce rays of {full}", off.rays.bounce);
        assert!(on.rays.bounce < off.rays.bounce, "roulette must cut bounce rays: {:?} vs {:?}", on.rays, off.rays);
        // Shadow rays leave vertices before the last bounce; a path cut by roulette skips the
        // ones after the cut, unless the roulette decides only the last bounce ray (B = start + 1).
        assert!(on.rays.shadow <= off.rays.shadow && (bounces == start + 1 || on.rays.shadow < off.rays.shadow), "shadow rays: {:?} vs {:?}", on.rays, off.rays);
        let rz = (on.rays.bounce as f64 - expected_rays) / rays_sigma;
        assert!(rz.abs() < 6.0, "bounce rays {} vs expected {expected_rays:.0} (z = {rz:.2}): q is not the clamped throughput", on.rays.bounce);
    }
    drop(renderer);
    common::assert_validation_clean(&ctx);
}

/// Roulette is unbiased: renders of a seed scene with glass, mirrors and diffuse surfaces, with
/// roulette from the first bounce ray and without, agree block by block (Welch's z-test over 12
/// independent renders each, |z| < 6, as tests/reference.rs compares GPU and CPU).
#[test]
fn russian_roulette_agrees_with_full_paths() {
    let ctx = common::context();
    let scene = strahl::scene::Scene::load(format!("{}/scenes/spheres1.toml", env!("CARGO_MANIFEST_DIR")).as_ref()).unwrap();
    let camera = scene.camera(None).unwrap();
    let mut renderer = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    let runs = 12u32;
    let mut blocks = [Vec::new(), Vec::new()];
    let mut rays = [0u64; 2];
    for (i, roulette) in [None, Some(0u32)].into_iter().enumerate() {
        renderer.set_russian_roulette(roulette);
        for run in 0..runs {
            let s = RenderSettings { width: 32, height: 24, frames: 4, bounces: 5, seed: run + 100 * i as u32, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
            let (img, stats) = renderer.render(&s, |_| {}).unwrap();
            assert_eq!(stats.non_finite_samples, 0);
            rays[i] += stats.rays.bounce;
            blocks[i].push(common::block_means(&img));
        }
    }
    let (om, ov) = common::mean_and_var(&blocks[0]);
    let (rm, rv) = common::mean_and_var(&blocks[1]);
    let n = runs as f32;
    let mut worst = 0.0f32;
    for b in 0..om.len() {
        for c in 0..3 {
            let se = ((ov[b][c] + rv[b][c]) / n).sqrt().max(1e-6);
            let z = (rm[b][c] - om[b][c]) / se;
            worst = worst.max(z.abs());
            assert!(z.abs() < 6.0, "block {b} channel {c}: roulette {} vs none {} (z = {z})", rm[b][c], om[b][c]);
        }
    }
    let whole = |runs: &[Vec<glam::Vec3>]| runs.iter().map(|r| vec![r.iter().sum::<glam::Vec3>() / r.len() as f32]).collect::<Vec<_>>();
    let (o, ov1) = common::mean_and_var(&whole(&blocks[0]));
    let (r, rv1) = common::mean_and_var(&whole(&blocks[1]));
    let z = (r[0] - o[0]) / ((ov1[0] + rv1[0]) / n).max(glam::Vec3::splat(1e-12)).powf(0.5);
    eprintln!("spheres1: without roulette {} ({} bounce rays), with {} ({} bounce rays); worst block |z| {worst:.2}, image z {z}", o[0], rays[0], r[0], rays[1]);
    assert!(z.abs().max_element() < 6.0, "image means {} vs {} (z = {z})", r[0], o[0]);
    assert!(rays[1] < rays[0]);
    drop(renderer);
    common::assert_validation_clean(&ctx);
}

/// The CPU reference's roulette is the GPU's: with the same random streams the two renders agree
/// pixel by pixel (hard case 23's criterion: at most 1% of pixels off by more than 0.016).
#[test]
fn russian_roulette_matches_the_cpu_reference() {
    use strahl::reference::PathTracer;
    let ctx = common::context();
    let scene = strahl::scene::Scene::load(format!("{}/scenes/spheres1.toml", env!("CARGO_MANIFEST_DIR")).as_ref()).unwrap();
    let camera = scene.camera(None).unwrap();
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    let mut renderer = Renderer::new(&ctx, data.clone()).unwrap();
    renderer.set_russian_roulette(Some(1));
    let s = RenderSettings { width: 32, height: 24, frames: 4, bounces: 5, seed: 5, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
    let (gpu, _) = renderer.render(&s, |_| {}).unwrap();
    let tracer = PathTracer { data: &data, params: data.frame_params(&camera, s.width, s.height, s.bounces, s.seed), accel: Accel::Bih };
    let (cpu, bad) = tracer.render_with_roulette(s.frames, &renderer.robustness(), Some(1));
    let (plain, _) = tracer.render_with_roulette(s.frames, &renderer.robustness(), None);
    assert_eq!(bad, 0);
    let tone = |v: f32| v.clamp(0.0, 1.0);
    let off = |a: &strahl::render::Image, b: &strahl::render::Image| {
        a.pixels.iter().zip(&b.pixels).filter(|(x, y)| (0..3).any(|i| (tone(x[i]) - tone(y[i])).abs() > 0.016)).count() as f64 / a.pixels.len() as f64
    };
    let (same, differs) = (off(&gpu, &cpu), off(&plain, &cpu));
    eprintln!("pixels off by > 0.016: GPU vs CPU with roulette {same:.4}; CPU with vs without roulette {differs:.4}");
    assert!(same <= 0.01, "GPU and CPU roulette renders differ in {:.2}% of pixels", same * 100.0);
    // The check has teeth: roulette changes the random streams, so the render without it differs.
    assert!(differs > 0.05, "roulette changed only {:.2}% of pixels", differs * 100.0);
    drop(renderer);
    common::assert_validation_clean(&ctx);
}

#[test]
fn loops_the_driver_ends_by_force_are_an_error_not_a_wrong_image() {
    let ctx = common::context();
    let Some(limit) = ctx.info.loop_iteration_limit else {
        eprintln!("{} ends no loops by force: nothing to check", ctx.info.name);
        return;
    };
    // A BIH leaf no plane can split, of more triangles than the limit: the host has no estimate
    // for a face BIH (its work depends on the rays), so only the probe can see the cut loops.
    let n = limit as u32 + 1000;
    let (scene, inside, behind) = common::box_with_stack_behind(n);
    let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    let seen = RenderSettings { width: 16, height: 12, frames: 1, bounces: 5, seed: 7, accel: Accel::Bih, nodes: NodeMemory::Storage, camera: behind, tile: (8, 8) };
    match r.render(&seen, |_| {}) {
        Err(strahl::Error::TooBig(why)) => {
            assert!(why.contains("loop limiter") && why.contains("--accel bih") && why.contains(&format!("{} triangles", n + 12)), "{why}")
        }
        other => panic!("expected the loop limiter's error, got {:?}", other.map(|(_, s)| s.rays)),
    }
    // The same scene seen from inside the box: the BIH culls the stack behind every wall hit,
    // no invocation is cut, and every path of the closed box casts all its bounce rays.
    let (_, stats) = r.render(&RenderSettings { camera: inside, ..seen }, |_| {}).expect("the render from inside is not cut");
    assert_eq!((stats.rays.camera, stats.rays.bounce), (16 * 12, 5 * 16 * 12));
    drop(r);
    common::assert_validation_clean(&ctx);
}

/// The SAH builds another tree over the same triangles, so every ray finds the same closest hit
/// and, with each pixel's own random stream, the image is the same but where a ray hits two
/// triangles at one distance (a shared edge) and the other tree's order picks the other one.
/// Checked on a mesh scene and on the seed scene with the most glass and mirrors (both come out
/// bit-identical on lavapipe; the bound leaves room for ties). tests/bih.rs checks that the SAH
/// tree does less work.
#[test]
fn sah_trees_render_the_image_of_global_trees() {
    use strahl::bih::Split;
    let ctx = common::context();
    for name in ["monkey", "spheres5"] {
        let scene = strahl::scene::Scene::load(format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR")).as_ref()).unwrap();
        let camera = scene.camera(None).unwrap();
        let s = RenderSettings { width: 32, height: 24, frames: 2, bounces: 5, seed: 3, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
        let mut images = Vec::new();
        for split in Split::ALL {
            let mut renderer = Renderer::new(&ctx, SceneData::build(&scene, &BihParams { split, ..BihParams::default() }).unwrap()).unwrap();
            let (img, stats) = renderer.render(&s, |_| {}).unwrap();
            assert_eq!(stats.non_finite_samples, 0);
            images.push((img, stats.rays));
        }
        let (global, sah) = (&images[0], &images[1]);
        let pixels = global.0.pixels.len();
        let same = global.0.pixels.iter().zip(&sah.0.pixels).filter(|(a, b)| a == b).count();
        let (mg, ms) = (global.0.mean(), sah.0.mean());
        eprintln!("{name}: {same} of {pixels} pixels identical; means {mg} (global) {ms} (sah); rays {:?} {:?}", global.1, sah.1);
        assert!(same as f64 >= 0.98 * pixels as f64, "{name}: only {same} of {pixels} pixels identical");
        assert!((mg - ms).abs().max_element() <= 0.01 * mg.max_element(), "{name}: means {mg} and {ms}");
    }
    common::assert_validation_clean(&ctx);
}

/// A mirroring transform keeps a surface's front side (glTF 2.0, 3.7.4: a negative
/// determinant makes clockwise faces front faces): spheres5's glass sphere, seen close up and
/// mirrored in x about its own centre (a UV sphere of an even segment count maps onto itself, the
/// winding reversed), renders as the unmirrored one, two levels or flattened. Were the front side
/// lost, rays entering the glass would refract as if leaving it.
#[test]
fn a_mirrored_glass_sphere_renders_as_the_unmirrored_one() {
    use glam::{Mat4, Vec3};
    use strahl::bih::Instances;
    use strahl::scene::{Camera, MaterialKind, Scene};
    let ctx = common::context();
    let path = format!("{}/scenes/spheres5.toml", env!("CARGO_MANIFEST_DIR"));
    let mut scene = Scene::load(path.as_ref()).unwrap();
    let glass = scene.materials.iter().position(|m| m.kind == MaterialKind::Dielectric).unwrap() as u32;
    let k = scene.instances.iter().position(|i| scene.meshes[i.mesh as usize].triangle_materials.first() == Some(&glass)).unwrap();
    let centre = scene.meshes[scene.instances[k].mesh as usize].bounds().transformed(&scene.instances[k].object_to_world).center();
    scene.cameras = vec![Camera::look_at(centre + Vec3::new(0.0, 0.15, 1.1), centre, Vec3::Y, 0.9)];
    let render = |scene: &Scene, instances: Instances| {
        let data = SceneData::build(scene, &BihParams { instances, ..BihParams::default() }).unwrap();
        let mut renderer = Renderer::new(&ctx, data).unwrap();
        renderer.render(&RenderSettings { width: 48, height: 36, ..settings(scene, 5, 64) }, |_| {}).unwrap().0
    };
    let plain = render(&scene, Instances::Keep);
    let mut mirrored = scene.clone();
    let m = &mut mirrored.instances[k].object_to_world;
    *m = Mat4::from_translation(centre) * Mat4::from_scale(Vec3::new(-1.0, 1.0, 1.0)) * Mat4::from_translation(-centre) * *m;
    assert!(m.determinant() < 0.0);
    let (a, b) = (common::block_means(&plain), common::block_means(&render(&mirrored, Instances::Keep)));
    let c = common::block_means(&render(&mirrored, Instances::Flatten));
    for (i, ((a, b), c)) in a.iter().zip(&b).zip(&c).enumerate() {
        for (name, x) in [("two levels", b), ("flattened", c)] {
            let rel = (*x - *a).abs().max_element() / a.max_element().max(1e-3);
            assert!(rel < 0.05, "block {i}: mirrored ({name}) {x} against {a} (relative {rel})");
        }
    }
    common::assert_validation_clean(&ctx);
}
