//! The thin Vulkan layer: context, buffers, pipelines.

pub mod buffer;
pub mod context;
pub mod pipeline;

pub use buffer::Buffer;
pub use context::{list_devices, Context, ContextOptions, DeviceInfo};
