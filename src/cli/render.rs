//! `strahl render SCENE -o OUT`: one progressive render to PNG or EXR.

use std::path::{Path, PathBuf};
use std::time::Instant;

use strahl::gpu::{Context, ContextOptions};
use strahl::render::{Accel, NodeMemory, RenderSettings, Renderer, SceneData};
use strahl::scene::effects::EffectMode;
use strahl::scene::Scene;

use super::BihArgs;

#[derive(clap::Args)]
pub struct RenderArgs {
    scene: PathBuf,
    /// Output file: .png (sRGB, tone-mapped) or .exr (linear float).
    #[arg(short, long)]
    output: PathBuf,
    #[arg(long)]
    width: Option<u32>,
    #[arg(long)]
    height: Option<u32>,
    /// Progressive frames, one sample per pixel each.
    #[arg(long)]
    frames: Option<u32>,
    /// Reflections per path, counted as Mitsuba does (max_depth = bounces + 1).
    #[arg(long)]
    bounces: Option<u32>,
    #[arg(long, value_enum, default_value_t = Accel::Bih)]
    accel: Accel,
    /// Where BIH nodes live on the GPU.
    #[arg(long, value_enum, default_value_t = NodeMemory::Storage)]
    nodes: NodeMemory,
    #[command(flatten)]
    bih: BihArgs,
    /// Ray assignment: which invocation traces which pixel (see README).
    #[arg(long, value_enum, default_value_t = strahl::render::Assign::Tiles)]
    assign: strahl::render::Assign,
    /// Sort the assignment keys over the whole image, or only within each workgroup's block, or
    /// bin them within each block by subgroup ballots (no sort).
    #[arg(long, value_enum, default_value_t = Scope::Global)]
    sort_scope: Scope,
    /// Subgroup size the kernels require (VK_EXT_subgroup_size_control; default: the device's
    /// default size; see `strahl info` for the range).
    #[arg(long, value_name = "N")]
    subgroup_size: Option<u32>,
    #[arg(long)]
    seed: Option<u32>,
    /// Vulkan device index (see `strahl info`); default: the first discrete GPU.
    #[arg(long)]
    device: Option<usize>,
    /// Scene camera index (default: the first, or one framing the scene).
    #[arg(long)]
    camera: Option<usize>,
    /// PNG exposure in stops: pixels are scaled by 2^exposure before the tone map.
    #[arg(long)]
    exposure: Option<f32>,
    /// Effects compiled into the render kernel: `auto` only the scene's, `all` the über-kernel.
    #[arg(long, value_enum, default_value_t = EffectMode::Auto)]
    effects: EffectMode,
    /// Russian roulette (unbiased path termination) after the first RR_START bounce rays.
    #[arg(long)]
    rr: bool,
    /// Execution model: `mega`, one dispatch per frame (each invocation follows one path), or
    /// `wavefront`, per-bounce passes over compacted ray queues (Laine et al. 2013).
    #[arg(long, value_enum, default_value_t = strahl::render::ExecutionModel::Mega)]
    kernel: strahl::render::ExecutionModel,
    /// Bounce rays every path casts before Russian roulette may end it (implies --rr).
    #[arg(long, value_name = "S")]
    rr_start: Option<u32>,
}

/// Bounce rays cast before Russian roulette starts, for `--rr` without `--rr-start`: direct
/// light and the first indirect bounce are never cut (pbrt-v4 starts after one bounce ray,
/// Mitsuba 3 after five; docs/results/russian-roulette-lavapipe.md measures 1, 2 and 3).
pub const DEFAULT_RR_START: u32 = 2;

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Scope {
    Global,
    Local,
    Ballot,
}

