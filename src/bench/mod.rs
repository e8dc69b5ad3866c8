//! `strahl bench`: the seed's methodology (seconds to render 200 frames, every seed scene under
//! the seed's setups), with GPU timestamps, exact ray counts, warm-up and medians of repeats.
//!
//! `--sweep` (in [`sweep`]) sweeps BIH max depth, leaf size and scene size instead.
//!
//! Results go to a folder as JSON (machine-readable, with device, driver, settings and git
//! revision), CSV, a Markdown table and PNG charts.

pub mod effects;
pub mod generated;
pub mod sweep;
pub mod trace;

use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::bih::BihParams;
use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::render::sort::SortScope;
use crate::render::{Accel, Assign, Divergence, ExecutionModel, NodeMemory, RayTotals, RenderSettings, Renderer, SceneData};
use crate::scene::{Camera, Scene};

/// The git revision the binary was built from (`build.rs`), `-dirty` when the tree had changes.
pub const GIT_REVISION: &str = env!("STRAHL_GIT_REVISION");

/// One of the seed's setups: which hierarchy levels are traversed, and how rays are assigned
/// to invocations.
#[derive(Clone, Debug, Serialize)]
pub struct Setup {
    /// The seed's number (1-7), or 10 + strategy index for `--strategies`.
    pub number: u32,
    pub name: String,
    #[serde(serialize_with = "accel_name")]
    pub accel: Accel,
    pub assign: Assign,
    /// Megakernel or wavefront (`--kernel`; src/render/wavefront.rs).
    pub kernel: ExecutionModel,
}

fn accel_name<S: serde::Serializer>(a: &Accel, s: S) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_str(a.name())
}

/// The seed's seven setups: (1) BIH, no reassignment; (2) BIH, bit path; (3) BIH, bounce
/// count; (4) no BIH, bit path; (5) BIH over faces only, bit path; (6) BIH over objects only,
/// bit path; (7) a repeat of (2), which the seed lists twice: a run-to-run noise check.
pub fn seed_setups() -> Vec<Setup> {
    let s = |number, name: &str, accel, assign| Setup { number, name: name.into(), accel, assign, kernel: ExecutionModel::Mega };
    vec![
        s(1, "BIH, no reassignment", Accel::Bih, Assign::Tiles),
        s(2, "BIH, bit path", Accel::Bih, Assign::Bitpath),
        s(3, "BIH, bounce count", Accel::Bih, Assign::Bounce),
        s(4, "no BIH, bit path", Accel::Linear, Assign::Bitpath),
        s(5, "BIH over faces only, bit path", Accel::Faces, Assign::Bitpath),
        s(6, "BIH over objects only, bit path", Accel::Objects, Assign::Bitpath),
        s(7, "repeat of (2)", Accel::Bih, Assign::Bitpath),
    ]
}

/// Every assignment strategy with the full BIH (issue 3's table) in each of `kernels`: setups
/// 10 + i in the megakernel, 20 + i in the wavefront (the strategy then reorders the ray queue
/// between bounces instead of the pixels between frames).
pub fn strategy_setups(kernels: &[ExecutionModel]) -> Vec<Setup> {
    let mut setups = Vec::new();
    for &kernel in kernels {
        for (i, &a) in Assign::ALL.iter().enumerate() {
            let (number, name) = match kernel {
                ExecutionModel::Mega => (10 + i as u32, format!("BIH, {}", a.name())),
                ExecutionModel::Wavefront => (20 + i as u32, format!("wavefront, BIH, {}", a.name())),
            };
            setups.push(Setup { number, name, accel: Accel::Bih, assign: a, kernel });
        }
    }
    setups
}

pub const SEED_SCENES: [&str; 8] = ["base", "cube", "monkey", "spheres1", "spheres2", "spheres3", "spheres4", "spheres5"];

