//! `strahl bench --sweep`: the generated scenes, the report's files and values, and the size
//! sweep's two claims — BIH and linear scan find the same hits, and the linear scan's cost grows
//! faster with the triangle count than the BIH's. Small sizes, seconds on lavapipe.

mod common;

use std::path::{Path, PathBuf};

use serde_json::Value;
use strahl::bench::sweep::{self, SweepKind, SweepOptions};
use strahl::bench::Measurement;
use strahl::bih::BihParams;
use strahl::geometry::Ray;
use strahl::layout::limits;
use strahl::reference::trace_scene;
use strahl::render::{Accel, NodeMemory, Renderer, SceneData};

fn scene(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(format!("{name}.toml"))
}

fn positive_finite(v: &Value) -> bool {
    v.as_f64().is_some_and(|x| x.is_finite() && x > 0.0)
}

#[test]
fn generated_scenes_have_exactly_the_requested_triangles_deterministically() {
    for n in [1u32, 7, 1000, 65_536] {
        let s = sweep::size_scene(n, 7).unwrap();
        let stats = s.stats();
        assert_eq!(stats.triangles, n as u64, "{n} triangles requested");
        assert_eq!(stats.vertices, 3 * n as u64);
        s.validate().unwrap();
        let b = s.world_bounds();
        assert!(b.min.cmpge(glam::Vec3::splat(-0.5)).all() && b.max.cmple(glam::Vec3::splat(0.5)).all(), "{n}: corners leave the unit box: {b:?}");
        // The same seed gives the same triangles; another seed other triangles.
        assert_eq!(s.meshes[0].positions, sweep::size_scene(n, 7).unwrap().meshes[0].positions);
        assert_ne!(s.meshes[0].positions, sweep::size_scene(n, 8).unwrap().meshes[0].positions);
        let data = SceneData::build(&s, &BihParams::default()).unwrap();
        assert_eq!(data.triangles.len(), n as usize);
    }
}

#[test]
fn bih_and_linear_trace_the_same_triangles_in_a_generated_scene() {
    let ctx = common::context();
    let s = sweep::size_scene(3000, 11).unwrap();
    let camera = s.camera(None).unwrap();
    let data = SceneData::build(&s, &BihParams::default()).unwrap();
    let rays = strahl::bench::trace::camera_rays(&data, &camera, 24, 24);
    let mut renderer = Renderer::new(&ctx, data).unwrap();
    let bih = renderer.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
    let linear = renderer.trace(&rays, Accel::Linear, NodeMemory::Storage, false).unwrap();
    let hits = bih.iter().filter(|h| h.instance != limits::NONE).count();
    assert!(hits > rays.len() / 4 && hits < rays.len(), "{hits} of {} camera rays hit: the scene should be neither empty nor opaque", rays.len());
    assert_eq!(sweep::hit_mismatches(&bih, &linear), 0);
    // And against the CPU's linear scan, independently of the GPU's: same triangle, same t.
    let data = renderer.data();
    for ((r, b), l) in rays.iter().zip(&bih).zip(&linear) {
        let ray = Ray::from(r);
        let (cpu, work) = trace_scene(data, &ray, Accel::Linear, false);
        assert_eq!(work, 3000, "a linear scan tests every triangle");
        assert_eq!(l.work, 3000, "the GPU's linear scan counts every triangle");
        match cpu {
            None => assert_eq!(b.instance, limits::NONE, "BIH hit where the CPU scan missed: {ray:?}"),
            Some(c) => {
                assert_eq!(b.triangle, c.triangle, "BIH and CPU linear scan hit different triangles: {ray:?}");
                assert!((b.t - c.t).abs() <= 1e-4 * c.t, "t {} (BIH) vs {} (CPU)", b.t, c.t);
            }
        }
    }
    let mean_work = bih.iter().map(|h| h.work as f64).sum::<f64>() / bih.len() as f64;
    assert!(mean_work < 300.0, "BIH work per ray {mean_work} is no better than a tenth of the scan's 3000");
    common::assert_validation_clean(&ctx);
}

