//! `strahl profile SCENE --out DIR`: one render with every pass timed (GPU timestamps),
//! compute-shader invocations counted (pipeline statistics), shader statistics where the driver
//! reports them, a Chrome/Perfetto trace (`trace.json`) and a Markdown summary (`profile.md`).

use std::path::PathBuf;

use strahl::gpu::{Context, ContextOptions};
use strahl::profile::Profiler;
use strahl::render::{Renderer, SceneData};
use strahl::scene::Scene;

use super::options::RenderOptions;

#[derive(clap::Args)]
pub struct ProfileArgs {
    scene: PathBuf,
    /// Folder for trace.json (chrome://tracing, ui.perfetto.dev) and profile.md.
    #[arg(long, default_value = "profile")]
    out: PathBuf,
    #[command(flatten)]
    render: RenderOptions,
}

pub fn run(a: ProfileArgs) -> Result<(), strahl::Error> {
    let command = super::command_line();
    let scene = Scene::load(&a.scene)?;
    let settings = a.render.settings(&scene)?;
    let data = SceneData::build(&scene, &a.render.bih.params())?;
    std::fs::create_dir_all(&a.out).map_err(|source| strahl::Error::Io { path: a.out.clone(), source })?;
    let ctx = Context::new(&ContextOptions { device_index: a.render.device, validation: false })?;
    // No disk pipeline cache: the profiled render compiles its pipelines, as a first run does,
    // so every pipeline is reported to the profiler (and its shader statistics captured).
    let mut renderer = Renderer::new(&ctx, data)?;
    a.render.configure(&mut renderer)?;

    let profiler = Profiler::attach(&ctx)?;
    let begin = profiler.now_us();
    let (image, stats) = renderer.render(&settings, |_| {})?;
    let end = profiler.now_us();
    profiler.host_span("Renderer::render", begin, end);
    let profile = profiler.finish();
    // The offline render resolves on the host (the average of the frames' sums, after the last
    // readback): the stretch between the last submission's end and the render's return.
    let last_submission_end = profile.host.iter().filter(|h| h.submission.is_some()).map(|h| h.start_us + h.duration_us).fold(begin, f64::max);

    let effects = renderer.effects().names().join(" ");
    let device_line = format!("{} ({:?}), driver {}", ctx.info.name, ctx.info.device_type, ctx.info.driver);
    let passes = profile.passes.len();
    let frame_scopes = profile.passes.iter().filter(|p| p.name.starts_with("frame ")).count();
    let render_invocations: Option<u64> = profile.passes.iter().filter(|p| p.name == "render" && p.frame.is_some()).map(|p| p.invocations).sum();
    let statistics_line = if profile.pipeline_statistics {
        format!("pipeline statistics (compute-shader invocations): on; render kernel {} invocations in {} frames", render_invocations.unwrap_or(0), settings.frames)
    } else {
        format!("pipeline statistics: {} lacks pipelineStatisticsQuery, so no invocation counts", ctx.info.name)
    };
    let checkpoints = if ctx.checkpoints_enabled() { "VK_NV_device_diagnostic_checkpoints on" } else { "no VK_NV_device_diagnostic_checkpoints: a lost device names the submission in flight" };
    let clock = "in trace.json each submission's GPU scopes start at its vkQueueSubmit on the host clock (durations are GPU time)";
    let ms = |us: f64| us * 1e-3;
    let renderer_line = match (stats.gpu_seconds, stats.render_gpu_seconds, stats.sort_gpu_seconds) {
        (Some(g), Some(r), Some(so)) => format!("the renderer's own frame timestamps: {:.3} ms (render {:.3} ms, sort {:.3} ms)", g * 1e3, r * 1e3, so * 1e3),
        _ => "the renderer's own frame timestamps: none".into(),
    };
    let mut md = format!(
        "# strahl profile\n\n\
         - date: {date}\n- device: {device_line}\n- command: `{command}`\n- git revision: {git}\n\
         - scene {scene}: {w}×{h}, {frames} frames, {bounces} bounces, accel {accel}, assign {assign}, effects {effects}\n\
         - timestamps: period {period} ns, {bits} valid bits; {passes} pass scopes in {subs} submissions ({frame_scopes} frames){untimed}\n\
         - {statistics_line}\n- {checkpoints}\n- {clock}\n\
         - GPU time of all submissions {gpu:.3} ms; host wall time of `Renderer::render` {wall:.3} ms, of which resolve on the host after the last readback {resolve:.3} ms\n\
         - {renderer_line}; rays {rays}\n\n\
         ## Passes\n\nGPU time between each label's two timestamps; invocations include nested passes.\n\n{table}\n\
         ## Shader statistics\n\n{shader}\n\
         Open `trace.json` in <https://ui.perfetto.dev> (Open trace file) or chrome://tracing: process \"GPU\" holds the passes, nested; process \"host\" one span per submission.\n",
        date = strahl::bench::utc_now(),
        git = strahl::bench::GIT_REVISION,
        scene = a.scene.display(),
        w = settings.width,
        h = settings.height,
        frames = settings.frames,
        bounces = settings.bounces,
        accel = a.render.accel.name(),
        assign = a.render.assign.name(),
        period = ctx.info.timestamp_period_ns,
        bits = ctx.info.timestamp_valid_bits,
        subs = profile.submissions,
        untimed = if profile.untimed > 0 { format!("; {} scopes untimed (query pools full)", profile.untimed) } else { String::new() },
        gpu = ms(profile.gpu_us()),
        wall = ms(end - begin),
        resolve = ms(end - last_submission_end),
        rays = stats.rays.total(),
        table = profile.markdown_table(),
        shader = profile.shader_statistics_markdown(),
    );
    if !profile.pipelines.is_empty() {
        md += "\nPipelines compiled during the profile: ";
        md += &profile.pipelines.iter().map(|p| format!("`{}`", p.pipeline)).collect::<Vec<_>>().join(", ");
        md += "\n";
    }
    let mut other = serde_json::json!({
        "device": ctx.info.name, "driver": ctx.info.driver, "command": command, "date_utc": strahl::bench::utc_now(),
        "git_revision": strahl::bench::GIT_REVISION, "width": settings.width, "height": settings.height, "frames": settings.frames,
        "bounces": settings.bounces, "tile": [settings.tile.0, settings.tile.1], "accel": a.render.accel.name(), "assign": a.render.assign.name(),
        "timestamp_period_ns": ctx.info.timestamp_period_ns, "timestamp_valid_bits": ctx.info.timestamp_valid_bits,
        "pipeline_statistics": profile.pipeline_statistics, "executable_properties": profile.executable_properties,
        "renderer_gpu_seconds": stats.gpu_seconds, "rays": stats.rays.total(),
    });
    // The image's mean, so two traces can be checked to be of the same render.
    let mean = image.mean();
    other["image_mean"] = serde_json::json!([mean.x, mean.y, mean.z]);
    let mut trace = profile.trace_json(other);
    // The host-side resolve as a span of its own, after the last submission.
    if let Some(events) = trace["traceEvents"].as_array_mut() {
        let round = |us: f64| (us * 1e3).round() / 1e3;
        events.push(serde_json::json!({"name": "resolve on the host (sums / frames)", "cat": "host", "ph": "X",
            "ts": round(last_submission_end), "dur": round(end) - round(last_submission_end), "pid": 0, "tid": 0, "args": {}}));
    }
    let trace_path = a.out.join("trace.json");
    let md_path = a.out.join("profile.md");
    strahl::render::image::write_atomically(&trace_path, serde_json::to_string_pretty(&trace).unwrap_or_default().as_bytes())?;
    strahl::render::image::write_atomically(&md_path, md.as_bytes())?;
    print!("{md}");
    eprintln!("wrote {} and {}", trace_path.display(), md_path.display());
    drop(renderer);
    Ok(())
}
