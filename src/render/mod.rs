//! Rendering: the scene flattened for the GPU, the GPU renderer and image output.

pub mod assign;
pub mod divergence;
pub mod image;
pub mod renderer;
pub mod scene_data;
pub mod sort;
pub mod wavefront;

pub use assign::Assign;
pub use divergence::Divergence;
pub use image::Image;
pub use renderer::{AutoSample, NodeMemory, RayTotals, RenderSettings, RenderStats, Renderer, TraceSchedule, Variant, AUTO_PERSISTENT_BALANCE, AUTO_PERSISTENT_WORK, DEFAULT_TRACE_REFILL};
pub use scene_data::{Accel, BuildReport, SceneData};
pub use wavefront::ExecutionModel;
