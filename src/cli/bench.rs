//! `strahl bench`: the seed's table (with `--trace`, trace-only throughput; with `--sweep`, the
//! BIH depth, leaf-size and scene-size sweeps).

use std::path::PathBuf;

use strahl::bench::sweep::{SweepKind, SweepOptions};
use strahl::bench::{self, BenchOptions};
use strahl::gpu::{Context, ContextOptions};
use strahl::render::Accel;

/// `--trace-schedule`'s values (`strahl::render::TraceSchedule` with `--trace-refill`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum TraceScheduleArg {
    /// One ray per invocation.
    Grid,
    /// Persistent lanes refilled from a ray queue.
    Persistent,
    /// Per batch: persistent lanes where its rays are long, the grid elsewhere.
    Auto,
}

/// `--robustness`'s values (`strahl::robust::Robustness`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum RobustnessArg {
    /// Every robustness knob on (the default): watertight test with its f64 decision, slab margins, error-bound offsets.
    Robust,
    /// Every knob on but the f64 decision: a t within its f32 error bound is a miss (pbrt-v4's
    /// answer), as on a device without shaderFloat64.
    F32,
    /// Every knob off: Möller–Trumbore, no margins, a fixed offset, no non-finite check.
    Fast,
}

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Folder for bench.json, bench.csv, bench.md and bench.png (or trace.*, or sweep*).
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
    /// Only these of the seed's setups (numbers 1-7, e.g. `1,5`; default all seven).
    #[arg(long, value_delimiter = ',', conflicts_with_all = ["trace", "strategies", "effects", "sweep"])]
    setups: Vec<u32>,
    /// Where the seed scenes are.
    #[arg(long, default_value = "scenes")]
    scene_dir: PathBuf,
    /// Also bench (with --trace: trace; with --sweep depth, leaf or split: sweep) generated
    /// scenes after the scene files: the `base` room with a cloud of N random triangles (a third
    /// glass, a sixth mirror), named room+N, for each N given (e.g. 1000000).
    #[arg(long, value_delimiter = ',')]
    generated: Vec<u32>,
    /// Skip linear-scan setups above this many triangles (0: never).
    #[arg(long)]
    linear_limit: Option<u64>,
    /// Frames per render for the face-scanning setups (linear, objects); scaled to 200.
    #[arg(long)]
    slow_frames: Option<u32>,
    /// Trace-only throughput of camera, diffuse and AO ray batches instead of the seed table.
    #[arg(long)]
    trace: bool,
    /// Every ray-assignment strategy with the full BIH, instead of the seed's seven setups
    /// (with divergence counters: SIMD utilisation and node visits per ray).
    #[arg(long)]
    strategies: bool,
    /// Execution models --strategies measures: `mega`, `wavefront` (per-bounce passes over ray
    /// queues), or both (the default). The seed table runs the megakernel.
    #[arg(long, value_enum, requires = "strategies")]
    kernel: Option<strahl::render::ExecutionModel>,
    /// Also run each setup once with the divergence counters compiled in (untimed).
    #[arg(long)]
    divergence: bool,
    /// Specialised against über-kernel ms/frame (issue 5) for the seed scenes, a point-lit
    /// `base` and the ../shared/models files found (or the --scenes given), instead of the seed table.
    #[arg(long, conflicts_with_all = ["trace", "strategies"])]
    effects: bool,
    /// Where --effects looks for glTF sample models.
    #[arg(long, default_value = "../shared/models")]
    models_dir: PathBuf,
    /// The BIH of the seed table, --strategies and --trace (--effects builds the default one);
    /// in --sweep, --bih-depth is the leaf and split sweeps' max depth, --leaf-size the depth
    /// and split sweeps' leaf size, --bih-split the depth and leaf sweeps' heuristic.
    #[command(flatten)]
    bih: super::BihArgs,
    /// Hierarchy for --trace.
    #[arg(long, value_enum, default_value_t = Accel::Bih)]
    accel: Accel,
    /// Whose traversal --trace measures: strahl's (`bih`, with --accel), the driver's ray
    /// tracing pipeline (`rtpipeline`: VK_KHR_acceleration_structure + VK_KHR_ray_tracing_pipeline),
    /// or `both` on the same rays, with the ratio and a cross-check of their hits.
    #[arg(long, value_enum, default_value_t = bench::trace::Backend::Bih)]
    backend: bench::trace::Backend,
    /// How --trace's kernel hands rays to invocations: `grid` (one ray each), `persistent`
    /// (lanes take the next ray from a queue when theirs is done: Aila & Laine 2009; the same
    /// hits and work; full BIH only, others run the grid) or `auto` (persistent lanes for a
    /// batch whose sampled subgroups average at least 40 work per ray with a lane balance below
    /// 0.5, the grid otherwise; each row of trace.json names the one that ran).
    #[arg(long, value_enum, default_value_t = TraceScheduleArg::Auto, requires = "trace")]
    trace_schedule: TraceScheduleArg,
    /// With --trace-schedule persistent or auto: a subgroup refills once this many of its lanes are idle
    /// (1: at once; the subgroup size: only when all are; the default, 8, was the fastest of 1,
    /// 8, 16 and 32 on the NVIDIA H200's 1M room: docs/results/h200-persistent).
    #[arg(long, default_value_t = strahl::render::DEFAULT_TRACE_REFILL, value_parser = clap::value_parser!(u32).range(1..))]
    trace_refill: u32,
    /// The order of --trace's camera rays (and so of the secondary batches made from their
    /// hits): `rows` (scanlines) or `tiles` (8×8 pixel tiles, the renderer's camera order). Both
    /// backends trace the same buffer.
    #[arg(long, value_enum, default_value_t = bench::trace::RayOrder::Rows, requires = "trace")]
    ray_order: bench::trace::RayOrder,
    /// strahl's robustness knobs for --trace: `robust` (every one on, the default), `f32` (all
    /// but the f64 decision) or `fast` (every one off), to show what the robust tests cost
    /// against the driver on the same rays.
    #[arg(long, value_enum, default_value_t = RobustnessArg::Robust, requires = "trace")]
    robustness: RobustnessArg,
    #[arg(long)]
    device: Option<usize>,
    /// Sweeps instead of the seed table: BIH max depth 1..N, leaf size and split heuristic per
    /// scene (ms/frame), and scene size 10..2M generated triangles, BIH against linear scan
    /// (trace-only time per ray). Without a value: all four.
    #[arg(long, value_enum, num_args = 0..=1, default_missing_value = "all", conflicts_with_all = ["trace", "strategies", "effects"])]
    sweep: Option<SweepKind>,
    /// Depth sweep: max depths 1..=N (default 24; --quick 16).
    #[arg(long)]
    max_depth: Option<u32>,
    /// Leaf sweep: the leaf sizes (default 1,2,4,8,16).
    #[arg(long, value_delimiter = ',')]
    leaf_sizes: Vec<u32>,
    /// Size sweep: the triangle counts (default 10,30,100,...,1000000,2000000).
    #[arg(long, value_delimiter = ',')]
    sizes: Vec<u32>,
    /// Size sweep: camera rays per batch, as a square grid (default 1048576; --quick 4096).
    #[arg(long)]
    rays: Option<u32>,
    /// Size sweep: stop the linear series after a point whose batches take longer than this
    /// many ms (default 10000; --quick 4000).
    #[arg(long)]
    linear_cap_ms: Option<f64>,
    /// Size sweep: seed of the generated scenes.
    #[arg(long)]
    size_seed: Option<u64>,
}

