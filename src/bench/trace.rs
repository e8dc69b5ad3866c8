//! `strahl bench --trace`: trace-only throughput on fixed ray batches, in Mrays/s — the unit of
//! the published anchors (Aila & Laine 2009; Ylitie et al. 2017).
//!
//! Batches, per scene at W×H: one pinhole camera ray per pixel centre (closest hit); from every
//! camera hit one cosine-distributed direction about the facing normal, traced as a diffuse
//! bounce (closest hit) and as an ambient-occlusion/shadow ray (any hit, t ≤ 10% of the scene
//! diagonal). Only the dispatch is timed (GPU timestamps), median of repeats after a warm-up
//! that brings the GPU to its sustained clock (`gpu::context::time_at_sustained_clock`); with
//! two backends their repeats alternate in two rounds.
//!
//! With `--backend rtpipeline` the same batches go through the driver's own acceleration
//! structure and ray tracing pipeline instead (`crate::rtpipeline`); with `--backend both`
//! through both, on identical rays and triangles, with the ratio of their Mrays/s and a
//! ray-by-ray cross-check of their hits. The secondary batches start from strahl's camera hits
//! (from the driver's with `rtpipeline` alone).

use glam::{Vec3, Vec4};
use serde::Serialize;

use super::{Provenance, SceneSource};
use crate::bih::BihParams;
use crate::error::Result;
use crate::gpu::Context;
use crate::geometry::Ray;
use crate::layout::{limits, GpuHit, GpuRay};
use crate::reference::{exact_closest_hit, exact_triangle};
use crate::reference::sampling::{pcg_hash, sample_cosine};
use crate::render::{Accel, NodeMemory, Renderer, SceneData, TraceSchedule, AUTO_PERSISTENT_BALANCE, AUTO_PERSISTENT_WORK};
use crate::robust::Robustness;
use crate::rtpipeline::{CrossCheck, RtPipeline, Verdict};

/// Whose traversal `strahl bench --trace` measures.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum Backend {
    /// strahl's own traversal (`--accel`, by default the BIH).
    #[default]
    Bih,
    /// The driver's acceleration structure and ray tracing pipeline (`crate::rtpipeline`).
    Rtpipeline,
    /// Both, on the same batches, with the ratio and the cross-check of their hits.
    Both,
}

impl Backend {
    pub fn strahl(self) -> bool {
        matches!(self, Backend::Bih | Backend::Both)
    }

    pub fn driver(self) -> bool {
        matches!(self, Backend::Rtpipeline | Backend::Both)
    }

    /// The name `--backend` takes.
    pub fn name(self) -> &'static str {
        match self {
            Backend::Bih => "bih",
            Backend::Rtpipeline => "rtpipeline",
            Backend::Both => "both",
        }
    }
}

/// The order of a batch's camera rays in its buffer, which decides the pixels each subgroup
/// traces together (the secondary batches, made from the camera hits, keep it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum RayOrder {
    /// Scanlines: a subgroup of 32 traces a 32×1 strip of pixels.
    #[default]
    Rows,
    /// The renderer's own order: tiles of its default workgroup tile (8×8 pixels, row by row),
    /// each tile's pixels row by row, so that a subgroup of 32 traces an 8×4 block.
    Tiles,
}

impl RayOrder {
    /// The name `--ray-order` takes.
    pub fn name(self) -> &'static str {
        match self {
            RayOrder::Rows => "rows",
            RayOrder::Tiles => "tiles",
        }
    }

    /// Where each pixel of a `width`×`height` image (numbered row by row) comes in this order:
    /// a permutation of 0..width×height.
    pub fn ranks(self, width: u32, height: u32) -> Vec<u32> {
        let (tw, th) = match self {
            RayOrder::Rows => (width.max(1), 1),
            RayOrder::Tiles => crate::render::Variant::default().tile,
        };
        let mut ranks = vec![0; width as usize * height as usize];
        let mut next = 0;
        for ty in (0..height).step_by(th as usize) {
            for tx in (0..width).step_by(tw as usize) {
                for y in ty..(ty + th).min(height) {
                    for x in tx..(tx + tw).min(width) {
                        ranks[(y * width + x) as usize] = next;
                        next += 1;
                    }
                }
            }
        }
        ranks
    }
}