/// What every timed measurement renders and how often; the seed table, the sweeps and the
/// effects bench share it (flattened into their JSON).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Measurement {
    pub width: u32,
    pub height: u32,
    /// Frames per timed render (the seed's metric is seconds for 200 frames).
    pub frames: u32,
    pub bounces: u32,
    /// Timed renders per point; the median is reported.
    pub repeats: u32,
    /// Untimed frames rendered first (pipeline creation, caches, clocks).
    pub warmup_frames: u32,
}

impl Measurement {
    /// Frames and repeats of at least one: a median needs a timed render.
    pub fn check(&self) -> Result<()> {
        if self.frames == 0 || self.repeats == 0 {
            return Err(Error::Invalid("frames and repeats must be at least 1".into()));
        }
        Ok(())
    }

    /// The timed render: seed 0, nodes in storage memory, 8×8 tiles.
    pub fn render_settings(&self, camera: Camera, accel: Accel) -> RenderSettings {
        RenderSettings { width: self.width, height: self.height, frames: self.frames, bounces: self.bounces, seed: 0, accel, nodes: NodeMemory::Storage, camera, tile: (8, 8) }
    }
}

/// What a benchmark run does.
#[derive(Clone, Debug, Serialize)]
pub struct BenchOptions {
    #[serde(flatten)]
    pub measure: Measurement,
    pub bih: BihParams,
    /// Skip `linear` renders of scenes with more triangles than this (they take hours on a CPU
    /// driver); 0 = never skip.
    pub linear_triangle_limit: u64,
    /// Frames per timed render for the setups that scan faces linearly (`linear`, `objects`),
    /// which are tens of times slower; their 200-frame time is scaled from these frames.
    pub slow_frames: u32,
    pub scenes: Vec<PathBuf>,
    /// After the timed repeats, one more render of the same settings with the divergence
    /// counters compiled in (untimed: counting perturbs the time it measures) for SIMD
    /// utilisation and node visits per ray. On for `--strategies`, `--divergence` elsewhere.
    pub divergence: bool,
    /// After the files: `generated::room_with_cloud` scenes of these many extra triangles (the
    /// seed's `base` room from `scene_dir` with a cloud of random triangles; issue 3's ≥ 1M scene).
    pub generated: Vec<u32>,
    pub scene_dir: PathBuf,
}

impl BenchOptions {
    /// Defaults for a GPU: the seed's 200 frames at 1920×1080, 5 bounces, 5 repeats.
    pub fn gpu(scene_dir: &Path) -> BenchOptions {
        BenchOptions {
            measure: Measurement { width: 1920, height: 1080, frames: 200, bounces: 5, repeats: 5, warmup_frames: 20 },
            bih: BihParams::default(),
            linear_triangle_limit: 0,
            slow_frames: 20,
            scenes: SEED_SCENES.iter().map(|s| scene_dir.join(format!("{s}.toml"))).collect(),
            divergence: false,
            generated: Vec::new(),
            scene_dir: scene_dir.to_path_buf(),
        }
    }

    /// `--quick`: small enough for lavapipe in a minute or two.
    pub fn quick(scene_dir: &Path) -> BenchOptions {
        let gpu = BenchOptions::gpu(scene_dir);
        BenchOptions { measure: Measurement { width: 64, height: 48, frames: 4, repeats: 3, warmup_frames: 1, ..gpu.measure }, linear_triangle_limit: 5000, slow_frames: 2, ..gpu }
    }

    /// `scenes`, then `generated` (see [`scene_sources`]).
    pub fn sources(&self) -> Vec<SceneSource> {
        scene_sources(&self.scenes, &self.generated, &self.scene_dir)
    }
}

/// A scene a bench measures: a scene file, or the generated room (`--generated N`).
#[derive(Clone, Debug, PartialEq)]
pub enum SceneSource {
    File(PathBuf),
    /// `generated::room_with_cloud` of `triangles` extra triangles (seed 1), its `base` room
    /// from `scene_dir`.
    Generated { scene_dir: PathBuf, triangles: u32 },
}

impl SceneSource {
    /// The name its rows carry: the file's stem, or `room+N`.
    pub fn name(&self) -> String {
        match self {
            SceneSource::File(p) => p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
            SceneSource::Generated { triangles, .. } => format!("room+{triangles}"),
        }
    }

