//! `strahl bench`: the seed's table (and with `--trace`, trace-only throughput).

use std::path::PathBuf;

use strahl::bench::{self, BenchOptions};
use strahl::gpu::{Context, ContextOptions};
use strahl::render::Accel;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Folder for bench.json, bench.csv, bench.md and bench.png (or trace.*).
    #[arg(long, default_value = "bench-results")]
    out: PathBuf,
    /// Small sizes that suit lavapipe: 64x48, 4 frames, 3 repeats.
    #[arg(long)]
    quick: bool,
    #[arg(long)]
    width: Option<u32>,
    #[arg(long)]
    height: Option<u32>,
    /// Frames per timed render (default 200, the seed's metric).
    #[arg(long)]
    frames: Option<u32>,
    #[arg(long)]
    bounces: Option<u32>,
    /// Timed repeats per measurement; the median is reported.
    #[arg(long)]
    repeats: Option<u32>,
    /// Untimed warm-up frames before each measurement.
    #[arg(long)]
    warmup: Option<u32>,
    /// Scene files (default: the eight seed scenes in --scene-dir).
    #[arg(long, num_args = 1..)]
    scenes: Vec<PathBuf>,
    /// Where the seed scenes are.
    #[arg(long, default_value = "scenes")]
    scene_dir: PathBuf,
    /// Skip linear-scan setups above this many triangles (0: never).
    #[arg(long)]
    linear_limit: Option<u64>,
    /// Frames per render for the face-scanning setups (linear, objects); scaled to 200.
    #[arg(long)]
    slow_frames: Option<u32>,
    /// Trace-only throughput of camera, diffuse and AO ray batches instead of the seed table.
    #[arg(long)]
    trace: bool,
    /// Every ray-assignment strategy with the full BIH, instead of the seed's seven setups.
    #[arg(long)]
    strategies: bool,
    /// Hierarchy for --trace.
    #[arg(long, value_enum, default_value_t = Accel::Bih)]
    accel: Accel,
    #[arg(long)]
    device: Option<usize>,
}

pub fn run(a: BenchArgs) -> Result<(), strahl::Error> {
    let mut o = if a.quick { BenchOptions::quick(&a.scene_dir) } else { BenchOptions::gpu(&a.scene_dir) };
    o.width = a.width.unwrap_or(o.width);
    o.height = a.height.unwrap_or(o.height);
    o.frames = a.frames.unwrap_or(o.frames);
    o.bounces = a.bounces.unwrap_or(o.bounces);
    o.repeats = a.repeats.unwrap_or(o.repeats);
    o.warmup_frames = a.warmup.unwrap_or(o.warmup_frames);
    o.linear_triangle_limit = a.linear_limit.unwrap_or(o.linear_triangle_limit);
    o.slow_frames = a.slow_frames.unwrap_or(o.slow_frames);
    if !a.scenes.is_empty() {
        o.scenes = a.scenes.clone();
    }
    for s in &o.scenes {
        if !s.exists() {
            return Err(strahl::Error::Invalid(format!("{}: no such scene (use --scene-dir or --scenes)", s.display())));
        }
    }
    let command = format!("strahl {}", std::env::args().skip(1).collect::<Vec<_>>().join(" "));
    let ctx = Context::new(&ContextOptions { device_index: a.device, validation: false })?;
    let bar = indicatif::ProgressBar::new(1);
    bar.set_style(indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {msg} ({elapsed})").unwrap());
    if a.trace {
        bar.set_length(o.scenes.len() as u64);
        let rows = bench::trace::run(&ctx, &o.scenes, o.width, o.height, o.repeats, a.accel, |name| {
            bar.set_message(name.to_string());
            bar.inc(1);
        })?;
        bar.finish_and_clear();
        std::fs::create_dir_all(&a.out).map_err(|source| strahl::Error::Io { path: a.out.clone(), source })?;
        let md = format!(
            "# strahl bench --trace\n\n{} (driver {}), {}, git {}.\n\n{}×{} rays per batch, median of {} timed dispatches after one warm-up.\n\nReproduce: `{command}`\n\n{}",
            ctx.info.name, ctx.info.driver, bench::utc_now(), bench::GIT_REVISION, o.width, o.height, o.repeats, bench::trace::markdown(&rows)
        );
        let json = serde_json::json!({ "device": ctx.info.name, "driver": ctx.info.driver, "git_revision": bench::GIT_REVISION, "date_utc": bench::utc_now(), "command": command, "rows": rows });
        strahl::render::image::write_atomically(&a.out.join("trace.md"), md.as_bytes())?;
        strahl::render::image::write_atomically(&a.out.join("trace.json"), serde_json::to_string_pretty(&json).unwrap().as_bytes())?;
        print!("{}", bench::trace::markdown(&rows));
        eprintln!("wrote {}/trace.md and trace.json", a.out.display());
        return Ok(());
    }
    let setups = if a.strategies { bench::strategy_setups() } else { bench::seed_setups() };
    let report = bench::run(&ctx, &o, &setups, |done, total, what| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        bar.set_message(what.to_string());
    })?;
    bar.finish_and_clear();
    let written = report.write(&a.out, &command)?;
    print!("{}", report.markdown(&command));
    for w in written {
        eprintln!("wrote {}", w.display());
    }
    Ok(())
}