/// `items` sorted by `rank` of their index (a permutation when the ranks are distinct).
fn in_rank_order<T: Copy>(items: &[T], rank: impl Fn(usize) -> u32) -> Vec<T> {
    let mut order: Vec<usize> = (0..items.len()).collect();
    order.sort_unstable_by_key(|&i| rank(i));
    order.into_iter().map(|i| items[i]).collect()
}

#[derive(Clone, Debug, Serialize)]
pub struct TraceRow {
    pub scene: String,
    pub triangles: u64,
    /// `strahl` (its own traversal) or `rtpipeline` (the driver's).
    pub backend: String,
    /// strahl's `--accel`; `driver` for the driver's acceleration structure.
    pub accel: String,
    /// `camera`, `diffuse` or `ao`.
    pub batch: String,
    /// `closest` or `any`.
    pub query: String,
    pub rays: u64,
    pub hits: u64,
    /// strahl's traversal work per ray, exact: BIH nodes visited plus triangles tested, as its
    /// trace kernel counts them (the same on any device), so a change in Mrays/s can be told
    /// from a change in work. None for the driver, which reports no such count.
    pub work_per_ray: Option<f64>,
    /// The node visits of that work, per ray (both levels; the rest are triangle tests), from
    /// the kernel's divergence counters in one more, untimed dispatch of the same rays (a
    /// separate pipeline with the counters compiled in: the timed one has none). None for the
    /// driver and on a device without the subgroup operations the counters need.
    pub nodes_per_ray: Option<f64>,
    /// How evenly the work falls on the lanes of a grid-scheduled subgroup: over every run of
    /// `subgroup_size` consecutive rays (a subgroup of the grid kernel), the mean work per ray
    /// divided by the largest, summed and divided alike (exact, from the kernel's counts). 1 means
    /// every lane works as long as the longest; were a subgroup as slow as its longest ray, the
    /// inverse would be the most that refilling idle lanes (`--trace-schedule persistent`)
    /// could gain. None for the driver.
    pub lane_balance: Option<f64>,
    /// The subgroup size `lane_balance` is of (the renderer's).
    pub subgroup_size: Option<u32>,
    /// How strahl's trace kernel scheduled the rays (`TraceSchedule::name`: `grid` or
    /// `persistent/N`, the schedule that ran, after `auto`'s choice or any fallback); None for
    /// the driver.
    pub schedule: Option<String>,
    /// Under `auto`, what its CPU sample of the batch measured (rays, work per ray, lane
    /// balance), on which it chose `schedule`; None otherwise and for the driver.
    pub auto_sample: Option<crate::render::AutoSample>,
    pub median_ms: f64,
    pub mrays_per_second: f64,
    pub repeat_ms: Vec<f64>,
}

/// strahl's traversal against the driver's on one batch (`--backend both`).
#[derive(Clone, Debug, Serialize)]
pub struct PeerRow {
    pub scene: String,
    pub batch: String,
    pub query: String,
    pub rays: u64,
    pub strahl_mrays_per_second: f64,
    pub driver_mrays_per_second: f64,
    /// strahl's Mrays/s divided by the driver's (above 1: strahl is faster).
    pub ratio: f64,
    pub check: CrossCheck,
}

/// The driver's acceleration structures of one scene (GPU build time, as the driver sized them).
#[derive(Clone, Debug, Serialize)]
pub struct BuildRow {
    pub scene: String,
    pub triangles: u64,
    pub blas: u32,
    pub instances: u64,
    pub build_ms: Option<f64>,
    pub structure_bytes: u64,
}