    pub fn load(&self) -> Result<Scene> {
        match self {
            SceneSource::File(p) => Scene::load(p),
            SceneSource::Generated { scene_dir, triangles } => generated::room_with_cloud(scene_dir, *triangles, 1),
        }
    }
}

/// The scene files, then the generated rooms: what the seed table, `--strategies` and `--trace`
/// measure, in this order.
pub fn scene_sources(scenes: &[PathBuf], generated: &[u32], scene_dir: &Path) -> Vec<SceneSource> {
    let files = scenes.iter().cloned().map(SceneSource::File);
    files.chain(generated.iter().map(|&triangles| SceneSource::Generated { scene_dir: scene_dir.to_path_buf(), triangles })).collect()
}

/// One (scene, setup) measurement.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    pub scene: String,
    pub setup: u32,
    pub setup_name: String,
    pub accel: String,
    pub triangles: u64,
    pub vertices: u64,
    /// Frames per timed render.
    pub frames: u32,
    /// Median GPU seconds for `frames` frames (timestamps around the frame loop).
    pub seconds: f64,
    pub ms_per_frame: f64,
    /// Every GPU-timed repeat, seconds.
    pub repeat_seconds: Vec<f64>,
    /// Exact counts from the kernel's ray counters, per render.
    pub camera_rays: u64,
    pub bounce_rays: u64,
    pub shadow_rays: u64,
    pub rays_per_second: f64,
    /// Median per-pass GPU time, ms per frame: the render kernel and the assignment sort.
    pub pass_ms_per_frame: Vec<(String, f64)>,
    /// Seconds for the seed's 200 frames at this rate.
    pub seconds_for_200_frames: f64,
    pub bih_build_ms: f64,
    pub bih_nodes: u32,
    /// The counted render's divergence counters (`BenchOptions::divergence`), per bounce.
    pub divergence: Option<Divergence>,
}

impl BenchRow {
    /// SIMD utilisation over all traversal of the counted render.
    pub fn simd_utilisation(&self) -> Option<f64> {
        self.divergence.as_ref().and_then(|d| d.simd_utilisation(&d.total()))
    }

    /// BIH nodes entered per ray (every kind) in the counted render.
    pub fn nodes_per_ray(&self) -> Option<f64> {
        self.divergence.as_ref().map(|d| d.total().nodes_per_ray())
    }

    /// Mean subgroup-clock ticks per query in the counted render, where the device has
    /// VK_KHR_shader_clock.
    pub fn clock_ticks_per_ray(&self) -> Option<f64> {
        self.divergence.as_ref().filter(|d| d.clock).map(|d| d.total().cycles_per_ray())
    }
}

/// Where and when a report was measured: the fields every report's JSON starts with and its
/// Markdown header names, so results from different runs can be told apart.
#[derive(Clone, Debug, Serialize)]
pub struct Provenance {
    pub tool: String,
    pub git_revision: String,
    pub date_utc: String,
    pub device: String,
    pub driver: String,
    pub vulkan_api: String,
}

impl Provenance {
    /// This build, now, on `ctx`'s device.
    pub fn of(ctx: &Context) -> Provenance {
        let v = ctx.info.api_version;
        Provenance {
            tool: format!("strahl {}", env!("CARGO_PKG_VERSION")),
            git_revision: GIT_REVISION.into(),
            date_utc: utc_now(),
            device: ctx.info.name.clone(),
            driver: ctx.info.driver.clone(),
            vulkan_api: format!("{}.{}.{}", ash::vk::api_version_major(v), ash::vk::api_version_minor(v), ash::vk::api_version_patch(v)),
        }
    }