#[test]
fn sweep_report_has_one_row_per_point_with_the_expected_values() {
    let ctx = common::context();
    let dir = common::temp_dir("all");
    let (depths, leaves, sizes) = (vec![1u32, 2, 4, 8], vec![1u32, 4, 16], vec![16u32, 256, 16_384]);
    let options = SweepOptions {
        kind: SweepKind::All,
        measure: Measurement { width: 16, height: 16, frames: 1, bounces: 2, repeats: 2, warmup_frames: 1 },
        scenes: vec![scene("cube"), scene("monkey")],
        depths: depths.clone(),
        leaf_sizes: leaves.clone(),
        sizes: sizes.clone(),
        size_rays: 256,
        linear_cap_ms: 1e9,
        ..SweepOptions::quick(Path::new("scenes"), SweepKind::All)
    };
    let mut calls = 0;
    let mut checkpoints: Vec<(Option<String>, usize, usize)> = Vec::new();
    let report = sweep::run(
        &ctx,
        &options,
        "test",
        |done, total, _| {
            assert!(done <= total);
            calls += 1;
        },
        |partial| {
            assert!(partial.markdown().contains("**Partial: "), "a checkpoint says it is partial");
            checkpoints.push((partial.partial.clone(), partial.depth.len(), partial.size.len()));
            Ok(())
        },
    )
    .unwrap();
    assert_eq!(calls, 2 * depths.len() + 2 * leaves.len() + 2 * 2 + sizes.len() + 1, "one progress call per point, and one at the end");
    // A checkpoint after each scene (the size sweep still to come after the second), each with
    // that many scenes' rows and no size rows; the final report is whole.
    assert_eq!(
        checkpoints,
        vec![
            (Some("1 of 2 scenes, the size sweep not yet run".into()), depths.len(), 0),
            (Some("2 of 2 scenes, the size sweep not yet run".into()), 2 * depths.len(), 0),
        ]
    );
    assert_eq!(report.partial, None);
    assert!(!report.markdown().contains("Partial"));
    let written = report.write(&dir).unwrap();
    for name in ["sweep.json", "sweep.md", "sweep-depth.csv", "sweep-leaf.csv", "sweep-split.csv", "sweep-size.csv"] {
        assert!(written.contains(&dir.join(name)), "{name} not written");
    }

    let json: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(json["device"].as_str().unwrap(), ctx.info.name);
    assert!(!json["git_revision"].as_str().unwrap().is_empty());
    assert_eq!(json["options"]["depths"].as_array().unwrap().len(), depths.len());

    // Depth and leaf sweeps: exactly one row per (scene, parameter), times positive and finite.
    for (key, params, field) in [("depth", &depths, "max_depth"), ("leaf", &leaves, "leaf_size")] {
        let rows = json[key].as_array().unwrap();
        assert_eq!(rows.len(), 2 * params.len(), "{key} rows");
        for sc in ["cube", "monkey"] {
            for p in params.iter() {
                let matching: Vec<&Value> = rows.iter().filter(|r| r["scene"] == sc && r[field].as_u64() == Some(*p as u64)).collect();
                assert_eq!(matching.len(), 1, "{key} sweep: one row for ({sc}, {p})");
                let r = matching[0];
                assert!(positive_finite(&r["ms_per_frame"]), "{key} ({sc}, {p}): ms/frame {}", r["ms_per_frame"]);
                assert!(r["repeat_ms_per_frame"].as_array().unwrap().iter().all(positive_finite));
                assert!(positive_finite(&r["mean_work"]) && positive_finite(&r["rays_per_second"]));
                assert!(r["tree_depth"].as_u64().unwrap() <= r["max_depth"].as_u64().unwrap(), "the tree respects its max depth");
            }
        }
        // The CSV holds the same rows: a header, then one parsable line per point.
        let csv = std::fs::read_to_string(dir.join(format!("sweep-{key}.csv"))).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 1 + rows.len(), "{key} CSV lines");
        let header: Vec<&str> = lines[0].split(',').collect();
        let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
        for line in &lines[1..] {
            let cells: Vec<&str> = line.split(',').collect();
            let ms: f64 = cells[col("ms_per_frame")].parse().unwrap();
            assert!(ms.is_finite() && ms > 0.0, "CSV ms/frame {ms}");
            let p: u32 = cells[col(field)].parse().unwrap();
            assert!(params.contains(&p));
        }
    }
    // A deeper tree never does more work per ray than depth 1 on monkey's 1000-triangle knot, and
    // depth 4 does much less: the work column measures the hierarchy.
    let work = |d: u64| report.depth.iter().find(|r| r.scene == "monkey" && r.max_depth as u64 == d).unwrap().mean_work;
    assert!(work(4) < 0.5 * work(1), "monkey: work per ray {} at depth 4 vs {} at depth 1", work(4), work(1));
    assert_eq!(report.best_depth.len(), 2);
    for b in &report.best_depth {
        assert!(depths.contains(&b.best) && depths.contains(&b.within_5_percent) && b.within_5_percent <= b.best);
    }
    // The exact work says the bigger scene gains more from a deeper tree: depth 8 cuts monkey's
    // work per ray (1100 triangles) by a larger factor than cube's (98: boxes of 12 triangles).
    let work_at = |sc: &str, d: u32| report.depth.iter().find(|r| r.scene == sc && r.max_depth == d).unwrap().mean_work;
    let gain = |sc: &str| work_at(sc, 1) / work_at(sc, 8);
    assert!(gain("monkey") > 2.0 * gain("cube"), "depth 1 → 8 cuts work by {:.2}× (monkey), {:.2}× (cube)", gain("monkey"), gain("cube"));
    assert!(report.depth_fit_work.as_ref().unwrap().slope >= 0.0);
    let fit = report.depth_fit.as_ref().expect("a fit over two scenes");
    assert_eq!(fit.points, 2);
    assert!(fit.slope.is_finite());
    assert!(std::fs::read_to_string(dir.join("sweep.md")).unwrap().contains("Fit of the best depth against log2(triangles)"));

    // Split sweep: one row per (scene, heuristic) at the default depth and leaf size; on monkey's
    // knot the SAH tree does less exact work per ray than the global one (tests/bih.rs checks the
    // trees themselves).
    let split = json["split"].as_array().unwrap();
    assert_eq!(split.len(), 2 * 2, "split rows");
    for sc in ["cube", "monkey"] {
        for h in ["global", "sah"] {
            let matching: Vec<&Value> = split.iter().filter(|r| r["scene"] == sc && r["split"] == h).collect();
            assert_eq!(matching.len(), 1, "split sweep: one row for ({sc}, {h})");
            assert!(positive_finite(&matching[0]["ms_per_frame"]) && positive_finite(&matching[0]["mean_work"]));
            assert_eq!(matching[0]["max_depth"].as_u64(), Some(32));
        }
    }
    let split_work = |h: strahl::bih::Split| report.split.iter().find(|r| r.scene == "monkey" && r.split == h).unwrap().mean_work;
    let (wg, ws) = (split_work(strahl::bih::Split::Global), split_work(strahl::bih::Split::Sah));
    assert!(ws < 0.95 * wg, "monkey: SAH work per ray {ws} vs global {wg}");
    let md = std::fs::read_to_string(dir.join("sweep.md")).unwrap();
    assert!(md.contains("## BIH split heuristic") && md.lines().any(|l| l.starts_with("| monkey | 1100 |")), "split table in sweep.md");
    assert_eq!(std::fs::read_to_string(dir.join("sweep-split.csv")).unwrap().lines().count(), 1 + split.len());

    // Size sweep: one BIH and one linear row per size, all measured here (no cap, small sizes).
    let size = json["size"].as_array().unwrap();
    assert_eq!(size.len(), 2 * sizes.len());
    let row = |n: u32, accel: &str| size.iter().find(|r| r["triangles"].as_u64() == Some(n as u64) && r["accel"] == accel).unwrap_or_else(|| panic!("no {accel} row for {n}"));
    for &n in &sizes {
        let (b, l) = (row(n, "bih"), row(n, "linear"));
        for r in [b, l] {
            assert_eq!(r["status"], "measured", "{n} {}", r["accel"]);
            assert!(positive_finite(&r["ns_per_ray"]) && positive_finite(&r["median_ms"]));
        }
        assert_eq!(b["rays"], l["rays"], "both accels trace the same rays");
        assert_eq!(b["hits"], l["hits"], "{n}: BIH and linear hit counts");
        assert_eq!(l["hit_mismatches"].as_u64(), Some(0), "{n}: rays hit differently");
        assert!(b["hits"].as_u64().unwrap() > 0);
        // The linear scan tests every triangle of every ray.
        assert_eq!(l["mean_work"].as_f64(), Some(n as f64));
    }
    let ns = |n: u32, accel: &str| row(n, accel)["ns_per_ray"].as_f64().unwrap();
    // Times at 16 triangles are mostly fixed per-ray costs and the machine may be busy, so the
    // time claim keeps a margin of 2; the exact work makes the same claim without noise.
    let (linear_growth, bih_growth) = (ns(16_384, "linear") / ns(16, "linear"), ns(16_384, "bih") / ns(16, "bih"));
    eprintln!("16 → 16384 triangles: time per ray linear ×{linear_growth:.1}, BIH ×{bih_growth:.1}");
    assert!(linear_growth > 2.0 * bih_growth, "16 → 16384 triangles: linear time per ray ×{linear_growth:.2}, BIH ×{bih_growth:.2}");
    let work_at = |n: u32, accel: &str| row(n, accel)["mean_work"].as_f64().unwrap();
    let (linear_work_growth, bih_work_growth) = (work_at(16_384, "linear") / work_at(16, "linear"), work_at(16_384, "bih") / work_at(16, "bih"));
    assert_eq!(linear_work_growth, 1024.0);
    assert!(bih_work_growth < 30.0, "BIH work per ray grew ×{bih_work_growth:.1} for 1024× the triangles");
    assert!(work_at(16_384, "bih") < 0.02 * work_at(16_384, "linear"), "BIH work at 16384 triangles: {}", work_at(16_384, "bih"));
    let csv = std::fs::read_to_string(dir.join("sweep-size.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + size.len());

    // Plots, when a font is installed (plot.rs refuses without one, and the report goes on).
    for png in ["sweep-depth.png", "sweep-depth-work.png", "sweep-leaf.png", "sweep-size.png", "sweep-size-work.png"] {
        if written.contains(&dir.join(png)) {
            let img = image::open(dir.join(png)).unwrap();
            assert_eq!((img.width(), img.height()), (1280, 720), "{png}");
        }
    }
    common::assert_validation_clean(&ctx);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_command_line_sweep_caps_the_linear_series_and_records_refusals() {
    let dir = common::temp_dir("cli");
    // A cap of 0 ms stops the linear series after its first point; a linear scan of 70000
    // triangles is beyond lavapipe's loop limit, so there it is refused rather than capped.
    let out = common::strahl(&["bench", "--sweep", "size", "--sizes", "64,512,70000", "--rays", "64", "--repeats", "1", "--linear-cap-ms", "0", "--out", dir.to_str().unwrap()]);
    assert!(out.status.success(), "strahl bench --sweep size failed: {}", String::from_utf8_lossy(&out.stderr));
    let json: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(json["depth"].as_array().unwrap().len(), 0, "--sweep size runs only the size sweep");
    let size = json["size"].as_array().unwrap();
    let status = |n: u64, accel: &str| size.iter().find(|r| r["triangles"].as_u64() == Some(n) && r["accel"] == accel).unwrap()["status"].as_str().unwrap().to_string();
    for n in [64, 512, 70_000] {
        assert_eq!(status(n, "bih"), "measured", "BIH at {n}");
    }
    assert_eq!(status(64, "linear"), "measured");
    assert_eq!(status(512, "linear"), "capped");
    let lavapipe = json["loop_iteration_limit"].as_u64().is_some_and(|l| l < 70_001);
    assert_eq!(status(70_000, "linear"), if lavapipe { "refused" } else { "capped" });
    let notes: Vec<&str> = json["notes"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    assert!(notes.iter().any(|n| n.contains("linear series stopped after 64 triangles")), "{notes:?}");
    let md = std::fs::read_to_string(dir.join("sweep.md")).unwrap();
    assert!(md.contains("capped") && md.contains("linear series stopped"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_generated_room_holds_the_cloud_it_asks_for() {
    use strahl::bench::generated::room_with_cloud;
    use strahl::scene::effects::Effects;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let base = strahl::scene::Scene::load(&dir.join("base.toml")).unwrap();
    let room = room_with_cloud(&dir, 3000, 1).unwrap();
    assert_eq!(room.stats().triangles, base.stats().triangles + 3000);
    // The cloud sits inside the room, so the room's bounds don't grow.
    let (a, b) = (base.world_bounds(), room.world_bounds());
    assert!(b.min.cmpge(a.min).all() && b.max.cmple(a.max).all(), "{b:?} inside {a:?}");
    // A third glass, a sixth mirror, the rest diffuse: the effect set says so.
    let data = strahl::render::SceneData::build(&room, &strahl::bih::BihParams::default()).unwrap();
    let e = Effects::of(&data);
    assert!(e.diffuse && e.mirror && e.dielectric && e.area_lights, "{e:?}");
    let cloud = room.meshes.last().unwrap();
    let glass = cloud.triangle_materials.iter().filter(|&&m| room.materials[m as usize].kind == strahl::scene::MaterialKind::Dielectric).count();
    assert_eq!(glass, 1000);
    // Deterministic for its seed.
    assert_eq!(room_with_cloud(&dir, 3000, 1).unwrap().meshes.last().unwrap().positions, cloud.positions);
}

#[test]
fn the_leaf_sweep_measures_the_generated_room_after_the_files() {
    let dir = common::temp_dir("generated-leaf");
    let out = common::strahl(&[
        "bench", "--sweep", "leaf", "--quick", "--leaf-sizes", "1,8", "--generated", "20000", "--width", "16", "--height", "16", "--frames", "1", "--bounces", "2",
        "--repeats", "1", "--scenes", &common::scene_file("cube"), "--out", dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "strahl bench --sweep leaf --generated failed: {}", String::from_utf8_lossy(&out.stderr));
    let json: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("sweep.json")).unwrap()).unwrap();
    let leaf = json["leaf"].as_array().unwrap();
    let names: Vec<&str> = leaf.iter().map(|r| r["scene"].as_str().unwrap()).collect();
    assert_eq!(names, ["cube", "cube", "room+20000", "room+20000"], "the files first, then the room, one row per leaf size");
    let base = strahl::scene::Scene::load(&scene("base")).unwrap().stats().triangles;
    let room = |l: u64| leaf.iter().find(|r| r["scene"] == "room+20000" && r["leaf_size"].as_u64() == Some(l)).unwrap();
    for l in [1, 8] {
        assert_eq!(room(l)["triangles"].as_u64(), Some(base + 20_000), "the room's triangles: base's and the cloud's");
        assert!(positive_finite(&room(l)["ms_per_frame"]) && positive_finite(&room(l)["mean_work"]));
    }
    // Leaves of up to 8 triangles need far fewer nodes than leaves of one.
    let nodes = |l: u64| room(l)["bih_nodes"].as_u64().unwrap();
    assert!(nodes(8) * 3 < nodes(1), "room+20000: {} nodes at leaf 8, {} at leaf 1", nodes(8), nodes(1));
    assert_eq!(json["options"]["generated"].as_array().unwrap().len(), 1);
    let _ = std::fs::remove_dir_all(&dir);

    // The size sweep has its own generated scenes: --generated there is an error, not ignored.
    let out = common::strahl(&["bench", "--sweep", "size", "--generated", "10", "--out", dir.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.lines().count() == 1 && stderr.contains("--generated applies to"), "{stderr}");
    assert!(!dir.exists(), "a refused sweep writes nothing");
}