impl BenchArgs {
    /// The size, frames, bounces, repeats and warm-up given on the command line, over a preset's.
    fn override_measurement(&self, m: &mut bench::Measurement) {
        m.width = self.width.unwrap_or(m.width);
        m.height = self.height.unwrap_or(m.height);
        m.frames = self.frames.unwrap_or(m.frames);
        m.bounces = self.bounces.unwrap_or(m.bounces);
        m.repeats = self.repeats.unwrap_or(m.repeats);
        m.warmup_frames = self.warmup.unwrap_or(m.warmup_frames);
    }
}

pub fn run(a: BenchArgs) -> Result<(), strahl::Error> {
    // Generated scenes too big for any device are refused before anything else runs.
    for &n in a.generated.iter().chain(&a.sizes) {
        strahl::scene::shapes::check_random_count(n)?;
    }
    let mut o = if a.quick { BenchOptions::quick(&a.scene_dir) } else { BenchOptions::gpu(&a.scene_dir) };
    a.override_measurement(&mut o.measure);
    o.linear_triangle_limit = a.linear_limit.unwrap_or(o.linear_triangle_limit);
    o.slow_frames = a.slow_frames.unwrap_or(o.slow_frames);
    o.divergence = a.divergence || a.strategies;
    o.bih = a.bih.params();
    o.generated = a.generated.clone();
    if !a.scenes.is_empty() {
        o.scenes = a.scenes.clone();
    }
    for s in &o.scenes {
        if !s.exists() {
            return Err(strahl::Error::Invalid(format!("{}: no such scene (use --scene-dir or --scenes)", s.display())));
        }
    }
    let command = super::command_line();
    if let Some(kind) = a.sweep {
        return sweep(&a, kind, &command);
    }
    if a.backend != bench::trace::Backend::Bih && !a.trace {
        return Err(strahl::Error::Invalid("--backend applies to --trace only".into()));
    }
    let ctx = if a.trace && a.backend.driver() {
        // Only this run asks for the driver's ray tracing (and device-address memory).
        let features = strahl::gpu::context::ContextFeatures { ray_tracing: true };
        Context::with_features(&ContextOptions { device_index: a.device, validation: false }, &Default::default(), &features)?
    } else {
        Context::new(&ContextOptions { device_index: a.device, validation: false })?
    };
    if a.trace && a.backend.driver() {
        if let Some(why) = strahl::rtpipeline::unsupported(&ctx) {
            if a.backend == bench::trace::Backend::Rtpipeline {
                return Err(strahl::Error::NoDevice(format!("{why} (`--backend bih` traces with strahl's own traversal alone)")));
            }
            eprintln!("skipped --backend rtpipeline (strahl's traversal still runs): {why}");
        }
    }
    let bar = progress_bar();
    if a.trace {
        let sources = o.sources();
        let schedule = match a.trace_schedule {
            TraceScheduleArg::Grid => strahl::render::TraceSchedule::Grid,
            TraceScheduleArg::Persistent => strahl::render::TraceSchedule::Persistent { refill: a.trace_refill },
            TraceScheduleArg::Auto => strahl::render::TraceSchedule::Auto { refill: a.trace_refill },
        };
        bar.set_length(sources.len() as u64);
        let settings = bench::trace::TraceSettings { width: o.measure.width, height: o.measure.height, repeats: o.measure.repeats, backend: a.backend, bih: o.bih, schedule, ray_order: a.ray_order, robustness: match a.robustness {
            RobustnessArg::Robust => strahl::robust::Robustness::default(),
            RobustnessArg::F32 => strahl::robust::Robustness { f64_fallback: false, ..Default::default() },
            RobustnessArg::Fast => strahl::robust::Robustness::fast(),
        } };
        let report = bench::trace::run(&ctx, &sources, &settings, a.accel, |name| {
            bar.set_message(name.to_string());
            bar.inc(1);
        })?;
        let written = report.write(&a.out, &bench::Provenance::of(&ctx), settings, &command)?;
        finish(&bar, written, &bench::trace::report_markdown(&report));
        return Ok(());
    }
    if a.effects {
        let scenes = if a.scenes.is_empty() { bench::effects::default_scenes(&a.scene_dir, &a.models_dir)? } else { bench::effects::scenes_from_files(&a.scenes)? };
        let report = bench::effects::run(&ctx, &o.measure, &scenes, advance(&bar))?;
        finish(&bar, report.write(&a.out, &command)?, &report.markdown(&command));
        return Ok(());
    }
    let kernels = match a.kernel {
        Some(k) => vec![k],
        None => strahl::render::ExecutionModel::ALL.to_vec(),
    };
    let mut setups = if a.strategies { bench::strategy_setups(&kernels) } else { bench::seed_setups() };
    if !a.setups.is_empty() {
        if let Some(n) = a.setups.iter().find(|n| !(1..=7).contains(*n)) {
            return Err(strahl::Error::Invalid(format!("--setups: {n} is not one of the seed's setups 1-7")));
        }
        setups.retain(|s| a.setups.contains(&s.number));
    }
    let report = bench::run(&ctx, &o, &setups, advance(&bar))?;
    finish(&bar, report.write(&a.out, &command)?, &report.markdown(&command));
    Ok(())
}

