//! Scenes as strahl sees them: meshes placed by instances, materials, lights and cameras.
//!
//! Loaders (`gltf`, the TOML scene format in `file`, procedural `shapes`) all produce a [`Scene`];
//! the renderers only ever read this form.

pub mod file;
pub mod gltf;
pub mod shapes;

use glam::{Mat4, Vec2, Vec3};
use std::path::Path;

use crate::Error;

/// A triangle mesh in object space. Every vertex has a normal and a texture coordinate
/// (flat normals and zero coordinates when the source has none).
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    pub name: String,
    pub positions: Vec<Vec3>,
    pub normals: Vec<Vec3>,
    pub uvs: Vec<Vec2>,
    /// Vertex indices, counter-clockwise seen from the front.
    pub triangles: Vec<[u32; 3]>,
    /// Material index of every triangle.
    pub triangle_materials: Vec<u32>,
}

/// A mesh placed in the world. Meshes used by several nodes are shared, not copied.
#[derive(Clone, Debug)]
pub struct Instance {
    pub mesh: u32,
    /// Affine object-to-world transform.
    pub object_to_world: Mat4,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MaterialKind {
    /// Lambertian reflection of `base_color`.
    Diffuse,
    /// Perfect specular reflection tinted by `base_color`.
    Mirror,
    /// Smooth dielectric (Fresnel reflection and refraction) with index `ior`, tinted by `base_color`.
    Dielectric,
}

#[derive(Clone, Debug)]
pub struct Material {
    pub name: String,
    pub kind: MaterialKind,
    /// Linear RGB, multiplied by the texture when there is one.
    pub base_color: Vec3,
    pub base_color_texture: Option<u32>,
    /// Emitted radiance, linear RGB (an area light when non-zero). Emits from both sides.
    pub emission: Vec3,
    pub ior: f32,
}

impl Default for Material {
    fn default() -> Self {
        Material {
            name: "default".into(),
            kind: MaterialKind::Diffuse,
            base_color: Vec3::splat(0.8),
            base_color_texture: None,
            emission: Vec3::ZERO,
            ior: 1.5,
        }
    }
}

/// An RGBA8 texture whose colour channels are sRGB-encoded (as glTF base-colour textures are).
#[derive(Clone, Debug)]
pub struct Texture {
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// Row-major, top row first.
    pub texels: Vec<[u8; 4]>,
}

/// A light with no area (KHR_lights_punctual).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PunctualLight {
    /// Radiant intensity in W/sr (glTF candela taken as such), linear RGB.
    Point { position: Vec3, intensity: Vec3 },
    /// Irradiance in W/m² on a surface facing the light; `direction` is where the light travels.
    Directional { direction: Vec3, irradiance: Vec3 },
}

/// A pinhole camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub position: Vec3,
    /// Unit view direction.
    pub forward: Vec3,
    /// Unit up vector, orthogonal to `forward`.
    pub up: Vec3,
    /// Vertical field of view in radians.
    pub yfov: f32,
}

impl Camera {
    /// A camera at `position` looking at `target`, with `up` as a hint.
    pub fn look_at(position: Vec3, target: Vec3, up: Vec3, yfov: f32) -> Camera {
        let forward = (target - position).normalize();
        let right = forward.cross(up).normalize();
        Camera { position, forward, up: right.cross(forward), yfov }
    }
}

/// Render settings a scene file may set as defaults; the CLI overrides them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneSettings {
    pub width: Option<u32>,
    pub height: Option<u32>,
    pub frames: Option<u32>,
    pub bounces: Option<u32>,
    pub seed: Option<u32>,
    pub exposure: Option<f32>,
}

/// The default environment radiance: lights a scene that has no emitter (documented in the README).
pub const DEFAULT_ENVIRONMENT: Vec3 = Vec3::new(1.0, 1.0, 1.0);

#[derive(Clone, Debug, Default)]
pub struct Scene {
    pub meshes: Vec<Mesh>,
    pub instances: Vec<Instance>,
    pub materials: Vec<Material>,
    pub textures: Vec<Texture>,
    pub lights: Vec<PunctualLight>,
    pub cameras: Vec<Camera>,
    /// Radiance of rays that leave the scene, linear RGB.
    pub environment: Vec3,
    pub settings: SceneSettings,
}
