//! The CPU reference: the GPU's traversal and path tracer, in Rust, over the same
//! [`SceneData`](crate::render::SceneData) (the same BIH nodes, triangle order and intersection
//! test). Tests use it as the oracle.

pub mod path;
pub mod sampling;
pub mod trace;

pub use path::PathTracer;
pub use trace::{exact_closest_hit, exact_triangle, trace_scene, trace_scene_with, trace_scene_work, ExactHit, RefHit, TraversalWork};
