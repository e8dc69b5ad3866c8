//! The thin Vulkan layer: context, buffers, pipelines.

pub mod buffer;
pub mod context;
pub mod pipeline;
pub mod pipeline_cache;

pub use buffer::Buffer;
pub use context::{list_devices, Context, ContextExtensions, ContextOptions, DeviceInfo, RawContext};
