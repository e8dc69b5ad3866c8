//! `strahl profile`: every pass of every frame is timed (a parsable Chrome trace, nested and
//! ordered, pass times within their frame and the frames within the renderer's own timestamps),
//! the pipeline statistics count exactly the invocations the render dispatch launches, shader
//! statistics are reported or their absence said, and the command writes its files or fails
//! with one error line.

mod common;


use serde_json::Value;
use strahl::bih::BihParams;
use strahl::profile::Profiler;
use strahl::render::sort::SortScope;
use strahl::render::{Accel, Assign, NodeMemory, RenderSettings, Renderer, SceneData};
use strahl::scene::Scene;

/// Invocations the render kernel launches per frame: whole workgroups of `tile` invocations,
/// in a 2-D grid of tiles for `Tiles`, else one row of tile-sized groups over the pixels (the
/// dispatch of `Renderer::record_frame`, see glsl/render.comp).
fn launched_per_frame(s: &RenderSettings, assign: Assign) -> u64 {
    let (tx, ty) = s.tile;
    let groups = if assign == Assign::Tiles {
        s.width.div_ceil(tx) as u64 * s.height.div_ceil(ty) as u64
    } else {
        (s.width * s.height).div_ceil(tx * ty) as u64
    };
    groups * (tx * ty) as u64
}

struct Event {
    name: String,
    ts: f64,
    dur: f64,
    args: Value,
}

impl Event {
    fn end(&self) -> f64 {
        self.ts + self.dur
    }
    fn contains(&self, other: &Event) -> bool {
        // The trace has ns resolution; 1 ns of slack absorbs float formatting.
        other.ts >= self.ts - 1e-3 && other.end() <= self.end() + 1e-3
    }
}

/// Parses a trace as Perfetto would read it and returns the complete events of process `pid`.
fn complete_events(text: &str, pid: u64) -> Vec<Event> {
    let trace: Value = serde_json::from_str(text).expect("the trace is JSON");
    let events = trace["traceEvents"].as_array().expect("a traceEvents array");
    let mut out = Vec::new();
    for e in events {
        let ph = e["ph"].as_str().expect("every event has a phase");
        assert!(ph == "X" || ph == "M", "only complete and metadata events: {e}");
        assert!(e["pid"].is_u64() && e["tid"].is_u64(), "pid and tid: {e}");
        if ph != "X" || e["pid"].as_u64() != Some(pid) {
            continue;
        }
        let (ts, dur) = (e["ts"].as_f64().expect("ts"), e["dur"].as_f64().expect("dur"));
        assert!(ts >= 0.0 && dur >= 0.0, "non-negative times: {e}");
        out.push(Event { name: e["name"].as_str().expect("a name").to_string(), ts, dur, args: e["args"].clone() });
    }
    out
}

