//! strahl: a Vulkan compute path tracer over a two-level bounding interval hierarchy.
//!
//! The library loads scenes ([`scene`]), builds BIHs on the CPU ([`bih`]), and renders with
//! compute shaders ([`render`]) on a Vulkan context it creates or one a host engine owns ([`gpu`]).
//! [`reference`](mod@reference) is a CPU tracer over the same BIH and intersection code, the tests' oracle.

// `!(a > b)` is how strahl rejects NaN along with the ordered failure (the comparison is false
// for NaN); rewriting it with `partial_cmp` would hide that intent, not clarify it.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod bench;
pub mod bih;
pub mod error;
pub mod embed;
pub mod geometry;
/// Every struct, binding and constant that crosses to the GPU: the single source of truth that
/// `build.rs` turns into `layout.glsl` (see the file's header).
pub mod layout;
pub mod plot;
pub mod profile;
pub mod scene;
pub mod gpu;
pub mod reference;
pub mod render;
pub mod rtpipeline;
#[cfg(feature = "viewer")]
pub mod view;
pub mod robust;
pub mod accuracy;

pub use error::{Error, Result};