/// Everything `strahl bench --trace` measured.
#[derive(Clone, Debug, Default, Serialize)]
pub struct TraceReport {
    pub rows: Vec<TraceRow>,
    /// `--backend both`: one row per batch.
    pub peer: Vec<PeerRow>,
    /// The driver's acceleration structure builds (`rtpipeline`, `both`).
    pub builds: Vec<BuildRow>,
    /// Why the driver's peer did not run (`both` on a device without its ray tracing).
    pub peer_skipped: Option<String>,
    /// The driver's statistics (registers, local memory, ...) of each of strahl's trace kernels
    /// that ran a batch, as the first scene it ran on compiled it (Markdown, from
    /// `crate::profile`), where the device offers VK_KHR_pipeline_executable_properties;
    /// captured after that scene's timings.
    pub shader_statistics: Option<String>,
}

/// The median of `times` and the row it makes.
#[allow(clippy::too_many_arguments)]
fn row(scene: &str, triangles: u64, backend: &str, accel: &str, batch: &str, any: bool, rays: usize, hits: &[GpuHit], times: &[f64]) -> TraceRow {
    let mut sorted = times.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let median = sorted[sorted.len() / 2];
    TraceRow {
        scene: scene.into(),
        triangles,
        backend: backend.into(),
        accel: accel.into(),
        batch: batch.into(),
        query: if any { "any" } else { "closest" }.into(),
        rays: rays as u64,
        hits: hits.iter().filter(|h| h.instance != limits::NONE).count() as u64,
        work_per_ray: (backend == "strahl" && !hits.is_empty()).then(|| hits.iter().map(|h| h.work as f64).sum::<f64>() / hits.len() as f64),
        nodes_per_ray: None,
        lane_balance: None,
        subgroup_size: None,
        schedule: None,
        auto_sample: None,
        median_ms: median * 1e3,
        mrays_per_second: rays as f64 / median / 1e6,
        repeat_ms: times.iter().map(|t| t * 1e3).collect(),
    }
}

fn gpu_ray(origin: Vec3, direction: Vec3, tmax: f32) -> GpuRay {
    GpuRay { origin: origin.into(), tmin: 0.0, direction: direction.into(), tmax }
}

/// Camera rays through pixel centres, row by row.
pub fn camera_rays(data: &SceneData, camera: &crate::scene::Camera, width: u32, height: u32) -> Vec<GpuRay> {
    let p = data.frame_params(camera, width, height, 0, 0);
    let (f, r, u) = (Vec3::from(p.camera_forward), Vec3::from(p.camera_right), Vec3::from(p.camera_up));
    (0..height)
        .flat_map(|y| (0..width).map(move |x| (x, y)))
        .map(|(x, y)| {
            let nx = (x as f32 + 0.5) / width as f32 * 2.0 - 1.0;
            let ny = (y as f32 + 0.5) / height as f32 * 2.0 - 1.0;
            gpu_ray(camera.position, f + nx * r - ny * u, f32::INFINITY)
        })
        .collect()
}

/// The world-space hit point and unit geometric normal facing the ray.
pub fn hit_frame(data: &SceneData, ray: &GpuRay, hit: &GpuHit) -> (Vec3, Vec3) {
    let inst = &data.instances[hit.instance as usize];
    let rows = [inst.world_to_object_0, inst.world_to_object_1, inst.world_to_object_2].map(|r| Vec4::from(r).truncate());
    let t = &data.triangle_positions[hit.triangle as usize];
    let [p0, p1, p2] = t.corners();
    let n = (p1 - p0).cross(p2 - p0);
    let mut n = (n.x * rows[0] + n.y * rows[1] + n.z * rows[2]).normalize();
    let d = Vec3::from(ray.direction);
    if n.dot(d) > 0.0 {
        n = -n;
    }
    (Vec3::from(ray.origin) + hit.t * d, n)
}

