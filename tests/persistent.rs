//! The persistent trace kernel (`TraceSchedule::Persistent`, glsl/trace_persistent.comp) against
//! the grid kernel (glsl/trace.comp): the same hit and the same work (node visits plus triangle
//! tests) for every ray, bit for bit, because each ray's traversal is the same — only which
//! invocation runs it, and when, differs. On lavapipe each lane takes exactly two rays
//! (`Renderer::trace_kernel` halves the dispatch under a loop limiter), so every lane's second
//! ray starts from a refilled state: a state the refill forgets to reset shows here.

mod common;

use strahl::bench::{generated, trace};
use strahl::bih::{BihParams, NodeLayout};
use strahl::layout::{limits, GpuRay};
use strahl::render::{Accel, NodeMemory, Renderer, SceneData, TraceSchedule, AUTO_PERSISTENT_BALANCE, AUTO_PERSISTENT_WORK};
use strahl::scene::Scene;

/// Camera rays plus rays the kernel must reject or clip (non-finite origin and direction, a
/// zero direction, tmin past tmax, a short window): 1005 rays, not a whole number of workgroups.
fn camera_batch(data: &SceneData, scene: &Scene) -> Vec<GpuRay> {
    let camera = scene.camera(None).unwrap();
    let mut rays = trace::camera_rays(data, &camera, 40, 25);
    let p: [f32; 3] = camera.position.into();
    let ahead: [f32; 3] = camera.forward.into();
    rays.extend([
        GpuRay { origin: [f32::NAN, p[1], p[2]], tmin: 0.0, direction: ahead, tmax: f32::INFINITY },
        GpuRay { origin: p, tmin: 0.0, direction: [f32::INFINITY, 0.0, 1.0], tmax: f32::INFINITY },
        GpuRay { origin: p, tmin: 0.0, direction: [0.0, 0.0, 0.0], tmax: f32::INFINITY },
        GpuRay { origin: p, tmin: 5.0, direction: ahead, tmax: 1.0 },
        GpuRay { origin: p, tmin: 0.5, direction: ahead, tmax: 2.0 },
    ]);
    rays
}

/// The grid kernel's hits and the persistent kernel's, refilling at once and only when a whole
/// subgroup is idle, on camera rays, a diffuse bounce from every camera hit and AO rays.
fn assert_schedules_agree(name: &str, renderer: &mut Renderer, scene: &Scene, accel: Accel, nodes: NodeMemory) {
    let data = renderer.data().clone();
    let camera = camera_batch(&data, scene);
    renderer.set_trace_schedule(TraceSchedule::Grid);
    let camera_hits = renderer.trace(&camera, accel, nodes, false).unwrap();
    let hit = camera_hits.iter().filter(|h| h.instance != limits::NONE).count();
    assert!(hit > camera.len() / 2, "{name}: {hit} of {} camera rays hit", camera.len());
    let diffuse = trace::secondary_rays(&data, &camera, &camera_hits, f32::INFINITY);
    let ao = trace::secondary_rays(&data, &camera, &camera_hits, 0.1 * data.bounds.extent().length());
    let subgroup = renderer.subgroup_size();
    for (batch, rays, any) in [("camera", &camera, false), ("diffuse", &diffuse, false), ("ao", &ao, true), ("camera any-hit", &camera, true)] {
        renderer.set_trace_schedule(TraceSchedule::Grid);
        let grid = renderer.trace(rays, accel, nodes, any).unwrap();
        for refill in [1, subgroup] {
            renderer.set_trace_schedule(TraceSchedule::Persistent { refill });
            assert!(renderer.trace_runs_persistent(accel, nodes), "{name}: {accel:?} {nodes:?} runs the persistent kernel");
            let persistent = renderer.trace(rays, accel, nodes, any).unwrap();
            let differ = grid.iter().zip(&persistent).filter(|(g, p)| g != p).count();
            assert_eq!(differ, 0, "{name} {batch}, refill {refill}: {differ} of {} rays differ in hit or work", rays.len());
            assert_eq!(persistent.len(), grid.len());
        }
    }
}

