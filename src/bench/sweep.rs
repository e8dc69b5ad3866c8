//! `strahl bench --sweep`: how the hierarchy's parameters and the scene's size set the cost.
//!
//! - **depth**: every seed scene rendered with BIH max depth 1…N (ms/frame). The seed (2015)
//!   found depth 6 best at about 10k vertices and predicted that the best depth grows with the
//!   logarithm of the scene size; the report fits the best depth against log2(triangles).
//! - **leaf**: the same renders over leaf sizes (1, 2, 4, 8, 16 by default) at one max depth.
//! - **split**: the same renders with each split heuristic (`global`, W&K 2006's; `sah`, the
//!   surface area heuristic) at the default depth and leaf size.
//! - **size**: generated scenes of 10 to 2M random small triangles, traced (trace-only, camera
//!   and diffuse batches) with the BIH and with the linear scan, for time per ray and traversal
//!   work per ray against the triangle count: O(log n) against O(n).
//!
//! Render times are GPU timestamps around the frame loop, the median of repeats after warm-up
//! frames, as `strahl bench` measures them; trace times are GPU timestamps around the dispatch
//! alone. Besides times, every point records the traversal *work* per ray (nodes visited plus
//! triangles tested, counted by the kernel), which is exact and device-independent, so the
//! shape of each curve can be checked even where a shared CPU driver makes the times noisy.
//!
//! Points a device can't run right are recorded, not failed: on lavapipe a linear scan of more
//! triangles than its shader-loop limit (65535 iterations per invocation) is refused by the
//! renderer (`Error::TooBig`), and a depth-sweep render whose measured work suggests a path may
//! reach that limit is flagged (its time may come from paths cut short) and left out of the
//! best-depth choice.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::{Mat4, Vec3};
use serde::Serialize;

use super::{median, trace, Measurement, Provenance, SEED_SCENES};
use crate::bih::{BihParams, Split};
use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::layout::{limits, GpuHit, GpuRay};
use crate::render::sort::SortScope;
use crate::render::{Accel, Assign, NodeMemory, Renderer, SceneData};
use crate::scene::{shapes, Camera, Instance, Material, Scene, DEFAULT_ENVIRONMENT};

/// Which sweep `strahl bench --sweep` runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SweepKind {
    /// BIH max depth 1…N per scene.
    Depth,
    /// Leaf size per scene.
    Leaf,
    /// Generated scenes of growing size, BIH against linear scan (trace-only).
    Size,
    /// The split heuristics (global, sah) per scene.
    Split,
    /// All four.
    All,
}

impl SweepKind {
    pub fn depth(self) -> bool {
        matches!(self, SweepKind::Depth | SweepKind::All)
    }
    pub fn leaf(self) -> bool {
        matches!(self, SweepKind::Leaf | SweepKind::All)
    }
    pub fn size(self) -> bool {
        matches!(self, SweepKind::Size | SweepKind::All)
    }
    pub fn split(self) -> bool {
        matches!(self, SweepKind::Split | SweepKind::All)
    }
}

/// What a sweep does.
#[derive(Clone, Debug, Serialize)]
pub struct SweepOptions {
    pub kind: SweepKind,
    /// The depth and leaf sweeps' renders (repeats: timed renders, or dispatches of the size
    /// sweep, per point).
    #[serde(flatten)]
    pub measure: Measurement,
    /// Scenes of the depth, leaf and split sweeps.
    pub scenes: Vec<PathBuf>,
    /// After the files, the same sweeps over `generated::room_with_cloud` scenes of these many
    /// extra triangles (`room+N`, as in the seed table and `--trace`): the 1M-triangle room's
    /// best leaf size and depth, with its exact work per ray.
    pub generated: Vec<u32>,
    /// Where the generated rooms' `base.toml` is.
    pub scene_dir: PathBuf,
    /// Max depths of the depth sweep.
    pub depths: Vec<u32>,
    /// Leaf sizes of the leaf sweep.
    pub leaf_sizes: Vec<u32>,
    /// The tree of every depth, leaf and split point but for the one parameter its sweep varies
    /// (max depth, face leaf size, split heuristic).
    pub bih: BihParams,
    /// Triangle counts of the size sweep.
    pub sizes: Vec<u32>,
    /// Camera rays per size-sweep batch (a square grid of about this many).
    pub size_rays: u32,
    /// Seed of the generated scenes.
    pub size_seed: u64,
    /// The linear series stops after the first point whose batches (camera + diffuse medians)
    /// took longer than this many milliseconds.
    pub linear_cap_ms: f64,
}

/// The size sweep's default triangle counts: about three per decade from 10 to 2M.
pub const DEFAULT_SIZES: [u32; 12] = [10, 30, 100, 300, 1_000, 3_000, 10_000, 30_000, 100_000, 300_000, 1_000_000, 2_000_000];

impl SweepOptions {
    /// Defaults for a GPU: 1920×1080 renders (the seed's size), depths 1…24, 1M rays per batch.
    pub fn gpu(scene_dir: &Path, kind: SweepKind) -> SweepOptions {
        let p = BihParams::default();
        SweepOptions {
            kind,
            measure: Measurement { width: 1920, height: 1080, frames: 50, bounces: 5, repeats: 5, warmup_frames: 10 },
            scenes: SEED_SCENES.iter().map(|s| scene_dir.join(format!("{s}.toml"))).collect(),
            generated: Vec::new(),
            scene_dir: scene_dir.to_path_buf(),
            depths: (1..=24).collect(),
            leaf_sizes: vec![1, 2, 4, 8, 16],
            bih: p,
            sizes: DEFAULT_SIZES.to_vec(),
            size_rays: 1 << 20,
            size_seed: 2015,
            linear_cap_ms: 10_000.0,
        }
    }

    /// `--quick`: minutes on lavapipe (tiny renders, depths 1…16, 4096 rays per batch, sizes still
    /// to 2M).
    /// 60000 triangles is added because it is just under lavapipe's loop limit, the largest
    /// linear scan that device can run.
    pub fn quick(scene_dir: &Path, kind: SweepKind) -> SweepOptions {
        let mut sizes = DEFAULT_SIZES.to_vec();
        sizes.insert(8, 60_000);
        let gpu = SweepOptions::gpu(scene_dir, kind);
        let measure = Measurement { width: 48, height: 32, frames: 2, repeats: 5, warmup_frames: 1, ..gpu.measure };
        SweepOptions { measure, depths: (1..=16).collect(), sizes, size_rays: 4096, linear_cap_ms: 4_000.0, ..gpu }
    }

    /// Side of the square grid of camera rays per size-sweep batch.
    pub fn ray_grid(&self) -> u32 {
        ((self.size_rays as f64).sqrt().round() as u32).max(1)
    }
}