/// Secondary rays from every camera hit: cosine-distributed about the facing normal, with
/// origins offset by the renderer's epsilon.
pub fn secondary_rays(data: &SceneData, camera: &[GpuRay], hits: &[GpuHit], tmax: f32) -> Vec<GpuRay> {
    let eps = (data.bounds.extent().length() * 1e-5).max(1e-6);
    camera
        .iter()
        .zip(hits)
        .enumerate()
        .filter(|(_, (_, h))| h.instance != limits::NONE)
        .map(|(i, (r, h))| {
            let (p, n) = hit_frame(data, r, h);
            let a = pcg_hash(i as u32 ^ 0x9e37_79b9);
            let b = pcg_hash(a);
            let u = |x: u32| (x >> 8) as f32 / 16_777_216.0;
            gpu_ray(p + eps * n, sample_cosine(n, u(a), u(b)), tmax)
        })
        .collect()
}

/// The batches `run` measures, from the `width`×`height` camera rays row by row and their hits:
/// (name, rays, any hit) for `camera`, `diffuse` and `ao` (AO rays end at `ao_tmax`), in
/// `order`. Every order's batches are the rows order's rays, reordered by their pixel (a
/// secondary ray's is that of the camera hit it starts from; its random direction is drawn by
/// its index in the rows order), so that only which rays share a subgroup changes.
pub fn batches(data: &SceneData, camera: Vec<GpuRay>, hits: &[GpuHit], width: u32, height: u32, order: RayOrder, ao_tmax: f32) -> Vec<(&'static str, Vec<GpuRay>, bool)> {
    let mut batches = vec![
        ("diffuse", secondary_rays(data, &camera, hits, f32::INFINITY), false),
        ("ao", secondary_rays(data, &camera, hits, ao_tmax), true),
    ];
    if order != RayOrder::Rows {
        let ranks = order.ranks(width, height);
        let lit: Vec<usize> = (0..hits.len()).filter(|&i| hits[i].instance != limits::NONE).collect();
        for (_, rays, _) in &mut batches {
            *rays = in_rank_order(rays, |i| ranks[lit[i]]);
        }
        batches.insert(0, ("camera", in_rank_order(&camera, |i| ranks[i]), false));
    } else {
        batches.insert(0, ("camera", camera, false));
    }
    batches
}

/// One backend's hits on a batch and the GPU seconds of its timed dispatches.
type Traced = (Vec<GpuHit>, Vec<f64>);