    /// The Markdown headers' line: tool — device (driver, Vulkan), date, git revision.
    pub fn line(&self) -> String {
        format!("{} — {} (driver {}, Vulkan {}), {}, git {}.", self.tool, self.device, self.driver, self.vulkan_api, self.date_utc, self.git_revision)
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    #[serde(flatten)]
    pub provenance: Provenance,
    pub options: BenchOptions,
    pub setups: Vec<Setup>,
    pub rows: Vec<BenchRow>,
    /// (scene, setup) pairs skipped and why.
    pub skipped: Vec<(String, u32, String)>,
}

/// Creates `dir` and writes each `(file name, text)` into it atomically; the paths written.
pub(crate) fn write_text_files(dir: &Path, files: Vec<(&str, String)>) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.to_path_buf(), source })?;
    let mut written = Vec::new();
    for (name, text) in files {
        let path = dir.join(name);
        crate::render::image::write_atomically(&path, text.as_bytes())?;
        written.push(path);
    }
    Ok(written)
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n == 0 { f64::NAN } else if n % 2 == 1 { s[n / 2] } else { 0.5 * (s[n / 2 - 1] + s[n / 2]) }
}

/// The current UTC date and time, from the system clock (no time-zone database needed).
pub fn utc_now() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = (secs / 86400, secs % 86400);
    // Civil-from-days (Howard Hinnant's algorithm), valid for the Gregorian calendar.
    let z = days as i64 + 719468;
    let era = z.div_euclid(146097);
    let doe = z - era * 146097;
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!("{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// Runs the benchmark. `progress(done, total, what)` is called before each measurement.
pub fn run(ctx: &Context, options: &BenchOptions, setups: &[Setup], mut progress: impl FnMut(usize, usize, &str)) -> Result<BenchReport> {
    let m = &options.measure;
    m.check()?;
    let sources = options.sources();
    let total = sources.len() * setups.len();
    let mut rows = Vec::new();
    let mut skipped = Vec::new();
    let params = options.bih;
    for (si, source) in sources.iter().enumerate() {
        let name = source.name();
        let scene = source.load()?;
        let stats = scene.stats();
        let camera = scene.camera(None)?;
        let data = SceneData::build(&scene, &params)?;
        let build_ms = data.report.total_seconds * 1e3;
        let nodes = data.report.faces.nodes + data.report.objects.nodes;
        let mut renderer = Renderer::new(ctx, data)?;
        for (k, setup) in setups.iter().enumerate() {
            progress(si * setups.len() + k, total, &format!("{name}: ({}) {}", setup.number, setup.name));
            if setup.accel == Accel::Linear && options.linear_triangle_limit > 0 && stats.triangles > options.linear_triangle_limit {
                skipped.push((name.clone(), setup.number, format!("linear scan of {} triangles skipped (limit {})", stats.triangles, options.linear_triangle_limit)));
                continue;
            }
            let frames = if matches!(setup.accel, Accel::Linear | Accel::Objects) { options.slow_frames.min(m.frames).max(1) } else { m.frames };
            let settings = RenderSettings { frames, ..m.render_settings(camera, setup.accel) };
            renderer.set_assignment(setup.assign, SortScope::Global);
            renderer.set_execution(setup.kernel);
            // A render the driver can't do right (lavapipe's loop limiter, any frame of it) skips
            // the setup, with the reason.
            let Timed { times, render_times, sort_times, rays, divergence } = match time_setup(&mut renderer, &settings, m.warmup_frames, m.repeats, options.divergence) {
                Err(Error::TooBig(why)) => {
                    skipped.push((name.clone(), setup.number, why));
                    continue;
                }
                r => r?,
            };
            let seconds = median(&times);
            rows.push(BenchRow {
                scene: name.clone(),
                setup: setup.number,
                setup_name: setup.name.clone(),
                accel: setup.accel.name().into(),
                triangles: stats.triangles,
                vertices: stats.vertices,
                frames,
                seconds,
                ms_per_frame: seconds * 1e3 / frames as f64,
                repeat_seconds: times,
                camera_rays: rays.camera,
                bounce_rays: rays.bounce,
                shadow_rays: rays.shadow,
                rays_per_second: rays.total() as f64 / seconds,
                pass_ms_per_frame: vec![
                    ("render".into(), median(&render_times) * 1e3 / frames as f64),
                    ("assignment sort".into(), median(&sort_times) * 1e3 / frames as f64),
                ],
                seconds_for_200_frames: seconds * 200.0 / frames as f64,
                bih_build_ms: build_ms,
                bih_nodes: nodes,
                divergence,
            });
        }
    }
    progress(total, total, "done");
    Ok(BenchReport {
        provenance: Provenance::of(ctx),
        options: options.clone(),
        setups: setups.to_vec(),
        rows,
        skipped,
    })
}

/// One setup's renders: GPU seconds of each timed repeat (whole frame loop, render pass, sort),
/// the last repeat's rays and, when asked, one more render's divergence counters.
struct Timed {
    times: Vec<f64>,
    render_times: Vec<f64>,
    sort_times: Vec<f64>,
    rays: RayTotals,
    divergence: Option<Divergence>,
}

/// Renders `warmup_frames` of `settings` untimed (pipeline creation, caches, clocks). On a GPU a
/// second warm-up render follows, long enough (by the first's time per frame) that the two keep
/// the GPU busy for a second at least, so that the timed renders start at the sustained clock
/// (`gpu::context::time_at_sustained_clock` says why): one render of many frames, not many short
/// ones, whose read-backs would let the GPU idle between them.
pub(crate) fn warm_up(renderer: &mut Renderer, settings: &RenderSettings, warmup_frames: u32) -> Result<()> {
    if warmup_frames == 0 {
        return Ok(());
    }
    let ramp = crate::gpu::context::CLOCK_RAMP * renderer.device_info().clock_lead_seconds;
    let (_, s) = renderer.render(&RenderSettings { frames: warmup_frames, ..settings.clone() }, |_| {})?;
    let warmed = s.gpu_seconds.unwrap_or(s.seconds);
    if warmed > 0.0 && warmed < ramp {
        let frames = ((ramp - warmed) / (warmed / warmup_frames as f64)).ceil().min(100_000.0) as u32;
        renderer.render(&RenderSettings { frames, ..settings.clone() }, |_| {})?;
    }
    Ok(())
}

/// Warms up ([`warm_up`]), times `repeats` renders of `settings`, then renders once more with
/// the divergence counters compiled in (untimed: counting perturbs the time it measures) if
/// `divergence`.
fn time_setup(renderer: &mut Renderer, settings: &RenderSettings, warmup_frames: u32, repeats: u32, divergence: bool) -> Result<Timed> {
    warm_up(renderer, settings, warmup_frames)?;
    let mut t = Timed { times: Vec::new(), render_times: Vec::new(), sort_times: Vec::new(), rays: RayTotals::default(), divergence: None };
    for _ in 0..repeats {
        let (_, s) = renderer.render(settings, |_| {})?;
        t.times.push(s.gpu_seconds.unwrap_or(s.seconds));
        t.render_times.push(s.render_gpu_seconds.unwrap_or(f64::NAN));
        t.sort_times.push(s.sort_gpu_seconds.unwrap_or(f64::NAN));
        t.rays = s.rays;
    }
    if divergence {
        renderer.set_divergence_counters(true)?;
        let counted = renderer.render(settings, |_| {});
        renderer.set_divergence_counters(false)?;
        t.divergence = counted?.1.divergence;
    }
    Ok(t)
}

impl BenchReport {
    pub fn markdown(&self, command: &str) -> String {
        let o = &self.options;
        let mut s = format!(
            "# strahl bench: the seed's table\n\n{}\n\n\
             {}×{}, {} bounces, {} frames per render ({} for the face-scanning setups `linear` and `objects`, scaled to 200), \
             median of {} GPU-timed repeats after {} warm-up frames; BIH {}. \
             Times are GPU timestamps around the frame loop; rays are the kernel's exact counts.\n\n\
             Reproduce: `{command}`\n\n",
            self.provenance.line(),
            o.measure.width, o.measure.height, o.measure.bounces, o.measure.frames, o.slow_frames, o.measure.repeats, o.measure.warmup_frames, o.bih
        );
        s += "## Seconds for 200 frames\n\n| scene | triangles |";
        for st in &self.setups {
            s += &format!(" ({}) {} |", st.number, st.name);
        }
        s += "\n|---|---|";
        s += &"---|".repeat(self.setups.len());
        s += "\n";
        let scenes: Vec<&String> = self.rows.iter().map(|r| &r.scene).fold(Vec::new(), |mut v, n| {
            if !v.contains(&n) {
                v.push(n);
            }
            v
        });
        for scene in &scenes {
            let tri = self.rows.iter().find(|r| &r.scene == *scene).map_or(0, |r| r.triangles);
            s += &format!("| {scene} | {tri} |");
            for (k, st) in self.setups.iter().enumerate() {
                let cell = self.rows.iter().filter(|r| &r.scene == *scene && r.setup == st.number).nth(self.setups[..k].iter().filter(|x| x.number == st.number).count());
                s += &match cell {
                    Some(r) => format!(" {:.3} |", r.seconds_for_200_frames),
                    None => " skipped |".into(),
                };
            }
            s += "\n";
        }
        s += "\n## Every measurement\n\n| scene | setup | frames | ms/frame | speedup vs tiles | render ms/frame | sort ms/frame | Mrays/s | SIMD utilisation | nodes/ray | clock ticks/ray | camera rays | bounce rays | shadow rays | repeats (s) | BIH build ms | BIH nodes |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
        for r in &self.rows {
            let reps: Vec<String> = r.repeat_seconds.iter().map(|t| format!("{t:.4}")).collect();
            // Net speedup, sort included, over the same scene, hierarchy and execution model
            // without reassignment.
            let kernel = self.setups.iter().find(|st| st.number == r.setup).map(|st| st.kernel);
            let tiles = self.rows.iter().find(|t| t.scene == r.scene && t.accel == r.accel && self.setups.iter().any(|st| st.number == t.setup && st.assign == Assign::Tiles && Some(st.kernel) == kernel));
            let speedup = tiles.map_or("-".into(), |t| format!("{:.3}", t.ms_per_frame / r.ms_per_frame));
            let simd = r.simd_utilisation().map_or("-".into(), |u| format!("{:.1}%", 100.0 * u));
            let visits = r.nodes_per_ray().map_or("-".into(), |v| format!("{v:.2}"));
            let ticks = r.clock_ticks_per_ray().map_or("-".into(), |v| format!("{v:.0}"));
            s += &format!(
                "| {} | ({}) {} | {} | {:.3} | {speedup} | {:.3} | {:.3} | {:.1} | {simd} | {visits} | {ticks} | {} | {} | {} | {} | {:.3} | {} |\n",
                r.scene, r.setup, r.setup_name, r.frames, r.ms_per_frame, r.pass_ms_per_frame[0].1, r.pass_ms_per_frame[1].1, r.rays_per_second / 1e6, r.camera_rays, r.bounce_rays, r.shadow_rays, reps.join(", "), r.bih_build_ms, r.bih_nodes
            );
        }
        if self.rows.iter().any(|r| r.divergence.is_some()) {
            s += "\n## Divergence per bounce (counted render, untimed)\n\nSIMD utilisation: active lanes ÷ (traversal iterations × subgroup size), from subgroupBallot in the traversal loop (glsl/divergence.glsl). Clock ticks/ray (where the device has VK_KHR_shader_clock): the subgroup clock from a query's start to its end, averaged over the queries; a latency in the device's clock that includes stalls and the other subgroups sharing the core.\n";
            for r in self.rows.iter().filter(|r| r.divergence.is_some()) {
                s += &format!("\n### {} ({}) {}\n\n{}\n", r.scene, r.setup, r.setup_name, r.divergence.as_ref().unwrap());
            }
        }
        for (scene, setup, why) in &self.skipped {
            s += &format!("\nSkipped: {scene} ({setup}): {why}.");
        }
        s + "\n"
    }

    pub fn csv(&self) -> String {
        let mut s = String::from("scene,setup,setup_name,accel,triangles,vertices,seconds,ms_per_frame,seconds_for_200_frames,camera_rays,bounce_rays,shadow_rays,rays_per_second,bih_build_ms,bih_nodes,simd_utilisation,nodes_per_ray,clock_ticks_per_ray\n");
        for r in &self.rows {
            let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.5}"));
            s += &format!(
                "{},{},\"{}\",{},{},{},{:.6},{:.6},{:.6},{},{},{},{:.1},{:.4},{},{},{},{}\n",
                r.scene, r.setup, r.setup_name, r.accel, r.triangles, r.vertices, r.seconds, r.ms_per_frame, r.seconds_for_200_frames, r.camera_rays, r.bounce_rays, r.shadow_rays, r.rays_per_second, r.bih_build_ms, r.bih_nodes,
                opt(r.simd_utilisation()), opt(r.nodes_per_ray()), opt(r.clock_ticks_per_ray())
            );
        }
        s
    }

    /// Writes `bench.json`, `bench.csv`, `bench.md` and `bench.png` into `dir`.
    pub fn write(&self, dir: &Path, command: &str) -> Result<Vec<PathBuf>> {
        let json = serde_json::to_string_pretty(self).map_err(|e| Error::Invalid(format!("serialising the report: {e}")))?;
        let mut written = write_text_files(dir, vec![("bench.json", json), ("bench.csv", self.csv()), ("bench.md", self.markdown(command))])?;
        // The charts read the same fields `strahl plot` reads from bench.json (a Value's keys
        // are sorted, so the file is written from the struct, in its field order).
        let report = serde_json::to_value(self).map_err(|e| Error::Invalid(format!("serialising the report: {e}")))?;
        written.extend(draw_plots(&report, dir));
        Ok(written)
    }
}

