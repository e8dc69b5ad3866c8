//! The `strahl` command line: a thin layer over the library.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::{Parser, Subcommand};
use strahl::bih::BihParams;
use strahl::gpu::{Context, ContextOptions};
use strahl::render::{Accel, NodeMemory, RenderSettings, Renderer, SceneData};
use strahl::scene::Scene;

#[derive(Parser)]
#[command(name = "strahl", version, about = "A Vulkan compute path tracer over a bounding interval hierarchy")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(clap::Args, Clone)]
struct BihArgs {
    /// BIH max depth (the traversal stack size, a specialization constant).
    #[arg(long = "bih-depth", default_value_t = BihParams::default().max_depth)]
    depth: u32,
    /// Largest number of primitives a BIH leaf holds above the max depth.
    #[arg(long = "leaf-size", default_value_t = BihParams::default().leaf_size)]
    leaf_size: u32,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene (.toml, .gltf, .glb) to a PNG or EXR file.
    Render {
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
    },
    /// List Vulkan devices and their limits; with a scene, print its statistics and BIH build.
    Info {
        scene: Option<PathBuf>,
        #[command(flatten)]
        bih: BihArgs,
        #[arg(long)]
        device: Option<usize>,
    },
}

fn main() -> ExitCode {
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("warn"))
        .format_timestamp(None)
        .format_target(false)
        .init();
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("strahl: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<(), strahl::Error> {
    match cli.command {
        Command::Render { scene, output, width, height, frames, bounces, accel, nodes, bih, seed, device, camera, exposure } => {
            check_output(&output)?;
            let scene_path = scene;
            let scene = Scene::load(&scene_path)?;
            let s = &scene.settings;
            let width = width.or(s.width).unwrap_or(640);
            let height = height.or(s.height).unwrap_or(480);
            let frames = frames.or(s.frames).unwrap_or(16);
            let exposure = exposure.or(s.exposure).unwrap_or(0.0);
            let settings = RenderSettings {
                width,
                height,
                frames,
                bounces: bounces.or(s.bounces).unwrap_or(5),
                seed: seed.or(s.seed).unwrap_or(0),
                accel,
                nodes,
                camera: scene.camera(camera)?,
                tile: (8, 8),
            };
            let data = SceneData::build(&scene, &BihParams { max_depth: bih.depth, leaf_size: bih.leaf_size })?;
            log::info!("{}", data.report);
            let ctx = Context::new(&ContextOptions { device_index: device, validation: false })?;
            let mut renderer = Renderer::new(&ctx, data)?;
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
            image.write(&output, exposure)?;
            let gpu = stats.gpu_seconds.map(|g| format!(", GPU {:.3} s", g)).unwrap_or_default();
            eprintln!(
                "{}: {}x{}, {} frames, {} bounces, accel {} on {}: {:.3} s{gpu}{}",
                output.display(), width, height, frames, settings.bounces, accel.name(), ctx.info.name, stats.seconds,
                if stats.non_finite_samples > 0 { format!(" ({} non-finite samples dropped)", stats.non_finite_samples) } else { String::new() }
            );
            drop(renderer);
            Ok(())
        }
        Command::Info { scene, bih, device } => {
            match strahl::gpu::list_devices() {
                Ok(devices) => {
                    for (i, d) in devices.iter().enumerate() {
                        println!("device {i}: {d}");
                    }
                    if let Some(i) = device {
                        if i >= devices.len() {
                            return Err(strahl::Error::NoDevice(format!("--device {i}: only {} device(s) present", devices.len())));
                        }
                    }
                }
                Err(e) if scene.is_some() => println!("no Vulkan devices: {e}"),
                Err(e) => return Err(e),
            }
            if let Some(path) = scene {
                let scene = Scene::load(&path)?;
                println!("\n{}:\n{}", path.display(), scene.stats());
                let data = SceneData::build(&scene, &BihParams { max_depth: bih.depth, leaf_size: bih.leaf_size })?;
                println!("{}", data.report);
            }
            Ok(())
        }
    }
}

/// Fails early, before any work, if the output can't be written as asked.
fn check_output(path: &Path) -> Result<(), strahl::Error> {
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
