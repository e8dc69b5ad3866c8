//! The wavefront execution model (src/render/wavefront.rs; Laine, Karras & Aila 2013) against
//! the megakernel:
//!
//! - same seed: each pixel's random stream is consumed in the megakernel's order, so every
//!   pixel's sample is the same path: the exact ray counts agree (camera, bounce, shadow; with
//!   and without Russian roulette), and the images agree to 1e-5 relative per channel (the
//!   passes compute with the same shared shading code, so only a compiler's different rounding
//!   of a kernel could separate them; on lavapipe they are bit-identical, which is printed);
//! - independent seeds: per 4×3-block means of independent renders agree under Welch's test
//!   (|z| < 6), as tests/effects.rs tests its two kernels;
//! - every assignment strategy and sort scope, reordering the ray queue between bounces, renders
//!   the image `tiles` renders in the wavefront, bit for bit, with the same rays;
//! - a wavefront whose path state can't fit one storage buffer is refused with a clear error;
//! - the validation layer reports no error.

mod common;

use glam::Vec3;
use strahl::bih::BihParams;
use strahl::render::sort::SortScope;
use strahl::render::{Accel, Assign, ExecutionModel, Image, NodeMemory, RenderSettings, Renderer, SceneData};
use strahl::scene::{Camera, Scene};

fn seed_scene(name: &str) -> Scene {
    Scene::load(format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR")).as_ref()).unwrap()
}

fn settings(camera: Camera, width: u32, height: u32, frames: u32, seed: u32) -> RenderSettings {
    RenderSettings { width, height, frames, bounces: 5, seed, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) }
}

fn bits(img: &Image) -> Vec<u32> {
    img.pixels.iter().flat_map(|p| p.to_array().map(f32::to_bits)).collect()
}

/// Largest |a - b| / max(1, |a|) over every pixel and channel.
fn max_relative_difference(a: &Image, b: &Image) -> f32 {
    a.pixels.iter().zip(&b.pixels).map(|(a, b)| ((*a - *b).abs() / a.abs().max(Vec3::ONE)).max_element()).fold(0.0, f32::max)
}