/// One render measurement of the depth, leaf or split sweep.
#[derive(Clone, Debug, Serialize)]
pub struct HierarchyRow {
    /// `depth`, `leaf` or `split`.
    pub sweep: String,
    pub scene: String,
    pub triangles: u64,
    pub vertices: u64,
    pub max_depth: u32,
    pub leaf_size: u32,
    pub split: Split,
    /// Deepest leaf the face BIHs actually have (at most `max_depth`), and their largest leaf.
    pub tree_depth: u32,
    pub largest_leaf: u32,
    /// Nodes of both levels.
    pub bih_nodes: u32,
    pub bih_build_ms: f64,
    pub frames: u32,
    /// Median GPU ms per frame; None when the point was refused.
    pub ms_per_frame: Option<f64>,
    /// Every timed repeat, ms per frame.
    pub repeat_ms_per_frame: Vec<f64>,
    /// Exact rays cast per timed render over its median time.
    pub rays_per_second: Option<f64>,
    /// Traversal work per ray (nodes visited + triangles tested, the kernel's count) over a
    /// camera batch at the render size and one diffuse bounce from each camera hit: mean and max.
    pub mean_work: f64,
    pub max_work: u32,
    /// The device ends shader loops after a number of iterations (lavapipe: 65535) and a path of
    /// (2·bounces + 1) rays at the largest measured work per ray could reach it: the time may
    /// come from paths cut short. Such points are left out of the best-parameter choice.
    pub loop_limit_risk: bool,
    /// Why the point was not measured, if it wasn't.
    pub refused: Option<String>,
}

/// One batch of a size-sweep point.
#[derive(Clone, Debug, Serialize)]
pub struct BatchTime {
    /// `camera` or `diffuse`.
    pub batch: String,
    pub rays: u64,
    pub hits: u64,
    pub median_ms: f64,
    pub repeat_ms: Vec<f64>,
}

/// One (triangle count, accel) point of the size sweep.
#[derive(Clone, Debug, Serialize)]
pub struct SizeRow {
    pub triangles: u64,
    pub accel: String,
    /// `measured`, `refused` (the device can't run it right) or `capped` (not run: the linear
    /// series passed its time cap at a smaller size).
    pub status: String,
    pub note: String,
    /// Camera plus diffuse rays; the same rays for both accels.
    pub rays: u64,
    pub hits: u64,
    /// Sum of the two batches' median dispatch times.
    pub median_ms: Option<f64>,
    pub ns_per_ray: Option<f64>,
    pub mrays_per_second: Option<f64>,
    pub mean_work: Option<f64>,
    pub max_work: Option<u32>,
    /// Linear rows: rays whose hit differs from the BIH's (hit against miss, or another triangle
    /// at a different distance; two triangles at the same distance may go either way).
    pub hit_mismatches: Option<u64>,
    pub batches: Vec<BatchTime>,
    pub generate_ms: f64,
    pub bih_build_ms: f64,
    pub bih_nodes: u32,
    pub tree_depth: u32,
}

/// The best parameter of one scene in the depth or leaf sweep.
#[derive(Clone, Debug, Serialize)]
pub struct Best {
    pub scene: String,
    pub triangles: u64,
    /// The parameter with the lowest median ms/frame (points at loop-limit risk excluded).
    pub best: u32,
    pub ms_per_frame: f64,
    /// The smallest parameter within 5% of the best time: where the curve flattens, which noise
    /// moves less than the minimum itself.
    pub within_5_percent: u32,
    /// The parameter with the least traversal work per ray (exact, device-independent).
    pub least_work: u32,
    /// The smallest parameter whose work per ray is within 5% of the least: where deepening the
    /// tree stops paying in traversal work. Exact, so it shows the trend timing noise can hide.
    pub work_within_5_percent: u32,
    /// (max − min) / median of the best point's repeats, in percent: how far noise alone moves
    /// a time (on a shared CPU driver, often more than the differences between depths).
    pub spread_percent: f64,
}

/// Least-squares line y = intercept + slope · x, with Pearson's r.
#[derive(Clone, Debug, Serialize)]
pub struct LineFit {
    pub x: String,
    pub y: String,
    pub slope: f64,
    pub intercept: f64,
    pub r: f64,
    pub points: usize,
}

/// Least squares over points; None for fewer than two distinct x.
pub fn fit_line(points: &[(f64, f64)], x: &str, y: &str) -> Option<LineFit> {
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let (mx, my) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let syy: f64 = points.iter().map(|p| (p.1 - my).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    // r is undefined for a constant y; 0 says "no linear relation".
    let r = if syy > 0.0 { sxy / (sxx * syy).sqrt() } else { 0.0 };
    Some(LineFit { x: x.into(), y: y.into(), slope, intercept: my - slope * mx, r, points: points.len() })
}

#[derive(Clone, Debug, Serialize)]
pub struct SweepReport {
    /// What a checkpoint's report holds ("2 of 8 scenes"); `None` once the sweep is complete.
    pub partial: Option<String>,
    #[serde(flatten)]
    pub provenance: Provenance,
    pub command: String,
    /// The device's shader-loop iteration limit, if it has one (lavapipe: 65535).
    pub loop_iteration_limit: Option<u64>,
    pub options: SweepOptions,
    pub depth: Vec<HierarchyRow>,
    pub leaf: Vec<HierarchyRow>,
    pub size: Vec<SizeRow>,
    pub best_depth: Vec<Best>,
    /// Best depth (by time) against log2(triangles); and the same for `within_5_percent`.
    pub depth_fit: Option<LineFit>,
    pub depth_fit_within_5_percent: Option<LineFit>,
    /// The same for `work_within_5_percent` (exact work, no timing noise).
    pub depth_fit_work: Option<LineFit>,
    pub best_leaf: Vec<Best>,
    pub split: Vec<HierarchyRow>,
    /// log10(ns per ray) and log10(work per ray) against log10(triangles), per accel, over the
    /// measured points with at least 1000 triangles: slope 1 is O(n), slope near 0 is O(log n);
    /// and work per ray against log2(triangles), a straight line (r near 1) for O(log n).
    pub size_fits: Vec<(String, LineFit)>,
    /// What was refused, capped or flagged, in words.
    pub notes: Vec<String>,
}

/// The size sweep's scene: `triangles` random triangles in the unit box (see
/// [`shapes::random_triangles`]), one diffuse material, lit by the default white environment,
/// and a camera on +Z whose view is exactly the box's front face, so every camera ray enters it.
///
/// Corners lie in a cube of side `edge = min(6/√n, 0.5)`; a random triangle there has an
/// expected area of about 0.09·edge², so the total area stays near 3.3 at every n ≥ 144 and a ray
/// crossing the box hits one to two triangles whatever the count.
///
/// # Errors
/// [`Error::Invalid`] above [`shapes::MAX_RANDOM_TRIANGLES`].
pub fn size_scene(triangles: u32, seed: u64) -> Result<Scene> {
    let edge = (6.0 / (triangles.max(1) as f32).sqrt()).min(0.5);
    let mesh = shapes::random_triangles(triangles, edge, seed, 0)?;
    let camera = Camera::look_at(Vec3::new(0.0, 0.0, 1.5), Vec3::ZERO, Vec3::Y, 2.0 * 0.5f32.atan());
    Ok(Scene {
        meshes: vec![mesh],
        instances: vec![Instance { mesh: 0, object_to_world: Mat4::IDENTITY }],
        materials: vec![Material { name: "random triangles".into(), ..Material::default() }],
        cameras: vec![camera],
        environment: DEFAULT_ENVIRONMENT,
        ..Scene::default()
    })
}

/// Rays whose hits differ between two traces of the same batch (see [`SizeRow::hit_mismatches`]).
pub fn hit_mismatches(a: &[GpuHit], b: &[GpuHit]) -> u64 {
    a.iter()
        .zip(b)
        .filter(|(x, y)| {
            let (hx, hy) = (x.instance != limits::NONE, y.instance != limits::NONE);
            if hx != hy {
                return true;
            }
            hx && (x.triangle != y.triangle || x.instance != y.instance) && (x.t - y.t).abs() > 1e-4 * x.t.abs().max(y.t.abs())
        })
        .count() as u64
}

fn work_stats<'a>(hits: impl Iterator<Item = &'a GpuHit>) -> (f64, u32) {
    let (mut sum, mut n, mut max) = (0u64, 0u64, 0u32);
    for h in hits {
        sum += h.work as u64;
        n += 1;
        max = max.max(h.work);
    }
    (if n > 0 { sum as f64 / n as f64 } else { 0.0 }, max)
}