/// Measures every batch of every scene (files, then generated rooms: [`super::scene_sources`])
/// with `backend`, strahl's BIH built with `bih`.
/// `--backend rtpipeline` on a device without the driver's ray tracing is
/// [`Error::NoDevice`](crate::Error::NoDevice), before anything is measured; `both` there measures strahl alone and says why in `peer_skipped`.
pub fn run(ctx: &Context, scenes: &[SceneSource], settings: &TraceSettings, accel: Accel, mut progress: impl FnMut(&str)) -> Result<TraceReport> {
    let TraceSettings { width, height, repeats, backend, ref bih, schedule, ray_order, robustness } = *settings;
    let mut report = TraceReport::default();
    let missing = if backend.driver() { crate::rtpipeline::unsupported(ctx) } else { None };
    if let (Backend::Rtpipeline, Some(why)) = (backend, &missing) {
        return Err(crate::Error::NoDevice(why.clone()));
    }
    let driver = backend.driver() && missing.is_none();
    report.peer_skipped = missing;
    // The kernels whose statistics `report` holds, by `TraceSchedule::kernel_name`.
    let mut kernels_reported: Vec<&str> = Vec::new();
    for source in scenes {
        let name = source.name();
        let scene = source.load()?;
        progress(&name);
        let camera = scene.camera(None)?;
        let triangles = scene.stats().triangles;
        let data = SceneData::build(&scene, bih)?;
        let ao_tmax = 0.1 * data.bounds.extent().length();
        let mut renderer = if backend.strahl() { Some(Renderer::new(ctx, data.clone())?) } else { None };
        if let Some(r) = &mut renderer {
            r.set_trace_schedule(schedule);
            r.set_robustness(robustness);
        }
        let mut peer = if driver { Some(RtPipeline::new(ctx, &data)?) } else { None };
        // A schedule for each kernel strahl's batches ran here whose statistics are not reported yet.
        let mut scene_ran: Vec<TraceSchedule> = Vec::new();
        if let Some(p) = &peer {
            report.builds.push(BuildRow {
                scene: name.clone(),
                triangles,
                blas: p.blas_count(),
                instances: data.instances.len() as u64,
                build_ms: p.build_seconds().map(|s| s * 1e3),
                structure_bytes: p.structure_bytes(),
            });
        }
        let cam = camera_rays(&data, &camera, width, height);
        let cam_sample: Vec<GpuRay> = cam.iter().take(256).copied().collect();
        let cam_hits = match (&mut renderer, &mut peer) {
            (Some(r), _) => r.trace_timed(&cam, accel, NodeMemory::Storage, false, 1)?.0,
            (None, Some(p)) => p.trace(&cam, false)?,
            (None, None) => unreachable!("a backend runs"),
        };
        let batches = batches(&data, cam, &cam_hits, width, height, ray_order, ao_tmax);
        for (batch, rays, any) in batches {
            // Two rounds alternate the backends, half the repeats each, so that both see the
            // same state of the machine: on the H100 throughput stepped by up to 5× between runs
            // minutes apart as the SM clock idled down between short submissions
            // (docs/results/clocks-h100). Each backend's `trace_timed` now holds the clock up;
            // the alternation guards the ratio against whatever state remains.
            let (mut strahl, mut driver): (Option<Traced>, Option<Traced>) = (None, None);
            for half in [repeats.div_ceil(2), repeats / 2].into_iter().filter(|&h| h > 0) {
                if let Some(r) = &mut renderer {
                    let (hits, times) = r.trace_timed(&rays, accel, NodeMemory::Storage, any, half)?;
                    strahl.get_or_insert_with(|| (hits, Vec::new())).1.extend(times);
                }
                if let Some(p) = &mut peer {
                    let (hits, times) = p.trace_timed(&rays, any, half)?;
                    driver.get_or_insert_with(|| (hits, Vec::new())).1.extend(times);
                }
            }
            if let Some((hits, times)) = &strahl {
                let mut strahl_row = row(&name, triangles, "strahl", accel.name(), batch, any, rays.len(), hits, times);
                if let Some(r) = &mut renderer {
                    let ran = r.last_trace_schedule();
                    let kernel = ran.kernel_name();
                    if !kernels_reported.contains(&kernel) && !scene_ran.iter().any(|s| s.kernel_name() == kernel) {
                        scene_ran.push(ran);
                    }
                    strahl_row.schedule = Some(ran.name());
                    strahl_row.auto_sample = r.last_auto_sample();
                    strahl_row.subgroup_size = Some(r.subgroup_size());
                    strahl_row.lane_balance = lane_balance(hits, r.subgroup_size() as usize);
                    strahl_row.nodes_per_ray = nodes_per_ray(r, &rays, accel, any)?;
                }
                report.rows.push(strahl_row);
            }
            if let Some((hits, times)) = &driver {
                report.rows.push(row(&name, triangles, "rtpipeline", "driver", batch, any, rays.len(), hits, times));
                if let Some((strahl, _)) = &strahl {
                    // Whoever disagrees is judged by the f64 brute force over the whole scene.
                    let mut check = CrossCheck::new(strahl, hits, any);
                    let ray = |i: u64| {
                        Ray::from(&rays[i as usize])
                    };
                    check.judge(any, |i| exact_closest_hit(&data, &ray(i)), |i, triangle, instance| exact_triangle(&data, &ray(i), triangle, instance).map(|(_, m)| m));
                    let n = report.rows.len();
                    let (s, d) = (&report.rows[n - 2], &report.rows[n - 1]);
                    report.peer.push(PeerRow {
                        scene: name.clone(),
                        batch: batch.into(),
                        query: d.query.clone(),
                        rays: rays.len() as u64,
                        strahl_mrays_per_second: s.mrays_per_second,
                        driver_mrays_per_second: d.mrays_per_second,
                        ratio: s.mrays_per_second / d.mrays_per_second,
                        check,
                    });
                }
            }
        }
        // The peer's structures go before the renderer's buffers (both before the next scene's).
        drop(peer);
        drop(renderer);
        if backend.strahl() && ctx.executable_properties.is_some() {
            // Once per kernel: the grid (trace.comp) and the persistent lanes (trace_persistent.comp).
            for ran in scene_ran {
                let stats = kernel_statistics(ctx, data.clone(), accel, ran, robustness, &cam_sample)?;
                report.shader_statistics.get_or_insert_with(String::new).push_str(&format!("Kernel `{}` ({} ran it first, on `{name}`):\n\n{stats}", ran.kernel_name(), ran.name()));
                kernels_reported.push(ran.kernel_name());
            }
        }
    }
    Ok(report)
}