pub fn run(a: RenderArgs) -> Result<(), strahl::Error> {
    check_output(&a.output)?;
    let scene = Scene::load(&a.scene)?;
    let s = &scene.settings;
    let frames = a.frames.or(s.frames).unwrap_or(16);
    let exposure = a.exposure.or(s.exposure).unwrap_or(0.0);
    let settings = RenderSettings {
        width: a.width.or(s.width).unwrap_or(640),
        height: a.height.or(s.height).unwrap_or(480),
        frames,
        bounces: a.bounces.or(s.bounces).unwrap_or(5),
        seed: a.seed.or(s.seed).unwrap_or(0),
        accel: a.accel,
        nodes: a.nodes,
        camera: scene.camera(a.camera)?,
        tile: (8, 8),
    };
    let data = SceneData::build(&scene, &a.bih.params())?;
    log::info!("{}", data.report);
    let ctx = Context::new(&ContextOptions { device_index: a.device, validation: false })?;
    let mut renderer = Renderer::new(&ctx, data)?;
    renderer.set_effect_mode(a.effects);
    let scope = match a.sort_scope {
        Scope::Global => strahl::render::sort::SortScope::Global,
        Scope::Local => strahl::render::sort::SortScope::Local,
        Scope::Ballot => strahl::render::sort::SortScope::Ballot,
    };
    renderer.set_assignment(a.assign, scope);
    renderer.set_subgroup_size(a.subgroup_size)?;
    log::info!("subgroup size {}{}", renderer.subgroup_size(), if renderer.subgroup_size_required() {
        " (required of every kernel: VK_EXT_subgroup_size_control)"
    } else {
        " (the device's default; no subgroup size control, so the driver picks)"
    });
    let roulette = a.rr_start.or(a.rr.then_some(DEFAULT_RR_START));
    renderer.set_russian_roulette(roulette);
    renderer.set_execution(a.kernel);
    log::info!("effects: {}", renderer.effects().names().join(" "));
    // A persistent pipeline cache makes the next run skip compilation; failing to open one only
    // costs time, so it is a warning, not an error.
    if let Some(dir) = strahl::gpu::pipeline_cache::default_dir() {
        if let Err(e) = renderer.use_disk_cache(&dir) {
            log::warn!("pipeline cache in {}: {e}", dir.display());
        }
    }
    let start = Instant::now();
    let mut bar: Option<indicatif::ProgressBar> = None;
    let (image, stats) = renderer.render(&settings, |done| {
        // A progress bar only for renders that last longer than a second.
        if bar.is_none() && start.elapsed().as_secs_f64() > 1.0 && done < frames {
            let b = indicatif::ProgressBar::new(frames as u64);
            b.set_style(indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {elapsed} (eta {eta})").unwrap());
            bar = Some(b);
        }
        if let Some(b) = &bar {
            b.set_position(done as u64);
        }
    })?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    image.write(&a.output, exposure)?;
    let gpu = stats.gpu_seconds.map(|g| format!(", GPU {g:.3} s")).unwrap_or_default();
    let dropped = if stats.non_finite_samples > 0 { format!(" ({} non-finite samples dropped)", stats.non_finite_samples) } else { String::new() };
    // ms/frame at full precision: ci/effects-gain.sh compares the two effect modes with it.
    let per_frame = stats.gpu_seconds.map(|g| format!(" (GPU {:.4} ms/frame)", g * 1e3 / frames as f64)).unwrap_or_default();
    let effects = format!(", effects {}{per_frame}, pipelines {:.1} ms", a.effects.name(), renderer.pipeline_seconds() * 1e3);
    let effects = match roulette {
        Some(s) => format!("{effects}, Russian roulette after {s} bounce rays ({} bounce rays cast)", stats.rays.bounce),
        None => effects,
    };
    let effects = match a.kernel {
        strahl::render::ExecutionModel::Mega => effects,
        k => format!("{effects}, kernel {}", k.name()),
    };
    eprintln!(
        "{}: {}x{}, {} frames, {} bounces, accel {} on {}: {:.3} s{gpu}{effects}{dropped}",
        a.output.display(), settings.width, settings.height, frames, settings.bounces, a.accel.name(), ctx.info.name, stats.seconds
    );
    Ok(())
}

/// Fails early, before any work, if the output can't be written as asked.
pub fn check_output(path: &Path) -> Result<(), strahl::Error> {
    let ext = path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase());
    if !matches!(ext.as_deref(), Some("png") | Some("exr")) {
        return Err(strahl::Error::Invalid(format!("{}: the output must end in .png or .exr", path.display())));
    }
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if !dir.is_dir() {
        return Err(strahl::Error::Invalid(format!("{}: directory {} does not exist", path.display(), dir.display())));
    }
    Ok(())
}
