//! `strahl view` in a real X window (Xvfb in CI: `ci/view-test.sh`, which `ci/test.sh` runs).
//!
//! Without `DISPLAY` these tests print why and pass without doing anything, so a plain
//! `cargo test` on a machine without X stays green; `ci/view-test.sh` starts Xvfb and runs them
//! with `STRAHL_VIEW_TEST=1`, which turns a missing display into a failure.
//!
//! What they check: the viewer opens a window, renders a seed scene progressively and its
//! screenshot of the presented swapchain image, and a screenshot the X server gives of the window
//! (`import -window ID`, ImageMagick), both match `strahl render` of the same view: same seed,
//! same per-pixel random streams, so they may differ only by 8-bit rounding (bound: at most
//! 2 levels in any channel, mean difference below 0.05 levels). Then that keys switch the
//! acceleration structure, bounces and effects live, that a resize rebuilds the swapchain, and
//! that Escape exits cleanly with zero validation errors; and that the ray-assignment keys (O
//! cycles the strategy, L the sort scope) reorder the work live, name the strategy in the title
//! and leave the image as it was: the screenshot after each switch matches the same offline
//! render within the same bound.

#![cfg(feature = "viewer")]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const STRAHL: &str = env!("CARGO_BIN_EXE_strahl");

fn display_or_skip(test: &str) -> bool {
    if std::env::var_os("DISPLAY").is_some() {
        return true;
    }
    assert!(std::env::var_os("STRAHL_VIEW_TEST").is_none(), "STRAHL_VIEW_TEST is set but DISPLAY is not");
    eprintln!("{test}: skipped, no DISPLAY (ci/view-test.sh runs it under Xvfb)");
    false
}

/// `display_or_skip`, and xdotool too (to press keys and resize): without it the test is
/// skipped, except under ci/view-test.sh, where it fails.
fn display_and_xdotool_or_skip(test: &str) -> bool {
    if !display_or_skip(test) {
        return false;
    }
    if !tool("xdotool") {
        assert!(std::env::var_os("STRAHL_VIEW_TEST").is_none(), "ci/view-test.sh needs xdotool (ci/install-deps.sh installs it)");
        eprintln!("{test}: skipped, no xdotool");
        return false;
    }
    true
}

fn tool(name: &str) -> bool {
    Command::new("sh").arg("-c").arg(format!("command -v {name}")).stdout(Stdio::null()).status().is_ok_and(|s| s.success())
}

fn out_dir(test: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(test);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A running viewer whose stdout lines arrive on a channel.
struct Viewer {
    child: Child,
    lines: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Viewer {
    fn start(args: &[&str]) -> Viewer {
        let mut child = Command::new(STRAHL)
            .arg("view")
            .args(args)
            .env("STRAHL_VALIDATION", "1")
            .stdout(Stdio::piped())
            .spawn()
            .expect("start strahl view");
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(|l| l.ok()) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Viewer { child, lines, seen: Vec::new() }
    }

    /// Waits for a stdout line containing `text`; returns it.
    fn expect(&mut self, text: &str, timeout: Duration) -> String {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if line.contains(text) {
                        return line;
                    }
                }
                Err(_) => {
                    let _ = self.child.kill();
                    panic!("strahl view never printed {text:?}; it printed {:?}", self.seen);
                }
            }
        }
    }

    fn finish(mut self, timeout: Duration) -> Vec<String> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                assert!(status.success(), "strahl view exited with {status}; it printed {:?}", self.seen);
                self.seen.extend(self.lines.try_iter());
                return self.seen;
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("strahl view did not exit; it printed {:?}", self.seen);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

fn window_id() -> String {
    let out = Command::new("xdotool").args(["search", "--sync", "--name", "strahl view"]).output().expect("xdotool");
    String::from_utf8_lossy(&out.stdout).lines().next().expect("the viewer's window").trim().to_string()
}

fn xdotool(args: &[&str]) {
    let status = Command::new("xdotool").args(args).status().expect("xdotool");
    assert!(status.success(), "xdotool {args:?} failed");
}

fn rgb(path: &Path) -> image::RgbImage {
    image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgb8()
}

/// (largest per-channel difference, mean absolute difference) in 8-bit levels.
fn difference(a: &image::RgbImage, b: &image::RgbImage) -> (u8, f64) {
    assert_eq!(a.dimensions(), b.dimensions(), "image sizes differ");
    let mut worst = 0u8;
    let mut sum = 0u64;
    for (p, q) in a.as_raw().iter().zip(b.as_raw()) {
        let d = p.abs_diff(*q);
        worst = worst.max(d);
        sum += d as u64;
    }
    (worst, sum as f64 / a.as_raw().len() as f64)
}

