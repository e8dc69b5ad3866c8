//! The `strahl` binary: renders, `info`, and one clear error line (never a panic, never a
//! partial output file) for every kind of bad input.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A fresh, created temporary folder.
fn created_dir(name: &str) -> PathBuf {
    let dir = common::temp_dir(name);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Exit code non-zero, exactly one line on stderr that starts with "strahl: error:", no panic.
fn assert_clean_failure(out: &Output, mentions: &str) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "expected failure, got success; stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one error line expected, got: {stderr}");
    assert!(lines[0].starts_with("strahl: error:"), "{stderr}");
    assert!(lines[0].to_lowercase().contains(&mentions.to_lowercase()), "error should mention {mentions:?}: {stderr}");
}

fn no_files_in(dir: &Path) {
    let left: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn renders_spheres5_to_a_recognisable_png_and_exr() {
    let dir = created_dir("render");
    let png = dir.join("spheres5.png");
    let out = common::strahl(&["render", &common::scene_file("spheres5"), "-o", png.to_str().unwrap(), "--width", "64", "--height", "48", "--frames", "4"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (64, 48));
    let lum: Vec<f32> = img.pixels().map(|p| (p[0] as f32 + p[1] as f32 + p[2] as f32) / 765.0).collect();
    let mean = lum.iter().sum::<f32>() / lum.len() as f32;
    let var = lum.iter().map(|l| (l - mean).powi(2)).sum::<f32>() / lum.len() as f32;
    assert!(mean > 0.1 && mean < 0.9, "neither black nor white: mean {mean}");
    assert!(var.sqrt() > 0.05, "has structure: std dev {}", var.sqrt());
    // The red wall is on the left, the green one on the right.
    let side = |x0: u32| {
        let mut c = [0f32; 3];
        for y in 4..28 {
            for x in x0..x0 + 4 {
                let p = img.get_pixel(x, y);
                (0..3).for_each(|k| c[k] += p[k] as f32);
            }
        }
        c
    };
    let (left, right) = (side(0), side(60));
    assert!(left[0] > 1.5 * left[1], "left wall red: {left:?}");
    assert!(right[1] > 1.3 * right[0], "right wall green: {right:?}");

    let exr = dir.join("spheres5.exr");
    let out = common::strahl(&["render", &common::scene_file("spheres5"), "-o", exr.to_str().unwrap(), "--width", "16", "--height", "12", "--frames", "1", "--accel", "linear", "--bounces", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let img = image::open(&exr).unwrap().to_rgb32f();
    assert_eq!(img.dimensions(), (16, 12));
    assert!(img.pixels().all(|p| p.0.iter().all(|c| c.is_finite() && *c >= 0.0)));
}

#[test]
fn info_lists_devices_and_scene_statistics() {
    let out = common::strahl(&["info", &common::scene_file("spheres5")]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("device 0:"), "{text}");
    assert!(text.contains("9990"), "vertex count of spheres5: {text}");
    assert!(text.contains("BIH over faces"), "{text}");
    assert!(text.contains("BIH max depth 32, leaf size 2, object leaf size 16, sah split, instances keep, empty cut 0.3"), "{text}");
    let uncut = common::strahl(&["info", &common::scene_file("spheres5"), "--bih-empty-cut", "1"]);
    assert!(String::from_utf8_lossy(&uncut.stdout).contains("sah split, instances keep, empty cut 1, packed nodes\n"), "{}", String::from_utf8_lossy(&uncut.stdout));
    // The work per camera ray, split by kind: the parts sum to the total, and spheres5's camera
    // rays (measured: 16.7 = 10.8 inner nodes + 2.7 leaves + 3.2 triangles) walk more inner nodes
    // than they visit leaves, and each visited leaf of the face BIH tests at least a triangle.
    let line = text.lines().find(|l| l.starts_with("traversal work per camera ray (96×64 pixel centres")).unwrap_or_else(|| panic!("{text}"));
    let numbers: Vec<f64> = line.split([' ', '(']).filter_map(|w| w.parse().ok()).collect();
    let [total, inner, leaves, triangles] = numbers[numbers.len() - 4..] else { panic!("{line}") };
    assert!((inner + leaves + triangles - total).abs() <= 0.15, "{line}");
    assert!(inner > leaves && leaves > 1.0 && triangles >= 1.0 && (10.0..40.0).contains(&total), "{line}");
    // The generated room of `bench --generated`, by name.
    let room = common::strahl(&["info", "--generated", "2000", "--scene-dir", &format!("{}/scenes", env!("CARGO_MANIFEST_DIR"))]);
    let room_text = String::from_utf8_lossy(&room.stdout);
    assert!(room.status.success() && room_text.contains("room+2000:") && room_text.lines().any(|l| l.starts_with("triangles") && l.ends_with(" 2086")), "{room_text}{}", String::from_utf8_lossy(&room.stderr));
    let huge = common::strahl(&["info", "--generated", "4000000000"]);
    assert_clean_failure(&huge, "89478485 at most");
    // The node layout is always named (its default changed on 2026-12-24), with its node size.
    assert!(text.contains("packed nodes\n") && text.contains("BIH node size 12 bytes"), "{text}");
    let padded = common::strahl(&["info", &common::scene_file("spheres5"), "--node-layout", "padded"]);
    let padded = String::from_utf8_lossy(&padded.stdout);
    assert!(padded.contains("empty cut 0.3 priced at 2 from 65536 primitives, padded nodes\n") && padded.contains("BIH node size 16 bytes"), "{padded}");
    // Wide records: 48 bytes, the node count beside the record count, and the camera rays'
    // work with the same triangle tests and fewer node fetches (records replace inner nodes
    // and leaves).
    let wide = common::strahl(&["info", &common::scene_file("spheres5"), "--node-layout", "wide"]);
    let wide = String::from_utf8_lossy(&wide.stdout);
    assert!(wide.contains("empty cut 0.3 priced at 2 from 65536 primitives, wide nodes\n") && wide.contains("BIH node size 48 bytes (wide: two levels per record)"), "{wide}");
    let line = wide.lines().find(|l| l.starts_with("traversal work per camera ray")).unwrap_or_else(|| panic!("{wide}"));
    let numbers: Vec<f64> = line.split([' ', '(']).filter_map(|w| w.parse().ok()).collect();
    let [wide_total, records, wide_triangles] = numbers[numbers.len() - 3..] else { panic!("{line}") };
    assert!(line.contains(" wide records + ") && (records + wide_triangles - wide_total).abs() <= 0.15, "{line}");
    assert!((wide_triangles - triangles).abs() < 1e-9 && records < 0.7 * (inner + leaves), "{line} against {total} = {inner} + {leaves} + {triangles}");
    let global = common::strahl(&["info", &common::scene_file("spheres5"), "--bih-split", "global"]);
    assert!(String::from_utf8_lossy(&global.stdout).contains("BIH max depth 32, leaf size 2, object leaf size 16, global split, instances keep"));
    let unknown = common::strahl(&["info", &common::scene_file("spheres5"), "--bih-split", "median"]);
    assert!(!unknown.status.success() && String::from_utf8_lossy(&unknown.stderr).contains("possible values: global, sah"));
}

#[test]
fn bad_input_gives_one_error_line_and_no_output_file() {
    let dir = created_dir("errors");
    let out_png = dir.join("out.png");
    let o = out_png.to_str().unwrap();

    assert_clean_failure(&common::strahl(&["render", "/nonexistent/scene.glb", "-o", o]), "nonexistent");

    let bad = dir.join("bad.gltf");
    std::fs::write(&bad, "{ this is not json").unwrap();
    assert_clean_failure(&common::strahl(&["render", bad.to_str().unwrap(), "-o", o]), "bad.gltf");

    let draco = dir.join("draco.gltf");
    std::fs::write(&draco, r#"{"asset":{"version":"2.0"},"extensionsUsed":["KHR_draco_mesh_compression"],"extensionsRequired":["KHR_draco_mesh_compression"]}"#).unwrap();
    assert_clean_failure(&common::strahl(&["render", draco.to_str().unwrap(), "-o", o]), "KHR_draco_mesh_compression");

    let nan = dir.join("nan.toml");
    std::fs::write(&nan, "[[objects]]\nshape = \"box\"\nhalf_extents = [1.0, nan, 1.0]\n").unwrap();
    assert_clean_failure(&common::strahl(&["render", nan.to_str().unwrap(), "-o", o]), "nan");

    assert_clean_failure(&common::strahl(&["render", &common::scene_file("cube"), "-o", dir.join("out.jpg").to_str().unwrap()]), ".png or .exr");
    assert_clean_failure(&common::strahl(&["render", &common::scene_file("cube"), "-o", "/nonexistent-dir/x.png"]), "does not exist");
    assert_clean_failure(&common::strahl(&["render", &common::scene_file("cube"), "-o", o, "--device", "99"]), "--device 99");
    assert_clean_failure(&common::strahl(&["render", &common::scene_file("cube"), "-o", o, "--camera", "5"]), "camera");
    for exposure in ["nan", "inf"] {
        assert_clean_failure(&common::strahl(&["render", &common::scene_file("cube"), "-o", o, "--exposure", exposure]), "exposure");
    }
    assert_clean_failure(&common::strahl(&["render", &common::scene_file("spheres5"), "-o", o, "--nodes", "uniform", "--width", "8", "--height", "8", "--frames", "1"]), "uniform");
    // On lavapipe, a linear scan that would run past the driver's loop limit is refused, not truncated.
    let lavapipe = String::from_utf8_lossy(&common::strahl(&["info"]).stdout).contains("llvmpipe");
    if lavapipe {
        assert_clean_failure(&common::strahl(&["render", &common::scene_file("spheres5"), "-o", o, "--accel", "linear", "--width", "8", "--height", "8", "--frames", "1"]), "65535");
    }
    // Drop the files the inputs above were written to; nothing else may remain.
    for f in ["bad.gltf", "draco.gltf", "nan.toml"] {
        std::fs::remove_file(dir.join(f)).unwrap();
    }
    no_files_in(&dir);
}

#[test]
fn missing_vulkan_loader_is_a_clear_error() {
    // An empty ICD list: the loader finds no driver at all.
    let dir = created_dir("noicd");
    let out = Command::new(env!("CARGO_BIN_EXE_strahl"))
        .args(["render", &common::scene_file("cube"), "-o", dir.join("x.png").to_str().unwrap()])
        .env("STRAHL_CACHE_DIR", "")
        .env("VK_DRIVER_FILES", dir.join("none.json"))
        .env("VK_ICD_FILENAMES", dir.join("none.json"))
        .output()
        .unwrap();
    assert_clean_failure(&out, "Vulkan");
    no_files_in(&dir);
}

/// A hard case the device cannot run at full size (on lavapipe: case 13's 100000 coplanar
/// copies in one leaf outrun the loop limiter) is reported as not run, and the suite goes on
/// and succeeds; on a device without a limiter the same case runs and passes.
#[test]
fn selftest_reports_a_case_the_device_cannot_run_and_goes_on() {
    let _gpu = common::gpu_lock();
    let out = common::strahl(&["selftest", "--full", "--gpu-only", "--case", "13"]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}{}", String::from_utf8_lossy(&out.stderr));
    if text.contains("NOT RUN") {
        assert!(text.contains("13 coplanar-duplicates          gpu robust") && text.contains("loop limiter"), "{text}");
        assert!(text.contains("0 of 1 hard cases pass with the robust defaults; 1 could not run on this device: 13 coplanar-duplicates (gpu)"), "{text}");
    } else {
        assert!(text.contains("all 1 hard cases pass with the robust defaults"), "{text}");
    }
}

/// `strahl plot` redraws the charts of reports made where no font was to be had (the committed
/// H100 results): one 1280×720 chart per report kind, with curves and bars drawn, and one
/// error line for a folder with no report in it or a file that is not one.
#[test]
fn plot_redraws_the_charts_of_reports_written_without_them() {
    let root = created_dir("plot");
    let sources = [
        ("docs/results/bench-h100/spheres5/bench.json", "bench", "bench.png"),
        ("docs/results/sweep-h100/leaf-1080p/sweep.json", "sweep", "sweep-leaf.png"),
        ("docs/results/accuracy-monkey-h100/accuracy.csv", "accuracy", "accuracy.png"),
    ];
    let mut dirs = Vec::new();
    for (file, name, _) in sources {
        let dir = root.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::copy(file, dir.join(Path::new(file).file_name().unwrap())).unwrap();
        dirs.push(dir.to_string_lossy().into_owned());
    }
    let args: Vec<&str> = ["plot"].into_iter().chain(dirs.iter().map(String::as_str)).collect();
    let out = common::strahl(&args);
    let font = Path::new("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf").is_file();
    if font {
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        for (dir, (_, _, png)) in dirs.iter().zip(sources) {
            let img = image::open(Path::new(dir).join(png)).unwrap().to_rgb8();
            assert_eq!(img.dimensions(), (1280, 720), "{png}");
            // Not a blank canvas: a chart's marks and colours, not only white and grey.
            let coloured = img.pixels().filter(|p| p.0.iter().max().unwrap() - p.0.iter().min().unwrap() > 60).count();
            assert!(coloured > 2000, "{png}: {coloured} coloured pixels");
        }
    } else {
        assert_clean_failure(&out, "no chart drawn");
    }
    let empty = created_dir("plot-empty");
    assert_clean_failure(&common::strahl(&["plot", &empty.to_string_lossy()]), "holds no bench.json");
    std::fs::write(empty.join("sweep.json"), "{ not json").unwrap();
    assert_clean_failure(&common::strahl(&["plot", &empty.to_string_lossy()]), "not a report");
    let _ = std::fs::remove_dir_all(&root);
    let _ = std::fs::remove_dir_all(&empty);
}
