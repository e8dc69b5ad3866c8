//! `strahl bench` (the seed's table, and `--strategies`) on lavapipe with `--quick`: the files it
//! writes are well formed, every row's figures follow from its own measurements, and its ray
//! counts are the kernel's exact counts (those of a render with the same settings).

mod common;

use std::path::Path;

use strahl::bih::BihParams;
use strahl::render::{Accel, Assign, NodeMemory, RenderSettings, Renderer, SceneData};
use strahl::scene::Scene;

const W: u32 = 16;
const H: u32 = 12;

/// Runs `strahl bench --quick` at W×H on `scene` with `extra` arguments into `dir`; the JSON.
fn bench(dir: &Path, scene: &str, extra: &[&str]) -> serde_json::Value {
    let (w, h) = (W.to_string(), H.to_string());
    let mut args = vec!["bench", "--quick", "--width", &w, "--height", &h, "--scenes", scene, "--out", dir.to_str().unwrap()];
    args.extend_from_slice(extra);
    let out = {
        let _gpu = common::gpu_lock();
        common::strahl(&args)
    };
    assert!(out.status.success(), "strahl {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&std::fs::read(dir.join("bench.json")).expect("bench.json")).expect("bench.json parses")
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("a number, got {v}"))
}

fn u(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("an integer, got {v}"))
}

fn close(a: f64, b: f64, what: &str) {
    assert!((a - b).abs() <= 1e-6 * a.abs().max(b.abs()), "{what}: {a} vs {b}");
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) }
}

/// Rays of a library render of `scene` with the bench's settings (seed 0, 8×8 tiles).
fn rendered_rays(scene: &str, frames: u32, accel: Accel, assign: Assign) -> (u64, u64, u64) {
    let ctx = common::context();
    let scene = Scene::load(scene.as_ref()).unwrap();
    let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    r.set_assignment(assign, strahl::render::sort::SortScope::Global);
    let settings = RenderSettings { width: W, height: H, frames, bounces: 5, seed: 0, accel, nodes: NodeMemory::Storage, camera: scene.camera(None).unwrap(), tile: (8, 8) };
    let (_, stats) = r.render(&settings, |_| {}).unwrap();
    (stats.rays.camera, stats.rays.bounce, stats.rays.shadow)
}

/// Each row's derived figures from its own measurements: median, per frame, per 200 frames, rays/s.
fn check_row_arithmetic(row: &serde_json::Value, repeats: usize) {
    let frames = u(&row["frames"]) as f64;
    let reps: Vec<f64> = row["repeat_seconds"].as_array().unwrap().iter().map(f).collect();
    assert_eq!(reps.len(), repeats, "{row}");
    assert!(reps.iter().all(|&s| s > 0.0 && s.is_finite()), "{row}");
    let seconds = f(&row["seconds"]);
    close(seconds, median(&reps), "seconds = median of the repeats");
    close(f(&row["ms_per_frame"]), seconds * 1e3 / frames, "ms per frame");
    close(f(&row["seconds_for_200_frames"]), seconds * 200.0 / frames, "seconds for 200 frames");
    let rays = u(&row["camera_rays"]) + u(&row["bounce_rays"]) + u(&row["shadow_rays"]);
    close(f(&row["rays_per_second"]), rays as f64 / seconds, "rays per second");
    let passes = row["pass_ms_per_frame"].as_array().unwrap();
    assert_eq!(passes[0][0], "render");
    assert!(f(&passes[0][1]) > 0.0 && f(&passes[0][1]) <= f(&row["ms_per_frame"]) * 1.001, "the render pass lies within the frame: {row}");
}