fn median_of_timed(mut times: Vec<f64>) -> (f64, Vec<f64>) {
    // The first timed dispatch warms caches and clocks; the rest are the repeats.
    times.remove(0);
    (median(&times), times)
}

/// Runs the sweeps `options.kind` asks for. `progress(done, total, what)` comes before each point;
/// `checkpoint(report)` after each scene of the hierarchy sweeps but the last (or with a size
/// sweep still to come), with the report of what is done so far, marked `partial`: the CLI
/// writes it, so a run cut short (a time cap, a lost device) keeps the scenes it finished.
pub fn run(
    ctx: &Context, options: &SweepOptions, command: &str, mut progress: impl FnMut(usize, usize, &str), mut checkpoint: impl FnMut(&SweepReport) -> Result<()>,
) -> Result<SweepReport> {
    let o = options;
    o.measure.check()?;
    if let Some(d) = o.depths.iter().chain([&o.bih.max_depth]).find(|&&d| d == 0 || d > 64) {
        return Err(Error::Invalid(format!("BIH max depth {d} is outside 1..=64")));
    }
    // An empty list would sweep nothing and write an empty report (`--max-depth 0` gives one).
    if (o.kind.depth() && o.depths.is_empty()) || (o.kind.leaf() && o.leaf_sizes.is_empty()) {
        return Err(Error::Invalid("a depth or leaf sweep needs at least one value (--max-depth 1 or more)".into()));
    }
    if o.leaf_sizes.iter().chain([&o.bih.leaf_size]).any(|&l| l == 0) {
        return Err(Error::Invalid("leaf sizes must be at least 1".into()));
    }
    if o.sizes.contains(&0) {
        return Err(Error::Invalid("scene sizes must be at least 1 triangle".into()));
    }
    // Before any point is measured, not after the others have run.
    for &n in o.sizes.iter().filter(|_| o.kind.size()).chain(&o.generated) {
        shapes::check_random_count(n)?;
    }
    let sources = super::scene_sources(&o.scenes, &o.generated, &o.scene_dir);
    let hierarchy_points = sources.len()
        * (if o.kind.depth() { o.depths.len() } else { 0 } + if o.kind.leaf() { o.leaf_sizes.len() } else { 0 } + if o.kind.split() { Split::ALL.len() } else { 0 });
    let total = hierarchy_points + if o.kind.size() { o.sizes.len() } else { 0 };
    let mut done = 0;
    let (mut depth, mut leaf, mut split) = (Vec::new(), Vec::new(), Vec::new());
    if o.kind.depth() || o.kind.leaf() || o.kind.split() {
        for (i, source) in sources.iter().enumerate() {
            let scene = source.load()?;
            let name = source.name();
            if o.kind.depth() {
                for &d in &o.depths {
                    progress(done, total, &format!("depth sweep: {name}, max depth {d}"));
                    depth.push(measure_hierarchy(ctx, o, &scene, &name, "depth", BihParams { max_depth: d, ..o.bih })?);
                    done += 1;
                }
            }
            if o.kind.leaf() {
                for &l in &o.leaf_sizes {
                    progress(done, total, &format!("leaf sweep: {name}, leaf size {l}"));
                    leaf.push(measure_hierarchy(ctx, o, &scene, &name, "leaf", BihParams { leaf_size: l, ..o.bih })?);
                    done += 1;
                }
            }
            if o.kind.split() {
                for h in Split::ALL {
                    progress(done, total, &format!("split sweep: {name}, {}", h.name()));
                    split.push(measure_hierarchy(ctx, o, &scene, &name, "split", BihParams { split: h, ..o.bih })?);
                    done += 1;
                }
            }
            if i + 1 < sources.len() || o.kind.size() {
                let partial = format!("{} of {} scenes{}", i + 1, sources.len(), if o.kind.size() { ", the size sweep not yet run" } else { "" });
                checkpoint(&report(ctx, o, command, (depth.clone(), leaf.clone(), split.clone()), Vec::new(), Vec::new(), Some(partial)))?;
            }
        }
    }
    let mut size_notes = Vec::new();
    let mut size = Vec::new();
    if o.kind.size() {
        size = size_sweep(ctx, o, &mut size_notes, |what| {
            progress(done, total, what);
            done += 1;
        })?;
    }
    progress(total, total, "done");
    Ok(report(ctx, o, command, (depth, leaf, split), size, size_notes, None))
}