/// The shader statistics of the trace kernel `accel` and `schedule` run on `data`: a fresh
/// renderer compiles its pipeline while a profiler is attached (which captures them), for a
/// few rays, untimed.
fn kernel_statistics(ctx: &Context, data: SceneData, accel: Accel, schedule: TraceSchedule, robustness: Robustness, rays: &[GpuRay]) -> Result<String> {
    let profiler = crate::profile::Profiler::attach(ctx)?;
    let mut renderer = Renderer::new(ctx, data)?;
    renderer.set_trace_schedule(schedule);
    renderer.set_robustness(robustness);
    let traced = renderer.trace(rays, accel, NodeMemory::Storage, false);
    drop(renderer);
    let profile = profiler.finish();
    traced?;
    Ok(profile.shader_statistics_markdown())
}

/// `TraceRow::lane_balance` of `hits` in subgroups of `width` consecutive rays
/// ([`crate::render::renderer::lane_balance`] of their work).
pub fn lane_balance(hits: &[GpuHit], width: usize) -> Option<f64> {
    crate::render::renderer::lane_balance(&hits.iter().map(|h| h.work).collect::<Vec<_>>(), width)
}

/// The node visits per ray of `rays` (see [`TraceRow::nodes_per_ray`]); the renderer's counters
/// are off again afterwards.
fn nodes_per_ray(r: &mut Renderer, rays: &[GpuRay], accel: Accel, any: bool) -> Result<Option<f64>> {
    if rays.is_empty() || r.set_divergence_counters(true).is_err() {
        return Ok(None);
    }
    let traced = r.trace(rays, accel, NodeMemory::Storage, any);
    r.set_divergence_counters(false)?;
    traced?;
    Ok(r.last_trace_divergence().map(|d| d.total().nodes as f64 / rays.len() as f64))
}

pub fn markdown(rows: &[TraceRow]) -> String {
    let mut s = String::from("| scene | triangles | backend | accel | batch | query | rays | hits | work/ray | nodes/ray | lane balance | median ms | Mrays/s |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let work = r.work_per_ray.map_or("–".to_string(), |w| format!("{w:.2}"));
        let nodes = r.nodes_per_ray.map_or("–".to_string(), |w| format!("{w:.2}"));
        let balance = r.lane_balance.map_or("–".to_string(), |b| format!("{b:.3}"));
        s += &format!("| {} | {} | {} | {} | {} | {} | {} | {} | {work} | {nodes} | {balance} | {:.3} | {:.1} |\n", r.scene, r.triangles, r.backend, r.accel, r.batch, r.query, r.rays, r.hits, r.median_ms, r.mrays_per_second);
    }
    s
}

/// Mismatches listed per batch in the Markdown (trace.json lists up to `CrossCheck::MAX_LISTED`).
const MARKDOWN_MISMATCHES: usize = 10;

/// The batch settings a trace report states: W×H rays per batch, timed dispatches per median.
#[derive(Clone, Copy, Debug)]
pub struct TraceSettings {
    pub width: u32,
    pub height: u32,
    pub repeats: u32,
    pub backend: Backend,
    pub bih: BihParams,
    pub schedule: TraceSchedule,
    pub ray_order: RayOrder,
    /// strahl's robustness knobs (`--robustness` gives `Robustness::default()`, the same without
    /// the f64 decision, or `Robustness::fast()`), so the bench shows what the robust tests
    /// cost against the driver.
    /// Secondary batches start from strahl's camera hits under these knobs.
    pub robustness: Robustness,
}