#[test]
fn seed_table_has_every_setup_with_exact_ray_counts_and_well_formed_files() {
    let dir = common::temp_dir("seed");
    let cube = common::scene_file("cube");
    let json = bench(&dir, &cube, &[]);
    let setups = strahl::bench::seed_setups();
    let rows = json["rows"].as_array().unwrap();
    assert_eq!(rows.len(), setups.len(), "one row per setup: {rows:?}");
    assert!(json["skipped"].as_array().unwrap().is_empty());
    // The --quick preset with the size given: 4 frames (2 for the face-scanning setups), 3 repeats.
    let o = &json["options"];
    assert_eq!((u(&o["width"]), u(&o["height"]), u(&o["frames"]), u(&o["repeats"]), u(&o["bounces"])), (W as u64, H as u64, 4, 3, 5));
    for key in ["device", "driver", "git_revision", "date_utc", "vulkan_api"] {
        assert!(json[key].as_str().is_some_and(|s| !s.is_empty()), "{key} in bench.json");
    }
    let bih_rays = rendered_rays(&cube, 4, Accel::Bih, Assign::Tiles);
    let slow_rays = rendered_rays(&cube, 2, Accel::Linear, Assign::Tiles);
    for (row, setup) in rows.iter().zip(&setups) {
        assert_eq!((u(&row["setup"]), row["setup_name"].as_str().unwrap()), (setup.number as u64, setup.name.as_str()));
        assert_eq!(row["accel"], setup.accel.name());
        let slow = matches!(setup.accel, Accel::Linear | Accel::Objects);
        let frames = if slow { 2 } else { 4 };
        assert_eq!(u(&row["frames"]), frames, "{row}");
        check_row_arithmetic(row, 3);
        // Every ray counted, exactly: the kernel's counts of the same frames, whatever the
        // assignment (it permutes pixels, not paths) and hierarchy (the same closest hits).
        let rays = (u(&row["camera_rays"]), u(&row["bounce_rays"]), u(&row["shadow_rays"]));
        assert_eq!(rays.0, (W * H) as u64 * frames, "one camera ray per pixel and frame: {row}");
        assert_eq!(rays.1, 5 * rays.0, "the closed cube: every path casts its 5 bounce rays: {row}");
        assert_eq!(rays, if slow { slow_rays } else { bih_rays }, "the renderer's own counts: {row}");
    }
    // (7) repeats (2): the same work.
    assert_eq!(rows[6]["shadow_rays"], rows[1]["shadow_rays"]);

    let csv = std::fs::read_to_string(dir.join("bench.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 1 + rows.len(), "{csv}");
    let header: Vec<&str> = lines[0].split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("{name} in {}", lines[0]));
    for (line, row) in lines[1..].iter().zip(rows) {
        // Quoted setup names hold commas: split off the fields after the name from the right.
        let fields: Vec<&str> = line.rsplitn(header.len() - column("setup_name"), ',').collect::<Vec<_>>().into_iter().rev().collect();
        let right = |name: &str| fields[column(name) - column("setup_name")];
        assert_eq!(right("camera_rays").parse::<u64>().unwrap(), u(&row["camera_rays"]), "{line}");
        assert_eq!(right("shadow_rays").parse::<u64>().unwrap(), u(&row["shadow_rays"]), "{line}");
        close(right("ms_per_frame").parse().unwrap(), f(&row["ms_per_frame"]), "CSV ms/frame");
    }
    let md = std::fs::read_to_string(dir.join("bench.md")).unwrap();
    assert!(md.contains("Reproduce: `strahl bench --quick"), "{md}");
    let table_row = md.lines().find(|l| l.starts_with("| cube | 98 |")).unwrap_or_else(|| panic!("a cube row in {md}"));
    let cells: Vec<f64> = table_row.split('|').skip(3).filter(|c| !c.trim().is_empty()).map(|c| c.trim().parse().unwrap()).collect();
    assert_eq!(cells.len(), setups.len(), "{table_row}");
    for (cell, row) in cells.iter().zip(rows) {
        assert!((cell - f(&row["seconds_for_200_frames"])).abs() <= 0.0005 + 1e-9, "{table_row}");
    }
    let png = image::open(dir.join("bench.png")).expect("bench.png decodes");
    assert!(png.width() >= 400 && png.height() >= 300, "{}x{}", png.width(), png.height());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn strategies_table_counts_divergence_for_every_strategy() {
    let dir = common::temp_dir("strategies");
    let json = bench(&dir, &common::scene_file("cube"), &["--strategies", "--kernel", "mega"]);
    let rows = json["rows"].as_array().unwrap();
    assert_eq!(rows.len(), Assign::ALL.len(), "{rows:?}");
    let mut nodes_per_ray = Vec::new();
    for (row, a) in rows.iter().zip(Assign::ALL) {
        assert_eq!(row["setup_name"].as_str().unwrap(), format!("BIH, {}", a.name()));
        check_row_arithmetic(row, 3);
        let d = &row["divergence"];
        assert!(!d.is_null(), "--strategies counts divergence: {row}");
        let csv = std::fs::read_to_string(dir.join("bench.csv")).unwrap();
        let line = csv.lines().find(|l| l.contains(&format!("\"BIH, {}\"", a.name()))).unwrap();
        let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
        // The setup name is quoted and may hold a comma: count fields from the end.
        let fields: Vec<&str> = line.rsplit(',').collect();
        let field = |name: &str| fields[header.len() - 1 - header.iter().position(|h| *h == name).unwrap()];
        let (utilisation, visits): (f64, f64) = (field("simd_utilisation").parse().unwrap(), field("nodes_per_ray").parse().unwrap());
        assert!(utilisation > 0.0 && utilisation <= 1.0, "SIMD utilisation in (0, 1]: {line}");
        assert!(visits >= 1.0, "every ray enters the root at least: {line}");
        // Clock ticks per ray where the device has the subgroup clock, else an empty cell.
        let ticks = field("clock_ticks_per_ray");
        assert_eq!(ticks.is_empty(), !d["clock"].as_bool().unwrap(), "{line}");
        assert!(ticks.is_empty() || ticks.parse::<f64>().unwrap() > 0.0, "{line}");
        nodes_per_ray.push(visits);
    }
    // Assignment permutes which invocation traces which path, not the paths: the same traversal.
    assert!(nodes_per_ray.iter().all(|&v| (v - nodes_per_ray[0]).abs() <= 1e-9 * v), "{nodes_per_ray:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_bench_input_is_one_error_line_and_no_output() {
    let cube = common::scene_file("cube");
    for (what, args) in [
        ("zero frames", vec!["bench", "--quick", "--frames", "0", "--scenes", cube.as_str()]),
        ("a missing scene", vec!["bench", "--quick", "--scenes", "no-such-scene.toml"]),
        ("a depth sweep to depth 0", vec!["bench", "--sweep", "depth", "--quick", "--max-depth", "0", "--scenes", cube.as_str()]),
        ("a generated room without its base", vec!["bench", "--trace", "--quick", "--scenes", cube.as_str(), "--generated", "10", "--scene-dir", "no-such-dir"]),
        // More triangles than one storage buffer can hold on any device: refused before the
        // generator allocates them (it aborted the process with a failed allocation before).
        ("a generated room too big for any device", vec!["bench", "--trace", "--quick", "--scenes", cube.as_str(), "--generated", "3000000000"]),
        ("a size sweep too big for any device", vec!["bench", "--sweep", "size", "--quick", "--sizes", "10,100000000"]),
    ] {
        let dir = common::temp_dir("bad");
        let mut args = args.clone();
        args.extend(["--out", dir.to_str().unwrap()]);
        let out = {
            let _gpu = common::gpu_lock();
            common::strahl(&args)
        };
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{what}: expected failure");
        let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
        assert_eq!(lines.len(), 1, "{what}: one error line, got {stderr}");
        assert!(lines[0].starts_with("strahl: error:") && !stderr.contains("panicked"), "{what}: {stderr}");
        assert!(!what.contains("without its base") || lines[0].contains("--scene-dir"), "{what}: the error should name --scene-dir: {stderr}");
        assert!(!what.contains("too big") || lines[0].contains("89478485 at most"), "{what}: the error should give the limit: {stderr}");
        let left: Vec<_> = std::fs::read_dir(&dir).map(|d| d.map(|e| e.unwrap().file_name()).collect()).unwrap_or_default();
        assert!(left.is_empty(), "{what}: no output expected, found {left:?}");
    }
}