#[test]
fn persistent_lanes_give_every_ray_the_grid_kernels_hit_and_work() {
    let ctx = common::context();
    let scene_dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes"));
    let room = generated::room_with_cloud(scene_dir, 3000, 1).unwrap();
    let monkey = Scene::load(common::scene_file("monkey").as_ref()).unwrap();
    let spheres = Scene::load(common::scene_file("spheres2").as_ref()).unwrap();
    // Object leaves of one instance: the object level has inner nodes, pushes and pops of its
    // own under the face level's entries, and leaves whose one instance the ray may miss.
    let one_per_leaf = BihParams { object_leaf_size: 1, ..BihParams::default() };
    for (name, scene, params) in [("room+3000", &room, BihParams::default()), ("monkey", &monkey, one_per_leaf), ("spheres2", &spheres, one_per_leaf), ("spheres2 padded", &spheres, BihParams { node_layout: NodeLayout::Padded, ..BihParams::default() })] {
        let data = SceneData::build(scene, &params).unwrap();
        let fits_uniform = data.nodes.len() <= limits::UNIFORM_NODES as usize;
        let mut renderer = Renderer::new(&ctx, data).unwrap();
        assert_schedules_agree(name, &mut renderer, scene, Accel::Bih, NodeMemory::Storage);
        if fits_uniform {
            assert_schedules_agree(name, &mut renderer, scene, Accel::Bih, NodeMemory::Uniform);
        }
    }
    common::assert_validation_clean(&ctx);
}

/// What the persistent kernel doesn't run — other hierarchies, wide records in the storage
/// buffer, the divergence counters — traces with the grid kernel under the persistent schedule,
/// with the grid's hits; wide records in the uniform buffer are binary there, so they run it.
#[test]
fn the_persistent_schedule_falls_back_to_the_grid_where_its_kernel_does_not_apply() {
    let ctx = common::context();
    let scene = Scene::load(common::scene_file("base").as_ref()).unwrap();
    let wide = BihParams { node_layout: NodeLayout::Wide, ..BihParams::default() };
    let data = SceneData::build(&scene, &wide).unwrap();
    assert!(data.nodes.len() <= limits::UNIFORM_NODES as usize, "base's nodes fit the uniform buffer");
    let rays = camera_batch(&data, &scene);
    let mut renderer = Renderer::new(&ctx, data).unwrap();
    let persistent = TraceSchedule::Persistent { refill: 1 };
    for accel in [Accel::Faces, Accel::Objects, Accel::Linear] {
        renderer.set_trace_schedule(TraceSchedule::Grid);
        let grid = renderer.trace(&rays, accel, NodeMemory::Storage, false).unwrap();
        renderer.set_trace_schedule(persistent);
        assert!(!renderer.trace_runs_persistent(accel, NodeMemory::Storage), "{accel:?} runs the grid kernel");
        assert_eq!(renderer.trace(&rays, accel, NodeMemory::Storage, false).unwrap(), grid, "{accel:?}");
    }
    assert!(!renderer.trace_runs_persistent(Accel::Bih, NodeMemory::Storage), "wide records in the storage buffer run the grid kernel");
    assert!(renderer.trace_runs_persistent(Accel::Bih, NodeMemory::Uniform), "the uniform buffer's binary nodes run the persistent kernel");
    assert_schedules_agree("base wide", &mut renderer, &scene, Accel::Bih, NodeMemory::Uniform);
    renderer.set_divergence_counters(true).unwrap();
    assert!(!renderer.trace_runs_persistent(Accel::Bih, NodeMemory::Uniform), "the divergence counters run the grid kernel");
    renderer.set_trace_schedule(TraceSchedule::Grid);
    assert!(!renderer.trace_runs_persistent(Accel::Bih, NodeMemory::Uniform), "the grid schedule runs the grid kernel");
    drop(renderer);
    common::assert_validation_clean(&ctx);
}