fn validation_clean(lines: &[String]) {
    if let Some(line) = lines.iter().find(|l| l.contains("validation errors")) {
        assert!(line.contains("validation errors 0,"), "{line}");
    }
}

#[test]
fn viewer_shows_what_strahl_render_renders() {
    if !display_or_skip("viewer_shows_what_strahl_render_renders") {
        return;
    }
    let dir = out_dir("view_matches_render");
    let scene = format!("{}/scenes/cube.toml", env!("CARGO_MANIFEST_DIR"));
    let common = ["--width", "96", "--height", "72", "--frames", "4", "--bounces", "2", "--seed", "5"];
    let offline = dir.join("offline.png");
    let status = Command::new(STRAHL).arg("render").arg(&scene).args(common).arg("-o").arg(&offline).status().unwrap();
    assert!(status.success());

    let shot = dir.join("viewer.png");
    let mut args: Vec<&str> = vec![&scene];
    args.extend(common);
    args.extend(["--screenshot", shot.to_str().unwrap(), "--hold", "3"]);
    let mut viewer = Viewer::start(&args);
    viewer.expect("window 96x72", Duration::from_secs(20));
    viewer.expect("screenshot", Duration::from_secs(40));
    // While the viewer holds the finished image, the X server's copy of the window.
    let window = dir.join("window.png");
    let have_import = tool("import") && tool("xdotool");
    if have_import {
        let id = window_id();
        let status = Command::new("import").args(["-window", &id]).arg(&window).status().unwrap();
        assert!(status.success(), "import -window failed");
    }
    let lines = viewer.finish(Duration::from_secs(20));
    validation_clean(&lines);

    let reference = rgb(&offline);
    let mean_level = reference.as_raw().iter().map(|&v| v as f64).sum::<f64>() / reference.as_raw().len() as f64;
    assert!(mean_level > 10.0, "the offline render is black (mean level {mean_level})");
    let presented = rgb(&shot);
    let (worst, mean) = difference(&presented, &reference);
    assert!(worst <= 2 && mean < 0.05, "viewer screenshot vs strahl render: worst {worst} levels, mean {mean}");
    if have_import {
        let (worst, mean) = difference(&rgb(&window), &reference);
        assert!(worst <= 2 && mean < 0.05, "X window contents vs strahl render: worst {worst} levels, mean {mean}");
    } else {
        eprintln!("no import/xdotool: the X server's copy of the window was not checked");
    }
}

#[test]
fn viewer_responds_to_keys_resizes_and_exits() {
    if !display_and_xdotool_or_skip("viewer_responds_to_keys_resizes_and_exits") {
        return;
    }
    let scene = format!("{}/scenes/cube.toml", env!("CARGO_MANIFEST_DIR"));
    let mut viewer = Viewer::start(&[&scene, "--width", "64", "--height", "48", "--bounces", "1"]);
    viewer.expect("window 64x48", Duration::from_secs(20));
    let id = window_id();
    xdotool(&["windowfocus", "--sync", &id]);
    xdotool(&["key", "2"]);
    viewer.expect("accel faces", Duration::from_secs(10));
    xdotool(&["key", "bracketright"]);
    viewer.expect("bounces 2", Duration::from_secs(10));
    xdotool(&["key", "f"]);
    viewer.expect("effects all", Duration::from_secs(10));
    xdotool(&["key", "w"]);
    viewer.expect("camera moved", Duration::from_secs(10));
    xdotool(&["windowsize", &id, "80", "60"]);
    viewer.expect("resized to 80x60", Duration::from_secs(20));
    // Minimised (on X11: unmapped, as a window manager iconifies) and restored, the viewer
    // keeps going: it still takes keys and renders (the title readout below comes after this).
    xdotool(&["windowunmap", "--sync", &id]);
    std::thread::sleep(Duration::from_millis(500));
    xdotool(&["windowmap", "--sync", &id]);
    xdotool(&["windowfocus", "--sync", &id]);
    xdotool(&["key", "bracketright"]);
    viewer.expect("bounces 3", Duration::from_secs(10));
    // The title bar carries the live readout.
    std::thread::sleep(Duration::from_millis(1500));
    let title = Command::new("xdotool").args(["getwindowname", &id]).output().unwrap();
    let title = String::from_utf8_lossy(&title.stdout).to_string();
    assert!(title.contains("ms/frame") && title.contains("Mrays/s") && title.contains("faces"), "title: {title}");
    xdotool(&["key", "Escape"]);
    let lines = viewer.finish(Duration::from_secs(20));
    validation_clean(&lines);
    let layer = ["/usr/share/vulkan/explicit_layer.d/VkLayer_khronos_validation.json", "/etc/vulkan/explicit_layer.d/VkLayer_khronos_validation.json"]
        .iter()
        .any(|p| Path::new(p).exists());
    if layer {
        assert!(lines.iter().any(|l| l.contains("validation errors")), "the viewer ran without the validation layer: {lines:?}");
    }
}