fn progress_bar() -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(1);
    bar.set_style(indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {msg} ({elapsed})").unwrap());
    bar
}

/// The `progress(done, total, what)` callback of a benchmark run, moving `bar`.
fn advance(bar: &indicatif::ProgressBar) -> impl FnMut(usize, usize, &str) + '_ {
    move |done, total, what| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        bar.set_message(what.to_string());
    }
}

/// Clears the bar, prints a finished report's Markdown and lists the files it wrote.
fn finish(bar: &indicatif::ProgressBar, written: Vec<PathBuf>, markdown: &str) {
    bar.finish_and_clear();
    print!("{markdown}");
    for w in written {
        eprintln!("wrote {}", w.display());
    }
}

/// `strahl bench --sweep`: the options above over the sweep's defaults, then the report.
fn sweep(a: &BenchArgs, kind: SweepKind, command: &str) -> Result<(), strahl::Error> {
    let mut o = if a.quick { SweepOptions::quick(&a.scene_dir, kind) } else { SweepOptions::gpu(&a.scene_dir, kind) };
    a.override_measurement(&mut o.measure);
    if let Some(n) = a.max_depth {
        o.depths = (1..=n).collect();
    }
    o.bih = a.bih.params();
    if !a.leaf_sizes.is_empty() {
        o.leaf_sizes = a.leaf_sizes.clone();
    }
    if !a.sizes.is_empty() {
        o.sizes = a.sizes.clone();
    }
    o.size_rays = a.rays.unwrap_or(o.size_rays);
    o.linear_cap_ms = a.linear_cap_ms.unwrap_or(o.linear_cap_ms);
    o.size_seed = a.size_seed.unwrap_or(o.size_seed);
    if !a.scenes.is_empty() {
        o.scenes = a.scenes.clone();
    }
    if kind == SweepKind::Size && !a.generated.is_empty() {
        return Err(strahl::Error::Invalid("--generated applies to the depth, leaf and split sweeps; the size sweep's scenes are its --sizes".into()));
    }
    o.generated = a.generated.clone();
    if kind != SweepKind::Size {
        for s in &o.scenes {
            if !s.exists() {
                return Err(strahl::Error::Invalid(format!("{}: no such scene (use --scene-dir or --scenes)", s.display())));
            }
        }
    }
    let ctx = Context::new(&ContextOptions { device_index: a.device, validation: false })?;
    let bar = progress_bar();
    let report = bench::sweep::run(&ctx, &o, command, advance(&bar), |partial| partial.write(&a.out).map(drop))?;
    finish(&bar, report.write(&a.out)?, &report.markdown());
    Ok(())
}