#[test]
fn same_seed_traces_the_same_paths_in_both_kernels() {
    let ctx = common::context();
    // spheres1: glass and a mirror; spheres5: the largest seed scene; cube: flat boxes.
    for (name, roulette) in [("spheres1", None), ("spheres5", None), ("spheres5", Some(2)), ("cube", None), ("cube", Some(1))] {
        let scene = seed_scene(name);
        let s = settings(scene.camera(None).unwrap(), 24, 18, 2, 11);
        let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
        r.set_russian_roulette(roulette);
        r.set_execution(ExecutionModel::Mega);
        let (mega, mega_stats) = r.render(&s, |_| {}).unwrap();
        r.set_execution(ExecutionModel::Wavefront);
        let (wave, wave_stats) = r.render(&s, |_| {}).unwrap();
        assert_eq!(wave_stats.rays, mega_stats.rays, "{name} (roulette {roulette:?}): the wavefront cast other rays");
        assert_eq!(wave_stats.rays.camera, (s.width * s.height * s.frames) as u64, "{name}: one camera ray per pixel and frame");
        assert!(wave_stats.rays.shadow > 0 && wave_stats.rays.bounce > 0, "{name}: {:?}", wave_stats.rays);
        assert_eq!(wave_stats.non_finite_samples, mega_stats.non_finite_samples, "{name}");
        let diff = max_relative_difference(&mega, &wave);
        eprintln!("{name} (roulette {roulette:?}): rays {:?}, bit-identical {}, max relative difference {diff:e}", wave_stats.rays, bits(&mega) == bits(&wave));
        assert!(diff <= 1e-5, "{name} (roulette {roulette:?}): same-seed images differ by {diff} relative");
        // The default stays the megakernel, and a wavefront render can be repeated exactly.
        let (again, _) = r.render(&s, |_| {}).unwrap();
        assert_eq!(bits(&again), bits(&wave), "{name}: the wavefront repeats bit for bit");
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn wavefront_and_megakernel_agree_statistically() {
    // Per 4×3 block and channel, the mean of RUNS megakernel renders (seeds 100..) and RUNS
    // wavefront renders (seeds 200..) agree to |z| < 6 under Welch's test, and so do the
    // whole-image means: independent samples of the same integral.
    const RUNS: u32 = 8;
    let ctx = common::context();
    for name in ["spheres1", "spheres5", "cube"] {
        let scene = seed_scene(name);
        let camera = scene.camera(None).unwrap();
        let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
        let mut runs = [Vec::new(), Vec::new()];
        for (i, (model, base)) in [(ExecutionModel::Mega, 100), (ExecutionModel::Wavefront, 200)].into_iter().enumerate() {
            r.set_execution(model);
            for run in 0..RUNS {
                let (img, stats) = r.render(&settings(camera, 16, 12, 4, base + run), |_| {}).unwrap();
                assert_eq!(stats.non_finite_samples, 0, "{name} {model:?}");
                runs[i].push(common::block_means(&img));
            }
        }
        let (mm, mv) = common::mean_and_var(&runs[0]);
        let (wm, wv) = common::mean_and_var(&runs[1]);
        let n = RUNS as f32;
        let mut worst = 0.0f32;
        for b in 0..mm.len() {
            for c in 0..3 {
                let se = ((mv[b][c] + wv[b][c]) / n).sqrt().max(1e-6);
                let z = (wm[b][c] - mm[b][c]) / se;
                worst = worst.max(z.abs());
                assert!(z.abs() < 6.0, "{name}: block {b} channel {c}: wavefront {} vs megakernel {} (z = {z})", wm[b][c], mm[b][c]);
            }
        }
        let whole = |runs: &[Vec<Vec3>]| runs.iter().map(|r| vec![r.iter().sum::<Vec3>() / r.len() as f32]).collect::<Vec<_>>();
        let (m, mv1) = common::mean_and_var(&whole(&runs[0]));
        let (w, wv1) = common::mean_and_var(&whole(&runs[1]));
        let z = (w[0] - m[0]) / ((mv1[0] + wv1[0]) / n).max(Vec3::splat(1e-12)).powf(0.5);
        eprintln!("{name}: megakernel {} wavefront {}, worst block |z| {worst:.2}, image z {z}", m[0], w[0]);
        assert!(z.abs().max_element() < 6.0, "{name}: image means {} vs {} (z = {z})", w[0], m[0]);
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn every_strategy_in_the_wavefront_renders_the_image_tiles_renders() {
    let ctx = common::context();
    for name in ["cube", "spheres3"] {
        let scene = seed_scene(name);
        let s = settings(scene.camera(None).unwrap(), 20, 14, 3, 9);
        let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
        r.set_execution(ExecutionModel::Wavefront);
        let (reference, ref_stats) = r.render(&s, |_| {}).unwrap();
        for assign in Assign::ALL {
            for scope in SortScope::ALL {
                r.set_assignment(assign, scope);
                let (img, stats) = r.render(&s, |_| {}).unwrap();
                assert_eq!(bits(&img), bits(&reference), "{name}: wavefront {assign:?} {scope:?} changed the image");
                assert_eq!(stats.rays, ref_stats.rays, "{name}: wavefront {assign:?} {scope:?} changed the rays cast");
                if assign != Assign::Tiles {
                    // The last sort ordered the survivors of the second-to-last bounce (and the
                    // stale slots behind them): every entry is a path index.
                    let (_, queue) = r.assignment_state().unwrap();
                    let n = (s.width * s.height) as usize;
                    assert!(queue[..n].iter().all(|&p| (p as usize) < n), "{name}: {assign:?}: queue entries are pixels");
                }
                if assign == Assign::Tiles {
                    break; // no sort: the scope changes nothing
                }
            }
        }
        // And the megakernel casts the same rays (each pixel's path is the same).
        r.set_assignment(Assign::Tiles, SortScope::Global);
        r.set_execution(ExecutionModel::Mega);
        let (_, mega) = r.render(&s, |_| {}).unwrap();
        assert_eq!(mega.rays, ref_stats.rays, "{name}: megakernel rays");
        drop(r);
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn wavefront_path_state_beyond_the_storage_range_is_refused() {
    let ctx = common::context();
    let scene = seed_scene("cube");
    let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    r.set_execution(ExecutionModel::Wavefront);
    // 32 bytes of ray per path: just over the range, while the 16-byte accumulation still fits.
    let range = ctx.info.max_storage_range as u64;
    let width = 1024u32;
    let height = ((range / 32 + 1).div_ceil(width as u64)) as u32;
    let s = settings(scene.camera(None).unwrap(), width, height, 1, 0);
    match r.render(&s, |_| {}) {
        Err(strahl::Error::TooBig(why)) => assert!(why.contains("maxStorageBufferRange") && why.contains("wavefront"), "{why}"),
        other => panic!("expected Error::TooBig, got {:?}", other.map(|(_, s)| s.rays)),
    }
    drop(r);
    common::assert_validation_clean(&ctx);
}

#[test]
fn divergence_counters_count_the_same_traversal_work_in_both_kernels() {
    // The same paths make the same queries, so per bounce the rays, BIH nodes entered and
    // triangles tested are equal; only how the lanes of a subgroup share the work (SIMD
    // utilisation) differs, which is what the wavefront is for.
    let ctx = common::context();
    let scene = seed_scene("spheres5");
    let s = settings(scene.camera(None).unwrap(), 24, 16, 2, 5);
    let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    r.set_divergence_counters(true).unwrap();
    let mut counted = Vec::new();
    for model in ExecutionModel::ALL {
        r.set_execution(model);
        let (_, stats) = r.render(&s, |_| {}).unwrap();
        counted.push((stats.rays, stats.divergence.unwrap()));
    }
    let ((mega_rays, mega), (wave_rays, wave)) = (counted[0], counted[1]);
    assert_eq!(mega_rays, wave_rays);
    assert_eq!(wave.slots[0].rays, wave_rays.camera, "camera rays are the bounce-0 queries");
    assert_eq!(wave.slots[1..strahl::render::Divergence::SHADOW].iter().map(|s| s.rays).sum::<u64>(), wave_rays.bounce);
    assert_eq!(wave.slots[strahl::render::Divergence::SHADOW].rays, wave_rays.shadow);
    for (k, (m, w)) in mega.slots.iter().zip(&wave.slots).enumerate() {
        assert_eq!((m.rays, m.nodes, m.triangles), (w.rays, w.nodes, w.triangles), "slot {k}: the same queries do the same traversal work");
        if w.rays > 0 {
            let (um, uw) = (mega.simd_utilisation(m).unwrap(), wave.simd_utilisation(w).unwrap());
            assert!(uw > 0.0 && uw <= 1.0, "slot {k}: utilisation {uw}");
            // The wavefront's clock builds (where the device has the clock) book ticks too.
            assert_eq!(w.cycles > 0, ctx.info.shader_subgroup_clock, "slot {k}: {w:?}");
            eprintln!("slot {k}: {} rays, SIMD utilisation megakernel {:.1}% wavefront {:.1}%", w.rays, 100.0 * um, 100.0 * uw);
        }
    }
    drop(r);
    common::assert_validation_clean(&ctx);
}

#[test]
fn the_command_line_renders_with_either_kernel() {
    // `strahl render --kernel`: both kernels write the same image (the same paths; compared to
    // the tolerance above through the EXR's linear floats, bit-identical on lavapipe), and
    // `strahl bench --kernel` without --strategies is refused by the argument parser.
    let _gpu = common::gpu_lock();
    let dir = std::env::temp_dir().join(format!("strahl-wavefront-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = format!("{}/scenes/spheres1.toml", env!("CARGO_MANIFEST_DIR"));
    let mut images = Vec::new();
    for kernel in ["mega", "wavefront"] {
        let out = dir.join(format!("{kernel}.exr"));
        let run = std::process::Command::new(env!("CARGO_BIN_EXE_strahl"))
            .args(["render", &scene, "-o", out.to_str().unwrap(), "--width", "20", "--height", "15", "--frames", "2", "--kernel", kernel])
            .env("STRAHL_CACHE_DIR", "")
            .output()
            .expect("run strahl");
        assert!(run.status.success(), "--kernel {kernel}: {}", String::from_utf8_lossy(&run.stderr));
        images.push(image::open(&out).unwrap().into_rgb32f());
    }
    let worst = images[0].pixels().zip(images[1].pixels()).flat_map(|(a, b)| (0..3).map(move |c| (a[c] - b[c]).abs() / a[c].abs().max(1.0))).fold(0.0f32, f32::max);
    assert!(worst <= 1e-5, "the kernels' images differ by {worst} relative");
    let refused = std::process::Command::new(env!("CARGO_BIN_EXE_strahl")).args(["bench", "--kernel", "wavefront"]).output().expect("run strahl");
    assert!(!refused.status.success(), "--kernel needs --strategies");
    std::fs::remove_dir_all(&dir).unwrap();
}