/// `trace_timed` zeroes the ray queue before each dispatch of the clock lead and the timed one
/// (a queue left full would leave every later dispatch's rays untraced: stale hits in a
/// zeroed buffer would not match), validation-clean.
#[test]
fn timed_persistent_traces_refill_the_queue_before_every_dispatch() {
    let mut ctx = common::context();
    let scene = Scene::load(common::scene_file("cube").as_ref()).unwrap();
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    let rays = camera_batch(&data, &scene);
    let grid = Renderer::new(&ctx, data.clone()).unwrap().trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
    ctx.info.clock_lead_seconds = 0.002;
    let mut renderer = Renderer::new(&ctx, data).unwrap();
    renderer.set_trace_schedule(TraceSchedule::Persistent { refill: 4 });
    let (hits, times) = renderer.trace_timed(&rays, Accel::Bih, NodeMemory::Storage, false, 3).unwrap();
    assert_eq!(hits, grid);
    assert_eq!(times.len(), 3);
    assert!(times.iter().all(|t| t.is_finite() && *t > 0.0), "{times:?}");
    drop(renderer);
    common::assert_validation_clean(&ctx);
}

/// `strahl bench --trace --trace-schedule persistent --trace-refill N`: every strahl row says the
/// schedule that ran (the persistent lanes for the BIH, the grid for --accel linear), with the
/// grid's exact work per ray; the report names the schedule asked for. A refill of 0 and a
/// schedule without --trace are one error line each and write nothing.
#[test]
fn bench_trace_reports_the_schedule_each_row_ran() {
    let _gpu = common::gpu_lock();
    let cube = common::scene_file("cube");
    let run = |extra: &[&str]| {
        let mut args = vec!["--quick", "--width", "32", "--height", "24", "--repeats", "1", "--scenes", cube.as_str()];
        args.extend(extra);
        common::bench_trace("schedule", &args)
    };
    let work = |json: &serde_json::Value| json["rows"].as_array().unwrap().iter().map(|r| r["work_per_ray"].as_f64().unwrap()).collect::<Vec<_>>();
    let (grid, _) = run(&["--trace-schedule", "grid"]);
    assert_eq!(grid["schedule"], "grid");
    assert!(grid["rows"].as_array().unwrap().iter().all(|r| r["schedule"] == "grid"));
    // The default: auto, which runs the grid for the cube's short rays.
    let (auto, md) = run(&[]);
    assert_eq!(auto["schedule"], "auto/8");
    assert!(md.contains("strahl's trace schedule: auto/8"), "{md}");
    assert!(auto["rows"].as_array().unwrap().iter().all(|r| r["schedule"] == "grid"), "{auto}");
    assert_eq!(work(&auto), work(&grid), "the same work per ray");
    for r in auto["rows"].as_array().unwrap() {
        // What auto's sample saw, beside the batch's exact figures.
        let s = &r["auto_sample"];
        assert!(s["rays"].as_u64().unwrap() > 0, "{r}");
        assert!(s["work_per_ray"].as_f64().unwrap() < strahl::render::AUTO_PERSISTENT_WORK, "the cube's rays are short: {r}");
        let b = s["lane_balance"].as_f64().unwrap();
        assert!(b > 0.0 && b <= 1.0, "{r}");
    }
    assert!(grid["rows"].as_array().unwrap().iter().all(|r| r["auto_sample"].is_null()), "the grid samples nothing");
    let (persistent, md) = run(&["--trace-schedule", "persistent", "--trace-refill", "4"]);
    assert_eq!(persistent["schedule"], "persistent/4");
    assert!(md.contains("strahl's trace schedule: persistent/4"), "{md}");
    let rows = persistent["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    assert!(rows.iter().all(|r| r["schedule"] == "persistent/4"), "{rows:?}");
    assert_eq!(work(&persistent), work(&grid), "the same work per ray");
    for r in rows {
        let balance = r["lane_balance"].as_f64().unwrap();
        assert!(balance > 0.0 && balance <= 1.0, "{r}");
        assert!(r["subgroup_size"].as_u64().unwrap() >= 1, "{r}");
    }
    assert!(md.contains("| lane balance |"), "{md}");
    let (linear, _) = run(&["--trace-schedule", "persistent", "--accel", "linear"]);
    assert_eq!(linear["schedule"], "persistent/8", "the default refill");
    assert!(linear["rows"].as_array().unwrap().iter().all(|r| r["schedule"] == "grid"), "--accel linear runs the grid kernel");

    for (what, args) in [
        ("a refill of 0", vec!["bench", "--trace", "--quick", "--trace-schedule", "persistent", "--trace-refill", "0", "--scenes", cube.as_str()]),
        ("a schedule without --trace", vec!["bench", "--quick", "--trace-schedule", "persistent", "--scenes", cube.as_str()]),
    ] {
        let dir = common::temp_dir("schedule-bad");
        let mut args = args.clone();
        args.extend(["--out", dir.to_str().unwrap()]);
        let out = common::strahl(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && !stderr.contains("panicked"), "{what}: {stderr}");
        assert!(stderr.contains("error"), "{what}: {stderr}");
        assert!(!dir.join("trace.json").exists() && !dir.join("bench.json").exists(), "{what}: no output");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// `TraceSchedule::Auto` (the default) runs the persistent lanes for a batch of long rays in
/// unbalanced subgroups (diffuse bounces in a room with 20k triangles: work per ray well above
/// `AUTO_PERSISTENT_WORK`, lane balance well below `AUTO_PERSISTENT_BALANCE`), and the grid for
/// long rays in balanced subgroups (that room's camera rays) and for short ones, even in
/// unbalanced subgroups (spheres4's diffuse bounces),
/// with the same hits and work as the grid either way; `last_trace_schedule` says which ran.
/// Where the persistent kernel can't run (divergence counters), it runs the grid whatever the
/// rays.
#[test]
fn auto_runs_the_persistent_lanes_for_long_unbalanced_rays_and_the_grid_elsewhere() {
    let ctx = common::context();
    let width = ctx.info.subgroup_size as usize;
    let scene_dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes"));
    let room = generated::room_with_cloud(scene_dir, 20_000, 1).unwrap();
    let spheres = Scene::load(common::scene_file("spheres4").as_ref()).unwrap();
    for (name, scene, diffuse, persistent) in [("room+20000 diffuse", &room, true, true), ("room+20000 camera", &room, false, false), ("spheres4 diffuse", &spheres, true, false)] {
        let data = SceneData::build(scene, &BihParams::default()).unwrap();
        // 80×50: adjacent camera rays close enough that their subgroups are balanced.
        let mut rays = trace::camera_rays(&data, &scene.camera(None).unwrap(), 80, 50);
        let mut renderer = Renderer::new(&ctx, data.clone()).unwrap();
        assert_eq!(renderer.trace_schedule(), TraceSchedule::Auto { refill: 8 }, "the default");
        renderer.set_trace_schedule(TraceSchedule::Grid);
        if diffuse {
            let camera_hits = renderer.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
            rays = trace::secondary_rays(&data, &rays, &camera_hits, f32::INFINITY);
        }
        let grid = renderer.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
        // The premise, from the grid's own exact counts over the whole batch: far from the
        // bounds on the side that decides.
        let work = grid.iter().map(|h| h.work as f64).sum::<f64>() / grid.len() as f64;
        let balance = trace::lane_balance(&grid, width).unwrap();
        let premise = format!("{name}: {work:.1} work per ray, lane balance {balance:.3} in subgroups of {width}");
        match (name, persistent) {
            (_, true) => assert!(work > 1.2 * AUTO_PERSISTENT_WORK && balance < 0.9 * AUTO_PERSISTENT_BALANCE, "{premise}"),
            ("spheres4 diffuse", _) => assert!(work < 0.5 * AUTO_PERSISTENT_WORK && balance < AUTO_PERSISTENT_BALANCE, "{premise}"),
            _ => assert!(work > 1.2 * AUTO_PERSISTENT_WORK && balance > 1.15 * AUTO_PERSISTENT_BALANCE, "{premise}"),
        }
        assert_eq!(renderer.last_auto_sample(), None, "{name}: the grid samples nothing");
        renderer.set_trace_schedule(TraceSchedule::Auto { refill: 8 });
        let auto = renderer.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
        let expected = if persistent { TraceSchedule::Persistent { refill: 8 } } else { TraceSchedule::Grid };
        assert_eq!(renderer.last_trace_schedule(), expected, "{premise}");
        assert!(grid == auto, "{name}: auto's hits and work are the grid's");
        // What auto saw: whole subgroups of the batch, their exact work as the kernel counts it.
        let sample = renderer.last_auto_sample().expect("auto samples");
        assert!(sample.rays % width == 0 || sample.rays == rays.len(), "{name}: whole subgroups, {sample:?}");
        assert!(sample.rays >= 8 * width && sample.rays <= 32 * width, "{name}: 32 subgroups at most, {sample:?}");
        assert!((sample.work_per_ray - work).abs() < 0.25 * work, "{premise}: {sample:?}");
        assert!((sample.lane_balance - balance).abs() < 0.1, "{premise}: {sample:?}");
        renderer.set_divergence_counters(true).unwrap();
        renderer.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
        assert_eq!(renderer.last_trace_schedule(), TraceSchedule::Grid, "{name}: with divergence counters");
        assert_eq!(renderer.last_auto_sample(), None, "{name}: nothing sampled where the persistent kernel can't run");
        renderer.set_divergence_counters(false).unwrap();
    }
    common::assert_validation_clean(&ctx);
}

/// `lane_balance`: per subgroup of consecutive rays, mean work ÷ the largest, summed alike.
#[test]
fn lane_balance_is_the_mean_over_the_longest_lane_per_subgroup() {
    let hit = |work: u32| strahl::layout::GpuHit { t: 1.0, triangle: 0, instance: 0, work };
    let hits: Vec<_> = [1, 3, 2, 2, 4].into_iter().map(hit).collect();
    // Subgroups (1, 3), (2, 2), (4): means 2, 2, 4 over largest 3, 2, 4.
    let b = trace::lane_balance(&hits, 2).unwrap();
    assert!((b - 8.0 / 9.0).abs() < 1e-12, "{b}");
    assert_eq!(trace::lane_balance(&hits, 1), Some(1.0), "one lane per subgroup is always balanced");
    assert_eq!(trace::lane_balance(&[hit(0), hit(0)], 2), None, "no work, no balance");
}

/// Full size, ignored (`cargo test --release --test persistent -- --ignored`, about 15 s): auto's
/// sample of the 1M room's camera batch (1920×1080, subgroups of 32, as on the NVIDIA GPUs)
/// against the exact figures of all its rays, traced on the CPU, which are the GPU's: work per
/// ray 199.2658 and lane balance 0.48766 in `strahl bench --trace` on the H100
/// (docs/results/h100-ray-order, room-rows). The sample sits on the persistent side of the balance
/// bound, as the exact balance does.
#[test]
#[ignore]
fn auto_samples_the_1m_rooms_camera_batch_close_to_its_exact_work_and_balance() {
    let scene_dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes"));
    let room = generated::room_with_cloud(scene_dir, 1_000_000, 1).unwrap();
    let data = SceneData::build(&room, &BihParams::default()).unwrap();
    let rays = trace::camera_rays(&data, &room.camera(None).unwrap(), 1920, 1080);
    let robustness = strahl::robust::Robustness::default();
    let work: Vec<u32> = rays.iter().map(|r| strahl::reference::trace_scene_with(&data, &strahl::geometry::Ray::from(r), Accel::Bih, false, &robustness).1).collect();
    let exact_work = work.iter().map(|&w| w as f64).sum::<f64>() / work.len() as f64;
    let exact_balance = strahl::render::renderer::lane_balance(&work, 32).unwrap();
    assert!((exact_work - 199.2658).abs() < 1e-3 && (exact_balance - 0.48766).abs() < 1e-5, "the GPU's counts: {exact_work} {exact_balance}");
    let sample = strahl::render::AutoSample::of(&data, &rays, Accel::Bih, false, &robustness, 32);
    eprintln!("exact: work {exact_work:.2}, balance {exact_balance:.4}; sample: {sample:?}");
    assert_eq!(sample.rays, 32 * 32);
    assert!((sample.work_per_ray - exact_work).abs() < 0.05 * exact_work, "{sample:?}");
    assert!((sample.lane_balance - exact_balance).abs() < 0.05, "{sample:?}");
    assert!(sample.work_per_ray >= AUTO_PERSISTENT_WORK && sample.lane_balance < AUTO_PERSISTENT_BALANCE, "persistent, as the exact figures say: {sample:?}");
}
