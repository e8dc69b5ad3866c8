//! `strahl accuracy`: the error metrics on known images, and one tiny sweep on the GPU whose
//! rows must say what the knobs are known to do — error falls with samples, the fast
//! robustness variant leaks in the hard-case probes where the robust one does not — and whose
//! files carry the device, driver, date and reproducing command.

mod common;

use std::path::Path;

use glam::Vec3;
use strahl::accuracy::{self, metrics, AccuracyOptions};
use strahl::scene::Scene;

#[test]
fn metrics_match_hand_computed_values() {
    let reference = vec![Vec3::splat(0.5); 4];
    let (rmse, rel, psnr) = metrics(&reference, &reference);
    assert_eq!((rmse, rel), (0.0, 0.0));
    assert!(psnr.is_infinite());
    // Every channel off by 0.1: RMSE 0.1, relMSE 0.01 / (0.25 + 0.01), PSNR 10 log10(1 / 0.01).
    let image = vec![Vec3::splat(0.6); 4];
    let (rmse, rel, psnr) = metrics(&image, &reference);
    assert!((rmse - 0.1).abs() < 1e-6, "{rmse}");
    assert!((rel - 0.01 / 0.26).abs() < 1e-6, "{rel}");
    assert!((psnr - 20.0).abs() < 1e-4, "{psnr}");
    // PSNR is of the clamped (displayed) values: an error above 1 counts only up to 1.
    let bright = vec![Vec3::splat(3.0); 4];
    let (_, _, psnr) = metrics(&bright, &[Vec3::splat(1.0); 4]);
    assert!(psnr.is_infinite());
}

#[test]
fn a_tiny_sweep_reports_what_each_knob_does() {
    let ctx = common::context();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cube.toml");
    let scene = Scene::load(&path).unwrap();
    let camera = scene.camera(None).unwrap();
    let o = AccuracyOptions {
        width: 24,
        height: 18,
        reference_spp: 256,
        reference_bounces: 5,
        spp: vec![1, 32],
        knob_spp: 2,
        bounces: 3,
        bounce_sweep: vec![1, 3],
        depths: vec![8],
        leaf_sizes: vec![4],
        rr_starts: vec![1],
        seed: 1,
        repeats: 1,
    };
    let mut calls = 0;
    let report = accuracy::run(&ctx, &scene, "cube", camera, &o, |done, total, _| {
        assert!(done <= total);
        calls += 1;
    })
    .unwrap();
    common::assert_validation_clean(&ctx);
    assert!(calls > report.rows.len());

    let row = |knob: &str, setting: &str| report.rows.iter().find(|r| r.knob == knob && r.setting == setting).unwrap_or_else(|| panic!("no row {knob} = {setting}"));
    for r in &report.rows {
        assert!(r.seconds > 0.0 && r.rmse.is_finite() && r.rel_mse.is_finite() && r.rel_mse > 0.0, "{} = {}: {r:?}", r.knob, r.setting);
        assert_eq!(r.non_finite, 0, "{} = {}", r.knob, r.setting);
        assert_eq!(r.rays.camera, (o.width * o.height * r.spp) as u64, "{} = {}: one camera ray per pixel sample", r.knob, r.setting);
    }
    // Monte Carlo error: relMSE ∝ 1/spp for an unbiased estimator, so 32× the samples must cut it
    // well below half (the reference's own noise at 256 spp puts a floor under it).
    let (e1, e32) = (row("spp", "1").rel_mse, row("spp", "32").rel_mse);
    assert!(e32 < 0.5 * e1, "relMSE at 1 spp {e1}, at 32 spp {e32}");
    // The hard-case probes (leaks, re-hits, false occlusions) of the robust defaults are zero and
    // those of the all-fast variant are not: the probes can tell the two apart.
    let robust = row("all-robustness", "robust").probes.unwrap();
    let fast = row("all-robustness", "fast").probes.unwrap();
    assert_eq!(robust, (0.0, 0.0, 0.0));
    assert!(fast.0 + fast.1 + fast.2 > 0.0, "fast probes {fast:?}");
    assert!(row("spp", "1").probes.is_none());
    // The SAH tree finds the same hits as the global one: the same image, so the same error.
    let (global, sah) = (row("bih-split", "global"), row("bih-split", "sah"));
    assert!((sah.rmse - global.rmse).abs() <= 1e-3 * global.rmse, "bih-split: RMSE {} (sah) against {} (global)", sah.rmse, global.rmse);
    assert_eq!(sah.rays.camera + sah.rays.bounce, global.rays.camera + global.rays.bounce);
    assert!(!report.trace.is_empty() && report.trace.iter().all(|(_, s, mrays)| *s > 0.0 && *mrays > 0.0));

    let dir = std::env::temp_dir().join(format!("strahl-accuracy-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    report.write(&dir, "strahl accuracy scenes/cube.toml --quick").unwrap();
    let md = std::fs::read_to_string(dir.join("accuracy.md")).unwrap();
    for needle in [ctx.info.name.as_str(), ctx.info.driver.as_str(), "git ", " UTC", "Reproduce: `strahl accuracy scenes/cube.toml --quick`"] {
        assert!(md.contains(needle), "accuracy.md lacks {needle:?}");
    }
    let csv = std::fs::read_to_string(dir.join("accuracy.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + report.rows.len(), "a header and one line per row");
    let _ = std::fs::remove_dir_all(&dir);
}