/// The report of the rows measured so far: the notes on refused and flagged rows, the best
/// values and the fits.
fn report(
    ctx: &Context, o: &SweepOptions, command: &str, (depth, leaf, split): (Vec<HierarchyRow>, Vec<HierarchyRow>, Vec<HierarchyRow>), size: Vec<SizeRow>, size_notes: Vec<String>,
    partial: Option<String>,
) -> SweepReport {
    let mut notes = Vec::new();
    for r in depth.iter().chain(&leaf).chain(&split) {
        if let Some(why) = &r.refused {
            notes.push(format!("{} sweep, {} at depth {} / leaf {}: refused: {why}", r.sweep, r.scene, r.max_depth, r.leaf_size));
        } else if r.loop_limit_risk {
            notes.push(format!(
                "{} sweep, {} at depth {} / leaf {}: up to {} work per ray × {} rays per path may reach the device's loop limit; time flagged (†), not used for the best value",
                r.sweep, r.scene, r.max_depth, r.leaf_size, r.max_work, 2 * o.measure.bounces + 1
            ));
        }
    }

    notes.extend(size_notes);

    let best_depth = best_of(&depth, |r| r.max_depth);
    let best_leaf = best_of(&leaf, |r| r.leaf_size);
    let log_points = |f: fn(&Best) -> u32| best_depth.iter().map(|b| ((b.triangles as f64).log2(), f(b) as f64)).collect::<Vec<_>>();
    let depth_fit = fit_line(&log_points(|b| b.best), "log2(triangles)", "best max depth");
    let depth_fit_within_5_percent = fit_line(&log_points(|b| b.within_5_percent), "log2(triangles)", "smallest max depth within 5% of the best");
    let depth_fit_work = fit_line(&log_points(|b| b.work_within_5_percent), "log2(triangles)", "smallest max depth within 5% of the least work per ray");
    let mut size_fits = Vec::new();
    for accel in [Accel::Bih, Accel::Linear] {
        let pts = |f: fn(&SizeRow) -> Option<f64>| {
            size.iter().filter(|r| r.accel == accel.name() && r.triangles >= 1000).filter_map(|r| f(r).filter(|v| *v > 0.0).map(|v| ((r.triangles as f64).log10(), v.log10()))).collect::<Vec<_>>()
        };
        if let Some(f) = fit_line(&pts(|r| r.ns_per_ray), "log10(triangles)", "log10(ns per ray)") {
            size_fits.push((accel.name().to_string(), f));
        }
        if let Some(f) = fit_line(&pts(|r| r.mean_work), "log10(triangles)", "log10(work per ray)") {
            size_fits.push((accel.name().to_string(), f));
        }
        // O(log n) is a straight line against log2(n): the slope is the work added per doubling.
        let log2_work: Vec<(f64, f64)> = size.iter().filter(|r| r.accel == accel.name() && r.triangles >= 1000).filter_map(|r| r.mean_work.map(|w| ((r.triangles as f64).log2(), w))).collect();
        if let Some(f) = fit_line(&log2_work, "log2(triangles)", "work per ray") {
            size_fits.push((accel.name().to_string(), f));
        }
    }
    SweepReport {
        partial,
        provenance: Provenance::of(ctx),
        command: command.into(),
        loop_iteration_limit: ctx.info.loop_iteration_limit,
        options: o.clone(),
        depth,
        leaf,
        size,
        best_depth,
        depth_fit,
        depth_fit_within_5_percent,
        depth_fit_work,
        best_leaf,
        split,
        size_fits,
        notes,
    }
}

/// Builds the scene's BIH with `params`, estimates its traversal work, and times renders.
fn measure_hierarchy(ctx: &Context, o: &SweepOptions, scene: &Scene, name: &str, sweep: &str, params: BihParams) -> Result<HierarchyRow> {
    let stats = scene.stats();
    let camera = scene.camera(None)?;
    let data = SceneData::build(scene, &params)?;
    let mut row = HierarchyRow {
        sweep: sweep.into(),
        scene: name.into(),
        triangles: stats.triangles,
        vertices: stats.vertices,
        max_depth: params.max_depth,
        leaf_size: params.leaf_size,
        split: params.split,
        tree_depth: data.report.faces.depth,
        largest_leaf: data.report.faces.largest_leaf,
        bih_nodes: data.report.faces.nodes + data.report.objects.nodes,
        bih_build_ms: data.report.total_seconds * 1e3,
        frames: o.measure.frames,
        ms_per_frame: None,
        repeat_ms_per_frame: Vec::new(),
        rays_per_second: None,
        mean_work: 0.0,
        max_work: 0,
        loop_limit_risk: false,
        refused: None,
    };
    // A point the device cannot do right (too big, or the loop limiter ending a trace or any
    // frame) is recorded as refused, not fatal.
    match Renderer::new(ctx, data).and_then(|mut renderer| time_point(ctx, o, &mut renderer, camera, &mut row)) {
        Err(Error::TooBig(why)) => row.refused = Some(why),
        r => r?,
    }
    Ok(row)
}

/// One point's work per ray and timed renders, into `row`.
fn time_point(ctx: &Context, o: &SweepOptions, renderer: &mut Renderer, camera: Camera, row: &mut HierarchyRow) -> Result<()> {
    // Work per ray on a camera batch at the render size and one diffuse bounce from each hit:
    // the kernel counts it exactly, so it estimates how close a path gets to a loop limit and
    // gives a noise-free companion to the times.
    let cam = trace::camera_rays(renderer.data(), &camera, o.measure.width, o.measure.height);
    let cam_hits = renderer.trace(&cam, Accel::Bih, NodeMemory::Storage, false)?;
    let diffuse = trace::secondary_rays(renderer.data(), &cam, &cam_hits, f32::INFINITY);
    let diffuse_hits = renderer.trace(&diffuse, Accel::Bih, NodeMemory::Storage, false)?;
    (row.mean_work, row.max_work) = work_stats(cam_hits.iter().chain(&diffuse_hits));
    let rays_per_path = 2 * o.measure.bounces as u64 + 1;
    row.loop_limit_risk = ctx.info.loop_iteration_limit.is_some_and(|limit| row.max_work as u64 * rays_per_path > limit);

    let settings = o.measure.render_settings(camera, Accel::Bih);
    renderer.set_assignment(Assign::Tiles, SortScope::Global);
    // The warm-up (at least a frame) also creates the pipeline.
    let timed = super::time_setup(renderer, &settings, o.measure.warmup_frames.max(1), o.measure.repeats, false)?;
    let seconds = median(&timed.times);
    row.ms_per_frame = Some(seconds * 1e3 / o.measure.frames as f64);
    row.repeat_ms_per_frame = timed.times.iter().map(|t| t * 1e3 / o.measure.frames as f64).collect();
    row.rays_per_second = Some(timed.rays.total() as f64 / seconds);
    Ok(())
}

