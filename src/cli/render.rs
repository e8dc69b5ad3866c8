//! `strahl render SCENE -o OUT`: one progressive render to PNG or EXR.

use std::path::{Path, PathBuf};
use std::time::Instant;

use strahl::gpu::{Context, ContextOptions};
use strahl::render::{Renderer, SceneData};
use strahl::scene::Scene;

use super::options::RenderOptions;

#[derive(clap::Args)]
pub struct RenderArgs {
    scene: PathBuf,
    /// Output file: .png (sRGB, tone-mapped) or .exr (linear float).
    #[arg(short, long)]
    output: PathBuf,
    #[command(flatten)]
    render: RenderOptions,
    /// PNG exposure in stops: pixels are scaled by 2^exposure before the tone map.
    #[arg(long)]
    exposure: Option<f32>,
}

pub fn run(a: RenderArgs) -> Result<(), strahl::Error> {
    check_output(&a.output)?;
    let scene = Scene::load(&a.scene)?;
    let settings = a.render.settings(&scene)?;
    let frames = settings.frames;
    let exposure = a.exposure.or(scene.settings.exposure).unwrap_or(0.0);
    // Checked before the render, not only when the image is written at its end.
    strahl::render::image::check_exposure(exposure)?;
    let data = SceneData::build(&scene, &a.render.bih.params())?;
    log::info!("{}", data.report);
    let ctx = Context::new(&ContextOptions { device_index: a.render.device, validation: false })?;
    let mut renderer = Renderer::new(&ctx, data)?;
    a.render.configure(&mut renderer)?;
    let roulette = a.render.roulette();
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
    let effects = format!(", effects {}{per_frame}, pipelines {:.1} ms", a.render.effects.name(), renderer.pipeline_seconds() * 1e3);
    let effects = match roulette {
        Some(s) => format!("{effects}, Russian roulette after {s} bounce rays ({} bounce rays cast)", stats.rays.bounce),
        None => effects,
    };
    let effects = match a.render.kernel {
        strahl::render::ExecutionModel::Mega => effects,
        k => format!("{effects}, kernel {}", k.name()),
    };
    eprintln!(
        "{}: {}x{}, {} frames, {} bounces, accel {} on {}: {:.3} s{gpu}{effects}{dropped}",
        a.output.display(), settings.width, settings.height, frames, settings.bounces, a.render.accel.name(), ctx.info.name, stats.seconds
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
