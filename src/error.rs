//! The library's one error type. The CLI prints it as a single line and exits non-zero.

use std::path::PathBuf;

use ash::vk;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    /// A scene file or glTF file is malformed or inconsistent.
    #[error("{path}: {message}")]
    Scene { path: PathBuf, message: String },
    /// A glTF file uses a feature strahl does not implement.
    #[error("{path}: unsupported glTF feature: {feature}")]
    Unsupported { path: PathBuf, feature: String },
    /// Input data that no renderer could use (NaN vertices, bad settings, ...).
    #[error("invalid input: {0}")]
    Invalid(String),
    /// No Vulkan loader, no device, or no device that can run strahl.
    #[error("no usable Vulkan device: {0}")]
    NoDevice(String),
    /// A Vulkan call failed.
    #[error("Vulkan error in {what}: {result}")]
    Vulkan { what: &'static str, result: vk::Result },
    /// GPU memory for a named allocation could not be had.
    #[error("GPU memory for '{name}': {message}")]
    Allocation { name: String, message: String },
    /// The GPU was lost (a crash, hang or driver reset) while it ran a submission of strahl's;
    /// `pass` names the pass in flight as well as strahl can tell (`crate::profile`).
    #[error("GPU device lost while running pass '{pass}'{detail}")]
    DeviceLost { pass: String, detail: String },
    /// The scene exceeds a device limit.
    #[error("scene too big for the GPU: {0}")]
    TooBig(String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Adds the failing call's name to a `vk::Result`.
pub(crate) trait VkContext<T> {
    fn vk(self, what: &'static str) -> Result<T>;
}

impl<T> VkContext<T> for std::result::Result<T, vk::Result> {
    fn vk(self, what: &'static str) -> Result<T> {
        self.map_err(|result| Error::Vulkan { what, result })
    }
}