/// Per scene, the parameter with the lowest time among measured points without loop-limit risk.
fn best_of(rows: &[HierarchyRow], param: fn(&HierarchyRow) -> u32) -> Vec<Best> {
    let mut scenes: Vec<&str> = Vec::new();
    for r in rows {
        if !scenes.contains(&r.scene.as_str()) {
            scenes.push(&r.scene);
        }
    }
    scenes
        .into_iter()
        .filter_map(|scene| {
            let of_scene: Vec<&HierarchyRow> = rows.iter().filter(|r| r.scene == scene).collect();
            let usable: Vec<(&HierarchyRow, f64)> = of_scene.iter().filter(|r| !r.loop_limit_risk).filter_map(|r| r.ms_per_frame.map(|t| (*r, t))).collect();
            let (best, ms) = usable.iter().min_by(|a, b| a.1.total_cmp(&b.1)).map(|(r, t)| (*r, *t))?;
            let within = usable.iter().filter(|(_, t)| *t <= 1.05 * ms).map(|(r, _)| param(r)).min().unwrap_or(param(best));
            // Ties in work (a parameter past the tree's natural depth changes nothing) go to the
            // smallest parameter.
            let least_work = of_scene.iter().min_by(|a, b| a.mean_work.total_cmp(&b.mean_work).then(param(a).cmp(&param(b)))).map_or(param(best), |r| param(r));
            let min_work = of_scene.iter().map(|r| r.mean_work).fold(f64::INFINITY, f64::min);
            let work_within_5_percent = of_scene.iter().filter(|r| r.mean_work <= 1.05 * min_work).map(|r| param(r)).min().unwrap_or(least_work);
            let reps = &best.repeat_ms_per_frame;
            let spread = reps.iter().copied().fold(f64::NEG_INFINITY, f64::max) - reps.iter().copied().fold(f64::INFINITY, f64::min);
            let spread_percent = if reps.len() > 1 && ms > 0.0 { 100.0 * spread / ms } else { 0.0 };
            Some(Best { scene: scene.into(), triangles: best.triangles, best: param(best), ms_per_frame: ms, within_5_percent: within, least_work, work_within_5_percent, spread_percent })
        })
        .collect()
}

/// The size sweep: for each count, the generated scene traced with the BIH and with the linear
/// scan on the same camera and diffuse batches.
fn size_sweep(ctx: &Context, o: &SweepOptions, notes: &mut Vec<String>, mut progress: impl FnMut(&str)) -> Result<Vec<SizeRow>> {
    let mut rows = Vec::new();
    let mut linear_capped: Option<String> = None;
    let grid = o.ray_grid();
    let timed = o.measure.repeats + 1;
    for &n in &o.sizes {
        progress(&format!("size sweep: {n} triangles"));
        let start = Instant::now();
        let scene = size_scene(n, o.size_seed)?;
        let generate_ms = start.elapsed().as_secs_f64() * 1e3;
        let triangles = scene.stats().triangles;
        debug_assert_eq!(triangles, n as u64);
        let camera = scene.camera(None)?;
        let data = SceneData::build(&scene, &BihParams::default())?;
        drop(scene);
        let blank = |accel: Accel, status: &str, note: String| SizeRow {
            triangles,
            accel: accel.name().into(),
            status: status.into(),
            note,
            rays: 0,
            hits: 0,
            median_ms: None,
            ns_per_ray: None,
            mrays_per_second: None,
            mean_work: None,
            max_work: None,
            hit_mismatches: None,
            batches: Vec::new(),
            generate_ms,
            bih_build_ms: data.report.total_seconds * 1e3,
            bih_nodes: data.report.faces.nodes + data.report.objects.nodes,
            tree_depth: data.report.faces.depth,
        };
        let template = blank(Accel::Bih, "", String::new());
        let mut renderer = match Renderer::new(ctx, data) {
            Err(Error::TooBig(why)) => {
                notes.push(format!("size sweep, {n} triangles: refused for both accels: {why}"));
                rows.push(SizeRow { accel: "bih".into(), status: "refused".into(), note: why.clone(), ..template.clone() });
                rows.push(SizeRow { accel: "linear".into(), status: "refused".into(), note: why, ..template });
                continue;
            }
            r => r?,
        };
        let cam = trace::camera_rays(renderer.data(), &camera, grid, grid);
        let (cam_hits, cam_times) = renderer.trace_timed(&cam, Accel::Bih, NodeMemory::Storage, false, timed)?;
        let diffuse = trace::secondary_rays(renderer.data(), &cam, &cam_hits, f32::INFINITY);
        let (diffuse_hits, diffuse_times) = renderer.trace_timed(&diffuse, Accel::Bih, NodeMemory::Storage, false, timed)?;
        let bih_hits: Vec<GpuHit> = cam_hits.iter().chain(&diffuse_hits).copied().collect();
        let batches: [(&str, &[GpuRay]); 2] = [("camera", &cam), ("diffuse", &diffuse)];
        let measured = |accel: Accel, times: [Vec<f64>; 2], hits: [&[GpuHit]; 2], mismatches: Option<u64>| {
            let batch_rows: Vec<BatchTime> = batches
                .iter()
                .zip(times)
                .zip(hits)
                .map(|(((batch, rays), t), h)| {
                    let (m, reps) = median_of_timed(t);
                    BatchTime { batch: batch.to_string(), rays: rays.len() as u64, hits: h.iter().filter(|x| x.instance != limits::NONE).count() as u64, median_ms: m * 1e3, repeat_ms: reps.iter().map(|x| x * 1e3).collect() }
                })
                .collect();
            let rays: u64 = batch_rows.iter().map(|b| b.rays).sum();
            let ms: f64 = batch_rows.iter().map(|b| b.median_ms).sum();
            let (mean_work, max_work) = work_stats(hits.iter().flat_map(|h| h.iter()));
            SizeRow {
                accel: accel.name().into(),
                status: "measured".into(),
                rays,
                hits: batch_rows.iter().map(|b| b.hits).sum(),
                median_ms: Some(ms),
                ns_per_ray: Some(ms * 1e6 / rays.max(1) as f64),
                mrays_per_second: Some(rays as f64 / (ms * 1e-3) / 1e6),
                mean_work: Some(mean_work),
                max_work: Some(max_work),
                hit_mismatches: mismatches,
                batches: batch_rows,
                ..template.clone()
            }
        };
        rows.push(measured(Accel::Bih, [cam_times, diffuse_times], [&cam_hits, &diffuse_hits], None));

        if let Some(why) = &linear_capped {
            // A one-ray probe tells a point the device would refuse anyway (cheap: the refusal
            // comes before any dispatch, and one ray is a short dispatch otherwise) from one
            // the cap skipped, so the output says which.
            let status = match renderer.trace(&cam[..1], Accel::Linear, NodeMemory::Storage, false) {
                Err(Error::TooBig(refusal)) => SizeRow { accel: "linear".into(), status: "refused".into(), note: refusal, ..template.clone() },
                Err(e) => return Err(e),
                Ok(_) => SizeRow { accel: "linear".into(), status: "capped".into(), note: why.clone(), ..template.clone() },
            };
            rows.push(status);
            continue;
        }
        let linear = renderer.trace_timed(&cam, Accel::Linear, NodeMemory::Storage, false, timed).and_then(|c| Ok((c, renderer.trace_timed(&diffuse, Accel::Linear, NodeMemory::Storage, false, timed)?)));
        match linear {
            Err(Error::TooBig(why)) => {
                notes.push(format!("size sweep, linear at {n} triangles: refused: {why}"));
                rows.push(SizeRow { accel: "linear".into(), status: "refused".into(), note: why, ..template.clone() });
            }
            Err(e) => return Err(e),
            Ok(((lc_hits, lc_times), (ld_hits, ld_times))) => {
                let lin_hits: Vec<GpuHit> = lc_hits.iter().chain(&ld_hits).copied().collect();
                let mismatches = hit_mismatches(&bih_hits, &lin_hits);
                let row = measured(Accel::Linear, [lc_times, ld_times], [&lc_hits, &ld_hits], Some(mismatches));
                if mismatches > 0 {
                    notes.push(format!("size sweep, {n} triangles: {mismatches} of {} rays hit differently with linear and BIH", row.rays));
                }
                let ms = row.median_ms.unwrap_or(0.0);
                if ms > o.linear_cap_ms {
                    let why = format!("the linear series stopped after {n} triangles, whose batches took {ms:.0} ms (cap {:.0} ms, --linear-cap-ms)", o.linear_cap_ms);
                    notes.push(why.clone());
                    linear_capped = Some(why);
                }
                rows.push(row);
            }
        }
    }
    Ok(rows)
}

