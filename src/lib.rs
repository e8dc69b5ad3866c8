//! strahl: a Vulkan compute path tracer over a two-level bounding interval hierarchy.
//!
//! The library loads scenes ([`scene`]), builds BIHs on the CPU ([`bih`]), and renders with
//! compute shaders ([`render`]) on a Vulkan context it creates or one a host engine owns ([`gpu`]).
//! [`reference`] is a CPU tracer over the same BIH and intersection code, the tests' oracle.

pub mod bih;
pub mod error;
pub mod geometry;
pub mod layout;
pub mod scene;

pub use error::{Error, Result};
