//! `strahl view SCENE`: a live window onto a progressive render (the `viewer` feature).

use std::path::PathBuf;
use std::time::Duration;

use strahl::render::{Accel, NodeMemory, SceneData};
use strahl::scene::effects::EffectMode;
use strahl::scene::Scene;
use strahl::view::ViewOptions;

use super::BihArgs;

const CONTROLS: &str = "Mouse: left drag orbits, right drag or wheel dollies, middle or shift+left drag pans.
Keys: W/A/S/D/Q/E or arrows fly; 1-4 accel bih/faces/objects/linear; N node memory storage/uniform;
[ and ] bounces; F effects auto/all; O ray assignment tiles/bounce/bitpath/morton/terminate/
material/compact; L sort scope global/local/ballot; - and = exposure; R restart; C reset the camera; Esc quits.
The title bar shows samples per pixel, ms/frame and Mrays/s (rays counted on the GPU).";

/// Arguments of `strahl view` (see `CONTROLS` for the mouse and keys).
#[derive(clap::Args)]
#[command(after_help = CONTROLS)]
pub struct ViewArgs {
    scene: PathBuf,
    /// Initial window width (default: the scene's render width, else 640).
    #[arg(long)]
    width: Option<u32>,
    #[arg(long)]
    height: Option<u32>,
    /// Stop accumulating after N samples per pixel (default: never).
    #[arg(long)]
    frames: Option<u32>,
    /// Samples per pixel added each displayed frame.
    #[arg(long, default_value_t = 1)]
    samples_per_frame: u32,
    #[arg(long)]
    bounces: Option<u32>,
    #[arg(long, value_enum, default_value_t = Accel::Bih)]
    accel: Accel,
    #[arg(long, value_enum, default_value_t = NodeMemory::Storage)]
    nodes: NodeMemory,
    #[command(flatten)]
    bih: BihArgs,
    #[arg(long)]
    seed: Option<u32>,
    #[arg(long)]
    device: Option<usize>,
    #[arg(long)]
    camera: Option<usize>,
    /// Exposure in stops.
    #[arg(long)]
    exposure: Option<f32>,
    #[arg(long, value_enum, default_value_t = EffectMode::Auto)]
    effects: EffectMode,
    /// With --frames: once they are accumulated, save the presented image to this PNG and exit.
    #[arg(long, requires = "frames")]
    screenshot: Option<PathBuf>,
    /// With --screenshot: keep the window open this many seconds before exiting.
    #[arg(long, default_value_t = 0.0)]
    hold: f64,
}

pub fn run(a: ViewArgs) -> Result<(), strahl::Error> {
    if let Some(path) = &a.screenshot {
        if path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref() != Some("png") {
            return Err(strahl::Error::Invalid(format!("{}: the screenshot must be a .png", path.display())));
        }
    }
    if a.samples_per_frame == 0 || a.frames == Some(0) {
        return Err(strahl::Error::Invalid("--frames and --samples-per-frame must be at least 1".into()));
    }
    let scene = Scene::load(&a.scene)?;
    let s = &scene.settings;
    let options = ViewOptions {
        title: a.scene.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        width: a.width.or(s.width).unwrap_or(640),
        height: a.height.or(s.height).unwrap_or(480),
        camera: scene.camera(a.camera)?,
        bounces: a.bounces.or(s.bounces).unwrap_or(5),
        seed: a.seed.or(s.seed).unwrap_or(0),
        accel: a.accel,
        nodes: a.nodes,
        effects: a.effects,
        exposure: a.exposure.or(s.exposure).unwrap_or(0.0),
        samples_per_frame: a.samples_per_frame,
        frames: a.frames,
        screenshot: a.screenshot,
        hold: Duration::from_secs_f64(a.hold.max(0.0)),
        device_index: a.device,
    };
    strahl::render::image::check_exposure(options.exposure)?;
    let data = SceneData::build(&scene, &a.bih.params())?;
    log::info!("{}", data.report);
    strahl::view::run(data, options)
}
