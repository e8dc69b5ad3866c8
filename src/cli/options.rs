//! The render options `strahl render` and `strahl profile` share: one definition, so the two
//! commands can't drift apart in what a flag means or defaults to.

use strahl::render::sort::SortScope;
use strahl::render::{Accel, Assign, ExecutionModel, NodeMemory, RenderSettings, Renderer};
use strahl::scene::effects::EffectMode;
use strahl::scene::Scene;

use super::BihArgs;

/// Bounce rays cast before Russian roulette starts, for `--rr` without `--rr-start`: direct
/// light and the first indirect bounce are never cut (pbrt-v4 starts after one bounce ray,
/// Mitsuba 3 after five; docs/results/russian-roulette-lavapipe.md measures 1, 2 and 3).
pub const DEFAULT_RR_START: u32 = 2;

#[derive(clap::Args)]
pub struct RenderOptions {
    #[arg(long)]
    pub width: Option<u32>,
    #[arg(long)]
    pub height: Option<u32>,
    /// Progressive frames, one sample per pixel each.
    #[arg(long)]
    pub frames: Option<u32>,
    /// Reflections per path, counted as Mitsuba does (max_depth = bounces + 1).
    #[arg(long)]
    pub bounces: Option<u32>,
    #[arg(long, value_enum, default_value_t = Accel::Bih)]
    pub accel: Accel,
    /// Where BIH nodes live on the GPU.
    #[arg(long, value_enum, default_value_t = NodeMemory::Storage)]
    pub nodes: NodeMemory,
    #[command(flatten)]
    pub bih: BihArgs,
    /// Ray assignment: which invocation traces which pixel (see README).
    #[arg(long, value_enum, default_value_t = Assign::Tiles)]
    pub assign: Assign,
    /// Sort the assignment keys over the whole image, or only within each workgroup's block, or
    /// bin them within each block by subgroup ballots (no sort).
    #[arg(long, value_enum, default_value_t = Scope::Global)]
    pub sort_scope: Scope,
    /// Subgroup size the kernels require (VK_EXT_subgroup_size_control; default: the device's
    /// default size; see `strahl info` for the range).
    #[arg(long, value_name = "N")]
    pub subgroup_size: Option<u32>,
    #[arg(long)]
    pub seed: Option<u32>,
    /// Vulkan device index (see `strahl info`); default: the first discrete GPU.
    #[arg(long)]
    pub device: Option<usize>,
    /// Scene camera index (default: the first, or one framing the scene).
    #[arg(long)]
    pub camera: Option<usize>,
    /// Effects compiled into the render kernel: `auto` only the scene's, `all` the über-kernel.
    #[arg(long, value_enum, default_value_t = EffectMode::Auto)]
    pub effects: EffectMode,
    /// Russian roulette (unbiased path termination) after the first RR_START bounce rays.
    #[arg(long)]
    pub rr: bool,
    /// Bounce rays every path casts before Russian roulette may end it (implies --rr).
    #[arg(long, value_name = "S")]
    pub rr_start: Option<u32>,
    /// Execution model: `mega`, one dispatch per frame (each invocation follows one path), or
    /// `wavefront`, per-bounce passes over compacted ray queues (Laine et al. 2013).
    #[arg(long, value_enum, default_value_t = ExecutionModel::Mega)]
    pub kernel: ExecutionModel,
}

/// `--sort-scope` (clap's spelling of `SortScope`).
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Scope {
    Global,
    Local,
    Ballot,
}

impl RenderOptions {
    /// The settings of one render of `scene`: these flags, else the scene file's `[render]`
    /// table, else the defaults (640×480, 16 frames, 5 bounces, seed 0).
    pub fn settings(&self, scene: &Scene) -> Result<RenderSettings, strahl::Error> {
        let s = &scene.settings;
        Ok(RenderSettings {
            width: self.width.or(s.width).unwrap_or(640),
            height: self.height.or(s.height).unwrap_or(480),
            frames: self.frames.or(s.frames).unwrap_or(16),
            bounces: self.bounces.or(s.bounces).unwrap_or(5),
            seed: self.seed.or(s.seed).unwrap_or(0),
            accel: self.accel,
            nodes: self.nodes,
            camera: scene.camera(self.camera)?,
            tile: (8, 8),
        })
    }

    /// Russian roulette's start, or None when it is off.
    pub fn roulette(&self) -> Option<u32> {
        self.rr_start.or(self.rr.then_some(DEFAULT_RR_START))
    }

    /// Sets the renderer's effects, assignment, subgroup size, roulette and kernel.
    pub fn configure(&self, renderer: &mut Renderer) -> Result<(), strahl::Error> {
        renderer.set_effect_mode(self.effects);
        let scope = match self.sort_scope {
            Scope::Global => SortScope::Global,
            Scope::Local => SortScope::Local,
            Scope::Ballot => SortScope::Ballot,
        };
        renderer.set_assignment(self.assign, scope);
        renderer.set_subgroup_size(self.subgroup_size)?;
        log::info!("subgroup size {}{}", renderer.subgroup_size(), if renderer.subgroup_size_required() {
            " (required of every kernel: VK_EXT_subgroup_size_control)"
        } else {
            " (the device's default; no subgroup size control, so the driver picks)"
        });
        renderer.set_russian_roulette(self.roulette());
        renderer.set_execution(self.kernel);
        log::info!("effects: {}", renderer.effects().names().join(" "));
        Ok(())
    }
}
