//! A large generated scene for the assignment table (issue 3 asks for one of at least 1M
//! triangles beside the seed's 60 to ~10k vertices): the seed's `base` room, lit by its ceiling
//! panel, with a cloud of random small triangles filling its middle, a third of them glass and
//! a sixth mirrors, so paths scatter diffusely, reflect and refract — the diffuse-and-glass mix
//! whose divergence reassignment is meant to cut.

use std::path::Path;

use glam::{Mat4, Vec3};

use crate::error::{Error, Result};
use crate::scene::{shapes, Instance, Material, MaterialKind, Scene};

/// `base.toml` from `scene_dir` plus `triangles` random triangles (deterministic for `seed`).
pub fn room_with_cloud(scene_dir: &Path, triangles: u32, seed: u64) -> Result<Scene> {
    let base = scene_dir.join("base.toml");
    let mut scene = Scene::load(&base).map_err(|e| match e {
        Error::Io { source, .. } => Error::Invalid(format!("room+{triangles} is built on {}, which can't be read ({source}); --scene-dir names the seed scenes' folder", base.display())),
        e => e,
    })?;
    let room = scene.world_bounds();
    let first = scene.materials.len() as u32;
    scene.materials.push(Material { name: "cloud diffuse".into(), kind: MaterialKind::Diffuse, base_color: Vec3::new(0.7, 0.6, 0.5), ..Material::default() });
    scene.materials.push(Material { name: "cloud glass".into(), kind: MaterialKind::Dielectric, base_color: Vec3::ONE, ior: 1.5, ..Material::default() });
    scene.materials.push(Material { name: "cloud mirror".into(), kind: MaterialKind::Mirror, base_color: Vec3::splat(0.9), ..Material::default() });
    // As in the size sweep: corners in a cube of side ∝ 1/√n keep the cloud's total area, hence
    // how often a ray meets it, about the same at every count.
    let edge = (6.0 / (triangles.max(1) as f32).sqrt()).min(0.5);
    let mut cloud = shapes::random_triangles(triangles, edge, seed, first)?;
    cloud.name = format!("cloud of {triangles} triangles");
    for (i, m) in cloud.triangle_materials.iter_mut().enumerate() {
        *m = first + [0, 1, 0, 2, 0, 1][i % 6];
    }
    // The unit box, scaled to the middle half of the room.
    let transform = Mat4::from_translation(room.center()) * Mat4::from_scale(0.5 * (room.max - room.min));
    scene.meshes.push(cloud);
    scene.instances.push(Instance { mesh: scene.meshes.len() as u32 - 1, object_to_world: transform });
    Ok(scene)
}