/// The rows' scenes, each once, in the order they first appear.
fn scene_names(rows: &[HierarchyRow]) -> Vec<&str> {
    let mut names: Vec<&str> = Vec::new();
    for r in rows {
        if !names.contains(&r.scene.as_str()) {
            names.push(&r.scene);
        }
    }
    names
}

fn fmt_opt(v: Option<f64>, digits: usize) -> String {
    v.map_or(String::new(), |x| format!("{x:.digits$}"))
}

impl SweepReport {
    fn header(&self) -> String {
        let o = &self.options;
        let mut s = format!(
            "# strahl bench --sweep {}\n\n{}\n\nReproduce: `{}`\n\n",
            serde_json::to_value(o.kind).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default(),
            self.provenance.line(),
            self.command
        );
        if let Some(partial) = &self.partial {
            s += &format!("**Partial: {partial}.** The sweep was still running when these files were written (each scene's rows are complete; fits and best values cover the scenes done).\n\n");
        }
        if let Some(limit) = self.loop_iteration_limit {
            s += &format!("This device ends shader loops after {limit} iterations per invocation: linear scans that could exceed it are refused, and renders whose measured work per ray could reach it on a path are flagged †.\n\n");
        }
        s
    }

    fn hierarchy_markdown(&self, rows: &[HierarchyRow], best: &[Best], param_name: &str, param: fn(&HierarchyRow) -> u32) -> String {
        let o = &self.options;
        let mut params: Vec<u32> = rows.iter().map(param).collect();
        params.sort_unstable();
        params.dedup();
        let scenes: Vec<&Best> = best.iter().collect();
        let mut s = format!(
            "{}×{}, {} bounces, {} frames per render, median of {} GPU-timed repeats after {} warm-up frames; ms per frame (GPU timestamps). Bold: the scene's best.\n\n| scene | triangles |",
            o.measure.width, o.measure.height, o.measure.bounces, o.measure.frames, o.measure.repeats, o.measure.warmup_frames
        );
        for p in &params {
            s += &format!(" {param_name} {p} |");
        }
        s += "\n|---|---|";
        s += &"---|".repeat(params.len());
        s += "\n";
        let names = scene_names(rows);
        let cell_table = |s: &mut String, value: &dyn Fn(&HierarchyRow) -> String| {
            for name in &names {
                let tri = rows.iter().find(|r| r.scene == *name).map_or(0, |r| r.triangles);
                *s += &format!("| {name} | {tri} |");
                for p in &params {
                    *s += &match rows.iter().find(|r| r.scene == *name && param(r) == *p) {
                        Some(r) => format!(" {} |", value(r)),
                        None => " |".into(),
                    };
                }
                *s += "\n";
            }
        };
        cell_table(&mut s, &|r| {
            let b = scenes.iter().find(|b| b.scene == r.scene).map(|b| b.best);
            match (r.ms_per_frame, &r.refused) {
                (_, Some(_)) => "refused".into(),
                (Some(t), None) if b == Some(param(r)) && !r.loop_limit_risk => format!("**{t:.2}**"),
                (Some(t), None) => format!("{t:.2}{}", if r.loop_limit_risk { " †" } else { "" }),
                (None, None) => String::new(),
            }
        });
        s += "\nTraversal work per ray (nodes visited + triangles tested; camera rays at the render size and one diffuse bounce from each hit; exact):\n\n| scene | triangles |";
        for p in &params {
            s += &format!(" {param_name} {p} |");
        }
        s += "\n|---|---|";
        s += &"---|".repeat(params.len());
        s += "\n";
        cell_table(&mut s, &|r| format!("{:.1}", r.mean_work));
        s += &format!("\n| scene | triangles | log2(triangles) | best {param_name} (time) | ms/frame | repeat spread | smallest {param_name} within 5% | least work per ray | smallest {param_name} within 5% of the least work | face-BIH depth reached at the largest {param_name} |\n|---|---|---|---|---|---|---|---|---|---|\n");
        for b in best {
            let reached = rows.iter().filter(|r| r.scene == b.scene).max_by_key(|r| param(r)).map_or(0, |r| r.tree_depth);
            s += &format!("| {} | {} | {:.2} | {} | {:.2} | {:.0}% | {} | {} | {} | {} |\n", b.scene, b.triangles, (b.triangles as f64).log2(), b.best, b.ms_per_frame, b.spread_percent, b.within_5_percent, b.least_work, b.work_within_5_percent, reached);
        }
        s += "\nRepeat spread: (max − min) / median of the best point's repeats; differences between parameters smaller than it are noise.\n";
        s
    }