impl TraceReport {
    /// trace.md (provenance, settings, the reproducing command, the tables) and trace.json
    /// (the same, machine-readable) in `dir`; the paths written.
    pub fn write(&self, dir: &std::path::Path, provenance: &Provenance, settings: TraceSettings, command: &str) -> Result<Vec<std::path::PathBuf>> {
        let backend = settings.backend.name();
        let (tile_w, tile_h) = crate::render::Variant::default().tile;
        let ray_order = match settings.ray_order {
            RayOrder::Rows => "rows".to_string(),
            RayOrder::Tiles => format!("{tile_w}×{tile_h} pixel tiles"),
        } + &format!(" (`--ray-order {}`)", settings.ray_order.name());
        let md = format!(
            "# strahl bench --trace\n\n{}\n\n{}×{} rays per batch (camera rays in {}), median of {} timed dispatches, each recorded after untimed ones that hold a GPU at its sustained clock (50 ms of them, a second before the first; none on a CPU device); backend {backend}, whose repeats alternate with the other's in two rounds when both run; strahl's BIH: {}; strahl's robustness: {} (`--robustness`; `robust`: watertight triangle test with its f64 decision, Ize's slab margins, error-bound ray offsets, non-finite rays rejected; `watertight+f32/…`: all of them but the f64 decision, a t within its f32 error bound a miss; `fast`: none of them, Möller–Trumbore); strahl's trace schedule: {} (`grid`: one ray per invocation; `persistent/N`: persistent lanes refilled from a ray queue once N of a subgroup's lanes are idle; `auto/N`: per batch, `persistent/N` where a sample of its subgroups averages at least {AUTO_PERSISTENT_WORK} work per ray with a lane balance below {AUTO_PERSISTENT_BALANCE}, else `grid`; each row's JSON `schedule` says which ran, and `auto_sample` what auto's sample measured). work/ray: strahl's BIH nodes visited plus triangles tested per ray, as its kernel counts them (exact); nodes/ray: the node visits among them (the rest are triangle tests), counted in one more, untimed dispatch; lane balance: over each subgroup of consecutive rays, the mean work per ray ÷ the largest (exact; were a subgroup as slow as its longest ray, its inverse would be the most that refilling idle lanes, `--trace-schedule persistent`, could gain).\n\nReproduce: `{command}`\n\n{}",
            provenance.line(), settings.width, settings.height, ray_order, settings.repeats, settings.bih, settings.robustness.name(), settings.schedule.name(), report_markdown(self)
        );
        #[derive(Serialize)]
        struct File<'a> {
            #[serde(flatten)]
            provenance: &'a Provenance,
            command: &'a str,
            backend: &'a str,
            width: u32,
            height: u32,
            repeats: u32,
            bih: BihParams,
            robustness: String,
            schedule: String,
            ray_order: RayOrder,
            #[serde(flatten)]
            report: &'a TraceReport,
        }
        let json = File { provenance, command, backend, width: settings.width, height: settings.height, repeats: settings.repeats, bih: settings.bih, robustness: settings.robustness.name(), schedule: settings.schedule.name(), ray_order: settings.ray_order, report: self };
        super::write_text_files(dir, vec![("trace.md", md), ("trace.json", serde_json::to_string_pretty(&json).unwrap())])
    }
}