fn profile_render(assign: Assign) {
    let ctx = common::context();
    let scene = Scene::load(common::scene_file("spheres5").as_ref()).unwrap();
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    // Not a multiple of the 8 × 8 tile either way, so whole-workgroup rounding shows.
    let settings = RenderSettings {
        width: 20, height: 12, frames: 3, bounces: 2, seed: 1, accel: Accel::Bih, nodes: NodeMemory::Storage,
        camera: scene.camera(None).unwrap(), tile: (8, 8),
    };
    let mut renderer = Renderer::new(&ctx, data).unwrap();
    renderer.set_assignment(assign, SortScope::Global);
    let profiler = Profiler::attach(&ctx).unwrap();
    assert!(matches!(Profiler::attach(&ctx), Err(strahl::Error::Invalid(_))), "one profiler per context");
    let begin = profiler.now_us();
    let (_, stats) = renderer.render(&settings, |_| {}).unwrap();
    let wall_us = profiler.now_us() - begin;
    let profile = profiler.finish();
    let text = serde_json::to_string(&profile.trace_json(serde_json::json!({"test": true}))).unwrap();
    let gpu = complete_events(&text, 1);
    assert_eq!(gpu.len(), profile.passes.len());

    // In order, and every pass inside the scope that encloses it.
    for w in gpu.windows(2) {
        assert!(w[0].ts <= w[1].ts + 1e-3, "ordered: {} at {} before {} at {}", w[0].name, w[0].ts, w[1].name, w[1].ts);
    }
    for e in &gpu {
        if let Some(p) = e.args["parent"].as_u64() {
            let parent = &gpu[p as usize];
            assert!(parent.contains(e), "{} [{}, {}] within {} [{}, {}]", e.name, e.ts, e.end(), parent.name, parent.ts, parent.end());
        }
    }
    // The submission of the frames, one scope per frame, one complete event per pass per frame.
    let frame_passes: &[&str] = if assign == Assign::Tiles { &["render"] } else { &["render", "assignment sort (bitpath)"] };
    let mut frames_us = 0.0;
    let mut previous_end = f64::NEG_INFINITY;
    for f in 0..settings.frames {
        let frame: Vec<&Event> = gpu.iter().filter(|e| e.name == format!("frame {f}")).collect();
        assert_eq!(frame.len(), 1, "one scope for frame {f}");
        let frame = frame[0];
        assert!(frame.ts >= previous_end - 1e-3, "frame {f} starts after frame {} ends", f as i64 - 1);
        previous_end = frame.end();
        frames_us += frame.dur;
        let children: Vec<&Event> = gpu.iter().filter(|e| e.args["parent"].as_u64() == frame.args["index"].as_u64()).collect();
        let names: Vec<&str> = children.iter().map(|e| e.name.as_str()).collect();
        assert_eq!(names, frame_passes, "frame {f}'s passes, in order");
        for c in &children {
            assert_eq!(c.args["frame"].as_u64(), Some(f as u64));
            assert!(frame.contains(c));
        }
        let sum: f64 = children.iter().map(|e| e.dur).sum();
        assert!(sum <= frame.dur + 1e-3, "frame {f}: passes {sum} µs within the frame's {} µs", frame.dur);
    }
    // Every scope's children within it in sum too (the sort's digit passes and kernels included).
    for (i, e) in gpu.iter().enumerate() {
        let sum: f64 = gpu.iter().filter(|c| c.args["parent"].as_u64() == Some(i as u64)).map(|c| c.dur).sum();
        assert!(sum <= e.dur + 1e-3 * 8.0, "{}: children {sum} µs within {} µs", e.name, e.dur);
    }
    // The frames lie within the renderer's own timestamps (a second, independent query pool),
    // and all GPU time within the host's wall time of the render.
    let renderer_us = stats.gpu_seconds.expect("lavapipe has timestamps") * 1e6;
    assert!(frames_us <= renderer_us + 1e-3, "frames {frames_us} µs within the renderer's {renderer_us} µs");
    assert!(profile.gpu_us() <= wall_us, "GPU {} µs within the host's {wall_us} µs", profile.gpu_us());
    let host = complete_events(&text, 0);
    assert_eq!(host.iter().filter(|e| e.args["submission"].is_u64()).count() as u32, profile.submissions);
    if assign != Assign::Tiles {
        assert!(gpu.iter().any(|e| e.name == "histogram") && gpu.iter().any(|e| e.name == "scatter"), "the sort's kernels are passes");
    }

    // Pipeline statistics: exactly the invocations the render dispatches launched.
    if ctx.pipeline_statistics_enabled() {
        let counted: u64 = gpu.iter().filter(|e| e.name == "render").map(|e| e.args["compute_shader_invocations"].as_u64().expect("a count")).sum();
        let launched = launched_per_frame(&settings, assign) * settings.frames as u64;
        eprintln!("{assign:?}: {counted} render invocations counted, {launched} launched ({} pixels × {} frames)", settings.width * settings.height, settings.frames);
        assert_eq!(counted, launched);
        // Inclusive counts: a frame's count is its passes' counts.
        for f in gpu.iter().filter(|e| e.name.starts_with("frame ")) {
            let own: u64 = gpu.iter().filter(|c| c.args["parent"] == f.args["index"]).map(|c| c.args["compute_shader_invocations"].as_u64().unwrap()).sum();
            assert_eq!(f.args["compute_shader_invocations"].as_u64(), Some(own), "{}", f.name);
        }
        // Transfers launch no shader.
        for e in gpu.iter().filter(|e| e.name.starts_with("upload") || e.name.starts_with("download")) {
            assert_eq!(e.args["compute_shader_invocations"].as_u64(), Some(0), "{}", e.name);
        }
    } else {
        eprintln!("skipping the invocation count: {} lacks pipelineStatisticsQuery", ctx.info.name);
    }

    // Shader statistics: every pipeline's, or one line saying the driver has none.
    assert!(profile.pipelines.iter().any(|p| p.pipeline.starts_with("render")), "the render pipeline was reported");
    if ctx.executable_properties_enabled() {
        for p in &profile.pipelines {
            let executables = p.executables.as_ref().unwrap_or_else(|| panic!("statistics of {}", p.pipeline));
            assert!(executables.iter().any(|e| !e.statistics.is_empty()), "{} has statistics", p.pipeline);
        }
    } else {
        let md = profile.shader_statistics_markdown();
        assert_eq!(md.trim().lines().count(), 1, "{md}");
        assert!(md.contains("does not offer VK_KHR_pipeline_executable_properties"), "{md}");
    }
    drop(renderer);
    common::assert_validation_clean(&ctx);
}