/// `bench.png` (seconds for 200 frames, one group per scene, one bar per setup) from a bench
/// report's JSON: `BenchReport::write`'s own, or a `bench.json` written before (`strahl plot`,
/// e.g. on a machine with the font the run's machine lacked). The paths drawn; a chart that
/// can't be drawn is a warning.
pub fn draw_plots(report: &serde_json::Value, dir: &Path) -> Vec<PathBuf> {
    let rows = report["rows"].as_array().map(Vec::as_slice).unwrap_or_default();
    let setups = report["setups"].as_array().map(Vec::as_slice).unwrap_or_default();
    let mut scenes: Vec<&str> = Vec::new();
    for r in rows {
        if let Some(n) = r["scene"].as_str().filter(|n| !scenes.contains(n)) {
            scenes.push(n);
        }
    }
    let series: Vec<(String, Vec<f64>)> = setups
        .iter()
        .enumerate()
        .map(|(k, st)| {
            // A setup listed twice (the seed's (7) repeats (2) under its own number; strategy
            // tables may not) takes its rows in order.
            let nth = setups[..k].iter().filter(|x| x["number"] == st["number"]).count();
            let vals = scenes
                .iter()
                .map(|sc| rows.iter().filter(|r| r["scene"] == *sc && r["setup"] == st["number"]).nth(nth).and_then(|r| r["seconds_for_200_frames"].as_f64()).unwrap_or(f64::NAN))
                .collect();
            (format!("({}) {}", st["number"], st["name"].as_str().unwrap_or_default()), vals)
        })
        .collect();
    let o = &report["options"];
    let title = format!("seconds for 200 frames, {}x{}, {} bounces — {}", o["width"], o["height"], o["bounces"], report["device"].as_str().unwrap_or_default());
    let png = dir.join("bench.png");
    let scenes: Vec<String> = scenes.into_iter().map(String::from).collect();
    match crate::plot::grouped_bars(&png, &title, "seconds", &scenes, &series, true) {
        Ok(()) => vec![png],
        Err(e) => {
            log::warn!("bench.png not written: {e}");
            Vec::new()
        }
    }
}
