//! Rendering: the scene flattened for the GPU, the GPU renderer and image output.

pub mod assign;
pub mod image;
pub mod renderer;
pub mod scene_data;
pub mod sort;

pub use assign::Assign;
pub use image::Image;
pub use renderer::{NodeMemory, RayTotals, RenderSettings, RenderStats, Renderer, Variant};
pub use scene_data::{Accel, BuildReport, SceneData};