#[test]
fn every_pass_of_every_frame_is_timed_and_counted_with_tile_assignment() {
    profile_render(Assign::Tiles);
}

#[test]
fn every_pass_of_every_frame_is_timed_and_counted_with_a_sorting_assignment() {
    profile_render(Assign::Bitpath);
}

#[test]
fn a_render_after_the_profiler_detaches_is_not_profiled_and_stays_validation_clean() {
    let ctx = common::context();
    let scene = Scene::load(common::scene_file("cube").as_ref()).unwrap();
    let settings = RenderSettings {
        width: 8, height: 8, frames: 1, bounces: 1, seed: 0, accel: Accel::Bih, nodes: NodeMemory::Storage,
        camera: scene.camera(None).unwrap(), tile: (8, 8),
    };
    let mut renderer = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    {
        // Dropped unfinished: detaches and frees its pools.
        let _profiler = Profiler::attach(&ctx).unwrap();
        renderer.render(&settings, |_| {}).unwrap();
    }
    let profiler = Profiler::attach(&ctx).unwrap();
    let profile = profiler.finish();
    renderer.render(&settings, |_| {}).unwrap();
    assert!(profile.passes.is_empty() && profile.submissions == 0);
    drop(renderer);
    common::assert_validation_clean(&ctx);
}

#[test]
fn the_command_writes_a_trace_and_a_summary() {
    let dir = common::temp_dir("cli");
    let out = common::strahl(&["profile", &common::scene_file("spheres5"), "--out", dir.to_str().unwrap(), "--width", "16", "--height", "12", "--frames", "2", "--bounces", "1"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let trace = std::fs::read_to_string(dir.join("trace.json")).expect("trace.json");
    let gpu = complete_events(&trace, 1);
    assert_eq!(gpu.iter().filter(|e| e.name == "render").count(), 2, "one render pass per frame");
    let md = std::fs::read_to_string(dir.join("profile.md")).expect("profile.md");
    assert!(md.contains("## Passes") && md.contains("| · · render |"), "{md}");
    assert!(md.contains("## Shader statistics"), "{md}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("## Passes"), "the summary is printed too: {stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_scene_is_one_error_line_and_no_output() {
    let dir = common::temp_dir("missing");
    let out = common::strahl(&["profile", "/nonexistent/scene.toml", "--out", dir.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(lines[0].starts_with("strahl: error:") && lines[0].contains("/nonexistent/scene.toml"), "{stderr}");
    assert!(!dir.exists(), "nothing written");
}

#[test]
fn a_lost_device_error_is_one_line_naming_the_pass() {
    let e = strahl::Error::DeviceLost { pass: "render frames > frame 2 > render".into(), detail: " (VK_NV_device_diagnostic_checkpoints)".into() };
    let text = e.to_string();
    assert!(text.contains("device lost") && text.contains("'render frames > frame 2 > render'"), "{text}");
    assert_eq!(text.lines().count(), 1);
}