#[test]
fn viewer_switches_ray_assignment_live_and_still_matches_render() {
    if !display_and_xdotool_or_skip("viewer_switches_ray_assignment_live_and_still_matches_render") {
        return;
    }
    let dir = out_dir("view_assignment");
    let scene = format!("{}/scenes/cube.toml", env!("CARGO_MANIFEST_DIR"));
    let common = ["--width", "96", "--height", "72", "--frames", "4", "--bounces", "2", "--seed", "5"];
    let offline = dir.join("offline.png");
    let status = Command::new(STRAHL).arg("render").arg(&scene).args(common).arg("-o").arg(&offline).status().unwrap();
    assert!(status.success());
    let reference = rgb(&offline);

    // A long hold: each switch restarts the accumulation and the viewer writes the screenshot
    // again once it has converged; Escape ends the run.
    let shot = dir.join("viewer.png");
    let mut args: Vec<&str> = vec![&scene];
    args.extend(common);
    args.extend(["--screenshot", shot.to_str().unwrap(), "--hold", "300"]);
    let mut viewer = Viewer::start(&args);
    viewer.expect("window 96x72", Duration::from_secs(20));
    viewer.expect("screenshot", Duration::from_secs(60));
    let id = window_id();
    xdotool(&["windowfocus", "--sync", &id]);
    let title = |id: &str| {
        let out = Command::new("xdotool").args(["getwindowname", id]).output().unwrap();
        String::from_utf8_lossy(&out.stdout).trim().to_string()
    };
    std::thread::sleep(Duration::from_millis(1500));
    assert!(title(&id).contains("| assign tiles |"), "title: {}", title(&id));

    // O: tiles -> bounce (global sort); then bitpath, morton, and L for morton's local sort.
    let steps: [(&[&str], &str); 2] = [(&["o"], "assign bounce global"), (&["o", "o", "l"], "assign morton local")];
    for (keys, shown) in steps {
        for key in keys {
            xdotool(&["key", key]);
        }
        viewer.expect(shown, Duration::from_secs(20));
        // The first screenshot after the last switch is of the reassigned accumulation.
        viewer.expect("screenshot", Duration::from_secs(90));
        let (worst, mean) = difference(&rgb(&shot), &reference);
        eprintln!("{shown}: viewer screenshot vs strahl render: worst {worst} levels, mean {mean}");
        assert!(worst <= 2 && mean < 0.05, "{shown}: viewer screenshot vs strahl render: worst {worst} levels, mean {mean}");
        // The readout is refreshed every half second while the viewer holds the image.
        std::thread::sleep(Duration::from_millis(1500));
        let t = title(&id);
        assert!(t.contains(&format!("| {shown} |")) && t.contains("ms/frame") && t.contains("Mrays/s"), "{shown}: title: {t}");
    }
    xdotool(&["key", "Escape"]);
    let lines = viewer.finish(Duration::from_secs(20));
    assert!(lines.iter().any(|l| l.contains("assign bitpath global")), "the second O press was lost: {lines:?}");
    if let Some(line) = lines.iter().find(|l| l.contains("validation errors")) {
        eprintln!("{line}");
    }
    validation_clean(&lines);
    let layer = ["/usr/share/vulkan/explicit_layer.d/VkLayer_khronos_validation.json", "/etc/vulkan/explicit_layer.d/VkLayer_khronos_validation.json"]
        .iter()
        .any(|p| Path::new(p).exists());
    if layer {
        assert!(lines.iter().any(|l| l.contains("validation errors")), "the viewer ran without the validation layer: {lines:?}");
    }
}