    pub fn markdown(&self) -> String {
        let mut s = self.header();
        if !self.depth.is_empty() {
            s += &format!("## BIH max depth\n\nLeaf size {}.\n\n", self.options.bih.leaf_size);
            s += &self.hierarchy_markdown(&self.depth, &self.best_depth, "depth", |r| r.max_depth);
            s += "\n";
            for (fit, what) in [(&self.depth_fit, "best depth"), (&self.depth_fit_within_5_percent, "smallest depth within 5% of the best"), (&self.depth_fit_work, "smallest depth within 5% of the least work per ray (exact)")] {
                if let Some(f) = fit {
                    s += &format!(
                        "Fit of the {what} against log2(triangles) over {} scenes: depth ≈ {:.2} + {:.3} · log2(triangles), r = {:.2}. Logarithmic growth shows as a positive slope with r near 1 (the seed: depth 6 best at ~10k vertices).\n\n",
                        f.points, f.intercept, f.slope, f.r
                    );
                }
            }
        }
        if !self.leaf.is_empty() {
            s += &format!("## Leaf size\n\nMax depth {}.\n\n", self.options.bih.max_depth);
            s += &self.hierarchy_markdown(&self.leaf, &self.best_leaf, "leaf", |r| r.leaf_size);
            s += "\n";
        }
        if !self.split.is_empty() {
            s += &self.split_markdown();
        }
        if !self.size.is_empty() {
            let g = self.options.ray_grid();
            s += &format!(
                "## Scene size: BIH against linear scan (trace-only)\n\nGenerated scenes of random small triangles in a unit box (seed {}; total area about constant, see `size_scene`), default BIH ({}). Each point traces a {g}×{g} camera batch and one diffuse ray from each camera hit (the same rays for both accels), closest hit; time is the sum of the two batches' median GPU dispatch times ({} repeats after one warm-up dispatch), per ray. Work = nodes visited + triangles tested per ray (exact).\n\n\
                 | triangles | BIH ns/ray | linear ns/ray | linear / BIH | BIH work/ray | linear work/ray | rays | hits | linear hit mismatches | BIH build ms | BIH nodes | BIH depth |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
                self.options.size_seed, BihParams::default(), self.options.measure.repeats
            );
            let mut counts: Vec<u64> = self.size.iter().map(|r| r.triangles).collect();
            counts.dedup();
            for n in counts {
                let bih = self.size.iter().find(|r| r.triangles == n && r.accel == "bih");
                let lin = self.size.iter().find(|r| r.triangles == n && r.accel == "linear");
                let show = |r: Option<&SizeRow>, f: fn(&SizeRow) -> Option<f64>, d: usize| match r {
                    Some(r) if r.status == "measured" => fmt_opt(f(r), d),
                    Some(r) => r.status.clone(),
                    None => String::new(),
                };
                let ratio = match (bih.and_then(|r| r.ns_per_ray), lin.and_then(|r| r.ns_per_ray)) {
                    (Some(b), Some(l)) if b > 0.0 => format!("{:.1}", l / b),
                    _ => String::new(),
                };
                let base = bih.or(lin).unwrap();
                s += &format!(
                    "| {n} | {} | {} | {ratio} | {} | {} | {} | {} | {} | {:.1} | {} | {} |\n",
                    show(bih, |r| r.ns_per_ray, 1),
                    show(lin, |r| r.ns_per_ray, 1),
                    show(bih, |r| r.mean_work, 1),
                    show(lin, |r| r.mean_work, 1),
                    base.rays,
                    base.hits,
                    lin.and_then(|r| r.hit_mismatches).map_or(String::new(), |m| m.to_string()),
                    base.bih_build_ms,
                    base.bih_nodes,
                    base.tree_depth
                );
            }
            s += "\n";
            for (accel, f) in &self.size_fits {
                s += &format!("{accel}: {} ≈ {:.2} + {:.3} · {} over {} points with ≥ 1000 triangles (r = {:.2}).\n", f.y, f.intercept, f.slope, f.x, f.points, f.r);
            }
            s += "\nA log–log slope of 1 is O(n) (the linear scan); a slope near 0 is O(log n) (the BIH), whose work per ray is then a straight line against log2(triangles): its slope is the work one doubling of the scene adds.\n\n";
        }
        if !self.notes.is_empty() {
            s += "## Notes\n\n";
            for n in &self.notes {
                s += &format!("- {n}\n");
            }
        }
        s
    }

    /// The split sweep's table: per scene, each heuristic's time, work, build time and tree.
    fn split_markdown(&self) -> String {
        let o = &self.options;
        let mut s = format!(
            "## BIH split heuristic\n\nMax depth {}, leaf size {}; {}×{}, {} bounces, {} frames per render, median of {} GPU-timed repeats after {} warm-up frames. \
             Work per ray: nodes visited + triangles tested over a camera batch and one diffuse bounce from each hit (exact, device-independent). \
             Build: both BIH levels on the CPU. Speedup and work ratio: global over sah (above 1: the SAH tree is better).\n\n\
             | scene | triangles | global ms/frame | sah ms/frame | speedup | global work/ray | sah work/ray | work ratio | global build ms | sah build ms | global nodes | sah nodes | global depth | sah depth |\n\
             |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
            o.bih.max_depth, o.bih.leaf_size, o.measure.width, o.measure.height, o.measure.bounces, o.measure.frames, o.measure.repeats, o.measure.warmup_frames
        );
        for name in scene_names(&self.split) {
            let row = |h: Split| self.split.iter().find(|r| r.scene == name && r.split == h);
            let (Some(g), Some(a)) = (row(Split::Global), row(Split::Sah)) else { continue };
            let time = |r: &HierarchyRow| match (&r.refused, r.ms_per_frame) {
                (Some(_), _) => "refused".to_string(),
                (None, t) => format!("{}{}", fmt_opt(t, 2), if r.loop_limit_risk { " †" } else { "" }),
            };
            let speedup = match (g.ms_per_frame, a.ms_per_frame) {
                (Some(x), Some(y)) if y > 0.0 => format!("{:.2}×", x / y),
                _ => String::new(),
            };
            let work_ratio = if a.mean_work > 0.0 { format!("{:.2}×", g.mean_work / a.mean_work) } else { String::new() };
            s += &format!(
                "| {name} | {} | {} | {} | {speedup} | {:.1} | {:.1} | {work_ratio} | {:.1} | {:.1} | {} | {} | {} | {} |\n",
                g.triangles, time(g), time(a), g.mean_work, a.mean_work, g.bih_build_ms, a.bih_build_ms, g.bih_nodes, a.bih_nodes, g.tree_depth, a.tree_depth
            );
        }
        s + "\n"
    }