/// The report's tables: every measurement, then (when the driver ran or was skipped) its
/// structures, the strahl ÷ driver ratios with the cross-check, and the mismatches.
pub fn report_markdown(report: &TraceReport) -> String {
    let mut s = markdown(&report.rows);
    if let Some(why) = &report.peer_skipped {
        s += &format!("\nThe driver's ray tracing pipeline (`--backend rtpipeline`) was skipped: {why}.\n");
    }
    if !report.builds.is_empty() {
        s += "\n## The driver's acceleration structures\n\nOne BLAS per mesh (opaque triangles, PREFER_FAST_TRACE, not compacted), one TLAS instance per strahl instance; build time on the GPU.\n\n| scene | triangles | BLAS | instances | build ms | MiB |\n|---|---|---|---|---|---|\n";
        for b in &report.builds {
            let ms = b.build_ms.map_or("-".into(), |m| format!("{m:.3}"));
            s += &format!("| {} | {} | {} | {} | {} | {:.2} |\n", b.scene, b.triangles, b.blas, b.instances, ms, b.structure_bytes as f64 / 1048576.0);
        }
    }
    if !report.peer.is_empty() {
        s += &format!(
            "\n## strahl against the driver, same rays\n\nRatio: strahl's Mrays/s ÷ the driver's. Agreement: rays whose hit/miss agree and, where both hit a closest-hit query, whose triangle or t (within {} relative) agree; any-hit queries compare hit/miss only. Judged: the listed mismatches (up to {}) decided by the exact answer, the f64 brute force over every triangle: how many each side got right.\n\n| scene | batch | query | rays | strahl Mrays/s | driver Mrays/s | strahl ÷ driver | hit/miss agree | both hit | same triangle | triangle or t | agreement | mismatches | judged | strahl right | driver right |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
            CrossCheck::T_TOLERANCE,
            CrossCheck::MAX_LISTED
        );
        for p in &report.peer {
            let c = &p.check;
            let closest = |v: u64| if p.query == "any" { "-".to_string() } else { v.to_string() };
            s += &format!(
                "| {} | {} | {} | {} | {:.1} | {:.1} | {:.3} | {} | {} | {} | {} | {:.5} | {} | {} | {} | {} |\n",
                p.scene, p.batch, p.query, p.rays, p.strahl_mrays_per_second, p.driver_mrays_per_second, p.ratio, c.hit_miss_agree, c.both_hit,
                closest(c.same_triangle), closest(c.hits_agree), c.agreement, c.mismatch_count(), c.judged(), c.strahl_right(), c.driver_right()
            );
        }
        let listed: Vec<&PeerRow> = report.peer.iter().filter(|p| !p.check.mismatches.is_empty()).collect();
        if !listed.is_empty() {
            s += "\n### Mismatches\n\n(t, triangle, instance) of each; 4294967295 is a miss, 4294967294 an any-hit query's unknown triangle. Exact: the f64 brute force's closest hit. Margins: the smallest barycentric, in f64, of each side's hit on its own triangle (negative: outside it; near 0 either way: the ray grazes an edge, where f32 rounding decides).\n\n| scene | batch | ray | strahl | driver | exact | strahl's margin | driver's margin | right |\n|---|---|---|---|---|---|---|---|---|\n";
            for p in listed {
                for m in p.check.mismatches.iter().take(MARKDOWN_MISMATCHES) {
                    let exact = m.exact.map_or("miss".into(), |e| format!("({:.7}, {}, {})", e.t, e.triangle, e.instance));
                    let margin = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2e}"));
                    s += &format!(
                        "| {} | {} | {} | {:?} | {:?} | {exact} | {} | {} | {} |\n",
                        p.scene, p.batch, m.ray, m.strahl, m.driver, margin(m.strahl_margin), margin(m.driver_margin), m.right.map_or("-", Verdict::name)
                    );
                }
                if p.check.mismatch_count() > MARKDOWN_MISMATCHES as u64 {
                    s += &format!("| {} | {} | ... | {} more | | | | | |\n", p.scene, p.batch, p.check.mismatch_count() - MARKDOWN_MISMATCHES as u64);
                }
            }
        }
    }
    if let Some(stats) = &report.shader_statistics {
        s += &format!("\n## strahl's trace kernel\n\nThe driver's shader statistics of each kernel that traced a batch, from the first scene it traced (compiled once more, untimed, with statistics capture).\n\n{stats}");
    }
    s
}