    pub fn hierarchy_csv(rows: &[HierarchyRow]) -> String {
        let mut s = String::from("sweep,scene,triangles,vertices,max_depth,leaf_size,split,tree_depth,largest_leaf,bih_nodes,bih_build_ms,frames,ms_per_frame,rays_per_second,mean_work,max_work,loop_limit_risk,refused\n");
        for r in rows {
            s += &format!(
                "{},{},{},{},{},{},{},{},{},{},{:.4},{},{},{},{:.3},{},{},\"{}\"\n",
                r.sweep, r.scene, r.triangles, r.vertices, r.max_depth, r.leaf_size, r.split.name(), r.tree_depth, r.largest_leaf, r.bih_nodes, r.bih_build_ms, r.frames,
                fmt_opt(r.ms_per_frame, 6), fmt_opt(r.rays_per_second, 1), r.mean_work, r.max_work, r.loop_limit_risk, r.refused.as_deref().unwrap_or("").replace('"', "'")
            );
        }
        s
    }

    pub fn size_csv(&self) -> String {
        let mut s = String::from("triangles,accel,status,rays,hits,median_ms,ns_per_ray,mrays_per_second,mean_work,max_work,hit_mismatches,generate_ms,bih_build_ms,bih_nodes,tree_depth,note\n");
        for r in &self.size {
            s += &format!(
                "{},{},{},{},{},{},{},{},{},{},{},{:.3},{:.3},{},{},\"{}\"\n",
                r.triangles, r.accel, r.status, r.rays, r.hits, fmt_opt(r.median_ms, 6), fmt_opt(r.ns_per_ray, 3), fmt_opt(r.mrays_per_second, 4), fmt_opt(r.mean_work, 3),
                r.max_work.map_or(String::new(), |w| w.to_string()), r.hit_mismatches.map_or(String::new(), |m| m.to_string()), r.generate_ms, r.bih_build_ms, r.bih_nodes, r.tree_depth, r.note.replace('"', "'")
            );
        }
        s
    }

    /// Writes `sweep.json`, `sweep.md` and, per sweep run, `sweep-{depth,leaf,split,size}.csv` and
    /// PNG plots into `dir`. Plots that can't be drawn (no font) are skipped with a warning.
    pub fn write(&self, dir: &Path) -> Result<Vec<PathBuf>> {
        let json = serde_json::to_string_pretty(self).map_err(|e| Error::Invalid(format!("serialising the sweep report: {e}")))?;
        let mut files = vec![("sweep.json", json), ("sweep.md", self.markdown())];
        if !self.depth.is_empty() {
            files.push(("sweep-depth.csv", Self::hierarchy_csv(&self.depth)));
        }
        if !self.leaf.is_empty() {
            files.push(("sweep-leaf.csv", Self::hierarchy_csv(&self.leaf)));
        }
        if !self.split.is_empty() {
            files.push(("sweep-split.csv", Self::hierarchy_csv(&self.split)));
        }
        if !self.size.is_empty() {
            files.push(("sweep-size.csv", self.size_csv()));
        }
        let mut written = super::write_text_files(dir, files)?;
        // As in `BenchReport::write`: the charts from the fields sweep.json holds.
        let report = serde_json::to_value(self).map_err(|e| Error::Invalid(format!("serialising the sweep report: {e}")))?;
        written.extend(draw_plots(&report, dir));
        Ok(written)
    }
}

/// The sweep's charts (ms/frame and work per ray against depth, against leaf size; trace time
/// and work per ray against triangles) from a sweep report's JSON: `SweepReport::write`'s own,
/// or a `sweep.json` written before (`strahl plot`). The paths drawn; a chart that can't be
/// drawn is a warning.
pub fn draw_plots(report: &serde_json::Value, dir: &Path) -> Vec<PathBuf> {
    use serde_json::Value;
    let mut written = Vec::new();
    let mut plot = |name: &str, title: &str, x: &str, y: &str, series: Vec<(String, Vec<(f64, f64)>)>, log_x: bool| {
        match crate::plot::lines(&dir.join(name), title, x, y, &series, log_x, true) {
            Ok(()) => written.push(dir.join(name)),
            Err(e) => log::warn!("{name} not written: {e}"),
        }
    };
    let rows = |key: &str| report[key].as_array().map(Vec::as_slice).unwrap_or_default();
    // One series per scene, in the rows' order: (param, value) of each row that has a value.
    let per_scene = |rows: &[Value], param: &str, value: &str| {
        let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
        for r in rows {
            let label = format!("{} ({} tris)", r["scene"].as_str().unwrap_or_default(), r["triangles"]);
            let point = r[param].as_f64().zip(r[value].as_f64());
            match series.iter_mut().find(|s| s.0 == label) {
                Some(s) => s.1.extend(point),
                None => series.push((label, point.into_iter().collect())),
            }
        }
        series
    };
    let (o, device) = (&report["options"], report["device"].as_str().unwrap_or_default());
    let depth = rows("depth");
    if !depth.is_empty() {
        let title = format!("ms/frame vs BIH max depth, {}x{}, {} bounces — {device}", o["width"], o["height"], o["bounces"]);
        plot("sweep-depth.png", &title, "BIH max depth", "ms per frame", per_scene(depth, "max_depth", "ms_per_frame"), false);
        plot("sweep-depth-work.png", "traversal work per ray vs BIH max depth (nodes + triangles)", "BIH max depth", "work per ray", per_scene(depth, "max_depth", "mean_work"), false);
    }
    let leaf = rows("leaf");
    if !leaf.is_empty() {
        // Reports written before the options held their tree (`bih`) named its depth `leaf_max_depth`.
        let depth = if o["bih"].is_null() { &o["leaf_max_depth"] } else { &o["bih"]["max_depth"] };
        let title = format!("ms/frame vs BIH leaf size, depth {depth}, {}x{}, {} bounces — {device}", o["width"], o["height"], o["bounces"]);
        plot("sweep-leaf.png", &title, "leaf size", "ms per frame", per_scene(leaf, "leaf_size", "ms_per_frame"), true);
    }
    let size = rows("size");
    if !size.is_empty() {
        let curves = |value: &str| -> Vec<(String, Vec<(f64, f64)>)> {
            ["bih", "linear"].iter().map(|a| (a.to_string(), size.iter().filter(|r| r["accel"] == *a).filter_map(|r| r["triangles"].as_f64().zip(r[value].as_f64())).collect())).collect()
        };
        let title = format!("trace time per ray vs triangles, BIH and linear scan — {device}");
        plot("sweep-size.png", &title, "triangles", "ns per ray", curves("ns_per_ray"), true);
        plot("sweep-size-work.png", "traversal work per ray vs triangles (nodes + triangles)", "triangles", "work per ray", curves("mean_work"), true);
    }
    written
}
