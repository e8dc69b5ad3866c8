//! Scenes as strahl sees them: meshes placed by instances, materials, lights and cameras.
//!
//! Loaders (`gltf`, the TOML scene format in `file`, procedural `shapes`) all produce a [`Scene`];
//! the renderers only ever read this form.

pub mod effects;
pub mod file;
pub mod gltf;
pub mod shapes;

use glam::{Mat4, Vec2, Vec3};
use std::path::Path;

use crate::geometry::Aabb;
use crate::Error;

/// A triangle mesh in object space.
///
/// `normals` and `uvs` are either empty or one per position. Empty `normals` means flat shading
/// (the geometric normal is used, so a box needs only its 8 corners); empty `uvs` means (0, 0).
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

impl Mesh {
    /// Object-space bounds of all positions (`Aabb::EMPTY` for an empty mesh).
    pub fn bounds(&self) -> Aabb {
        Aabb::from_points(self.positions.iter().copied())
    }
}

/// Counts shown by `strahl info SCENE`. Per-instance counts reflect what the renderer traces;
/// `unique_triangles` reflects what it stores.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneStats {
    /// Sum over instances of their mesh's position count.
    pub vertices: u64,
    /// Sum over instances of their mesh's triangle count.
    pub triangles: u64,
    /// Sum over meshes of their triangle count (each mesh stored once however often placed).
    pub unique_triangles: u64,
    /// Number of instances.
    pub objects: u32,
    pub meshes: u32,
    pub materials: u32,
    pub textures: u32,
    pub punctual_lights: u32,
    /// Sum over instances of the triangles whose material emits.
    pub emissive_triangles: u64,
    pub cameras: u32,
}

impl std::fmt::Display for SceneStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let rows: [(&str, String); 10] = [
            ("objects", self.objects.to_string()),
            ("meshes", self.meshes.to_string()),
            ("triangles", self.triangles.to_string()),
            ("unique triangles", self.unique_triangles.to_string()),
            ("vertices", self.vertices.to_string()),
            ("materials", self.materials.to_string()),
            ("textures", self.textures.to_string()),
            ("emissive triangles", self.emissive_triangles.to_string()),
            ("punctual lights", self.punctual_lights.to_string()),
            ("cameras", self.cameras.to_string()),
        ];
        // Right-align the numbers so columns of digits line up in a terminal.
        let width = rows.iter().map(|(_, v)| v.len()).max().unwrap_or(0);
        for (i, (label, value)) in rows.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{:<20}{:>width$}", label, value, width = width)?;
        }
        Ok(())
    }
}

/// Vertical field of view of the camera made up for scenes without one.
pub const DEFAULT_YFOV: f32 = std::f32::consts::FRAC_PI_4;

fn finite3(v: Vec3) -> bool {
    v.is_finite()
}

/// A non-negative, finite colour (radiance, albedo, intensity).
fn colour_ok(v: Vec3) -> bool {
    v.is_finite() && v.min_element() >= 0.0
}

impl Scene {
    /// Loads a glTF 2.0 file (`.gltf`, `.glb`) or a strahl scene file (`.toml`), chosen by the
    /// extension, and validates the result.
    pub fn load(path: &Path) -> Result<Scene, Error> {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        let scene = match ext.as_deref() {
            Some("gltf") | Some("glb") => self::gltf::import(path)?,
            Some("toml") => self::file::import(path)?,
            other => {
                let what = match other {
                    Some(e) => format!("unknown scene file extension '.{e}'"),
                    None => "scene file has no extension".to_string(),
                };
                return Err(Error::Scene {
                    path: path.to_path_buf(),
                    message: format!("{what}; expected .gltf, .glb or .toml"),
                });
            }
        };
        scene.validate()?;
        Ok(scene)
    }

    /// Checks everything a renderer relies on without re-checking: finite geometry, transforms,
    /// material values and lights, and every index in range. Empty meshes are allowed.
    pub fn validate(&self) -> Result<(), Error> {
        let bad = |m: String| Err(Error::Invalid(m));
        for (mi, mesh) in self.meshes.iter().enumerate() {
            let name = || format!("mesh {mi} '{}'", mesh.name);
            let n = mesh.positions.len();
            if let Some(i) = mesh.positions.iter().position(|p| !finite3(*p)) {
                return bad(format!("{}: position {i} is not finite ({})", name(), mesh.positions[i]));
            }
            if !mesh.normals.is_empty() && mesh.normals.len() != n {
                return bad(format!("{}: {} normals for {n} positions", name(), mesh.normals.len()));
            }
            if let Some(i) = mesh.normals.iter().position(|p| !finite3(*p)) {
                return bad(format!("{}: normal {i} is not finite ({})", name(), mesh.normals[i]));
            }
            if !mesh.uvs.is_empty() && mesh.uvs.len() != n {
                return bad(format!("{}: {} texture coordinates for {n} positions", name(), mesh.uvs.len()));
            }
            if let Some(i) = mesh.uvs.iter().position(|p| !p.is_finite()) {
                return bad(format!("{}: texture coordinate {i} is not finite ({})", name(), mesh.uvs[i]));
            }
            if mesh.triangle_materials.len() != mesh.triangles.len() {
                return bad(format!(
                    "{}: {} triangle materials for {} triangles",
                    name(),
                    mesh.triangle_materials.len(),
                    mesh.triangles.len()
                ));
            }
            if let Some(t) = mesh.triangles.iter().position(|t| t.iter().any(|&v| v as usize >= n)) {
                return bad(format!(
                    "{}: triangle {t} {:?} indexes past its {n} vertices",
                    name(),
                    mesh.triangles[t]
                ));
            }
            if let Some(t) = mesh.triangle_materials.iter().position(|&m| m as usize >= self.materials.len()) {
                return bad(format!(
                    "{}: triangle {t} uses material {} but the scene has {} materials",
                    name(),
                    mesh.triangle_materials[t],
                    self.materials.len()
                ));
            }
        }
        for (ii, inst) in self.instances.iter().enumerate() {
            if inst.mesh as usize >= self.meshes.len() {
                return bad(format!(
                    "instance {ii} references mesh {} but the scene has {} meshes",
                    inst.mesh,
                    self.meshes.len()
                ));
            }
            let m = inst.object_to_world;
            if !m.is_finite() {
                return bad(format!("instance {ii} (mesh {}): transform is not finite", inst.mesh));
            }
            // The renderers transform rays into object space, so they need an affine, invertible
            // matrix; a projective last row or zero scale would silently break traversal.
            if m.row(3) != glam::Vec4::W {
                return bad(format!("instance {ii} (mesh {}): transform is not affine", inst.mesh));
            }
            let det = m.determinant();
            if det == 0.0 || !det.is_finite() || !m.inverse().is_finite() {
                return bad(format!("instance {ii} (mesh {}): transform is not invertible", inst.mesh));
            }
        }
        for (mi, mat) in self.materials.iter().enumerate() {
            let name = || format!("material {mi} '{}'", mat.name);
            if !colour_ok(mat.base_color) {
                return bad(format!("{}: base colour {} must be finite and non-negative", name(), mat.base_color));
            }
            if !colour_ok(mat.emission) {
                return bad(format!("{}: emission {} must be finite and non-negative", name(), mat.emission));
            }
            if !(mat.ior.is_finite() && mat.ior > 0.0) {
                return bad(format!("{}: index of refraction {} must be finite and positive", name(), mat.ior));
            }
            if let Some(t) = mat.base_color_texture {
                if t as usize >= self.textures.len() {
                    return bad(format!(
                        "{}: texture {t} but the scene has {} textures",
                        name(),
                        self.textures.len()
                    ));
                }
            }
        }
        for (ti, tex) in self.textures.iter().enumerate() {
            if tex.width == 0 || tex.height == 0 || tex.texels.len() as u64 != tex.width as u64 * tex.height as u64 {
                return bad(format!(
                    "texture {ti} '{}': {} texels for {}x{}",
                    tex.name,
                    tex.texels.len(),
                    tex.width,
                    tex.height
                ));
            }
        }
        for (li, light) in self.lights.iter().enumerate() {
            let ok = match *light {
                PunctualLight::Point { position, intensity } => finite3(position) && colour_ok(intensity),
                PunctualLight::Directional { direction, irradiance } => {
                    direction.is_finite() && direction.length_squared() > 0.0 && colour_ok(irradiance)
                }
            };
            if !ok {
                return bad(format!("light {li}: {light:?} has a non-finite, negative or zero value"));
            }
        }
        for (ci, cam) in self.cameras.iter().enumerate() {
            let ok = finite3(cam.position)
                && finite3(cam.forward)
                && finite3(cam.up)
                && cam.forward.length_squared() > 0.0
                && cam.up.length_squared() > 0.0
                && cam.yfov > 0.0
                && cam.yfov < std::f32::consts::PI;
            if !ok {
                return bad(format!("camera {ci}: {cam:?} is degenerate or not finite"));
            }
        }
        if !colour_ok(self.environment) {
            return bad(format!("environment {} must be finite and non-negative", self.environment));
        }
        Ok(())
    }

    /// World-space bounds of every instance (each mesh's box transformed; conservative for
    /// rotated instances). `Aabb::EMPTY` when nothing is placed.
    pub fn world_bounds(&self) -> Aabb {
        self.instances.iter().fold(Aabb::EMPTY, |b, inst| match self.meshes.get(inst.mesh as usize) {
            Some(mesh) => b.union(mesh.bounds().transformed(&inst.object_to_world)),
            None => b,
        })
    }

    /// Camera `index`; with `None` the scene's first camera, or — when it has none — one that
    /// frames [`Scene::world_bounds`]: on the +Z side of the bounds' centre looking along −Z,
    /// up +Y, vertical fov 45°, far enough that the bounding sphere fits the vertical fov.
    pub fn camera(&self, index: Option<usize>) -> Result<Camera, Error> {
        match index {
            Some(i) => self.cameras.get(i).copied().ok_or_else(|| {
                Error::Invalid(format!("camera {i} requested but the scene has {} camera(s)", self.cameras.len()))
            }),
            None => Ok(self.cameras.first().copied().unwrap_or_else(|| self.framing_camera())),
        }
    }

    /// The made-up camera of [`Scene::camera`].
    fn framing_camera(&self) -> Camera {
        let bounds = self.world_bounds();
        let (center, mut radius) = if bounds.is_empty() {
            (Vec3::ZERO, 1.0)
        } else {
            (bounds.center(), 0.5 * bounds.extent().length())
        };
        if radius <= 0.0 || !radius.is_finite() {
            // A single point (or absurd bounds) still deserves a usable camera.
            radius = 1.0;
        }
        // A sphere of radius r seen from distance d subtends a half-angle asin(r / d); making that
        // half the fov puts the whole sphere (hence every corner of the box) inside the frustum.
        let distance = radius / (0.5 * DEFAULT_YFOV).sin();
        Camera { position: center + Vec3::Z * distance, forward: -Vec3::Z, up: Vec3::Y, yfov: DEFAULT_YFOV }
    }

    /// True when anything emits: a punctual light, or a placed triangle whose material has
    /// non-zero emission. Used to decide whether the default environment must light the scene.
    pub fn has_emitters(&self) -> bool {
        if !self.lights.is_empty() {
            return true;
        }
        let emissive = self.emissive_materials();
        let mut checked = vec![false; self.meshes.len()];
        for inst in &self.instances {
            let m = inst.mesh as usize;
            if m >= self.meshes.len() || checked[m] {
                continue;
            }
            checked[m] = true;
            if self.meshes[m].triangle_materials.iter().any(|&t| emissive.get(t as usize).copied().unwrap_or(false)) {
                return true;
            }
        }
        false
    }

    fn emissive_materials(&self) -> Vec<bool> {
        self.materials.iter().map(|m| m.emission.max_element() > 0.0).collect()
    }

    /// The same scene with every instance's triangles copied into world space: one mesh placed
    /// once by the identity (`Instances::Flatten`). Positions are transformed in f64 and rounded
    /// once; normals by the inverse transpose, not renormalised (the shaders interpolate and then
    /// normalise, which commutes with a linear map); a mirroring transform's triangles get two
    /// corners swapped so their front faces stay front faces (what `FLIP_WINDING` does for an
    /// instance). Instances of empty meshes contribute nothing. Materials, textures, lights,
    /// cameras and settings are shared unchanged.
    pub fn flattened(&self) -> Scene {
        let mut flat = Mesh { name: "flattened".into(), ..Mesh::default() };
        let smooth = self.instances.iter().any(|i| !self.meshes[i.mesh as usize].normals.is_empty());
        let textured = self.instances.iter().any(|i| !self.meshes[i.mesh as usize].uvs.is_empty());
        for inst in &self.instances {
            let mesh = &self.meshes[inst.mesh as usize];
            let m = inst.object_to_world.as_dmat4();
            let normal_matrix = glam::DMat3::from_mat4(m).inverse().transpose();
            let base = flat.positions.len() as u32;
            flat.positions.extend(mesh.positions.iter().map(|p| m.transform_point3(p.as_dvec3()).as_vec3()));
            if smooth {
                if mesh.normals.is_empty() {
                    // Zero: the shaders fall back to the geometric normal, as for a flat mesh.
                    flat.normals.extend(std::iter::repeat(Vec3::ZERO).take(mesh.positions.len()));
                } else {
                    flat.normals.extend(mesh.normals.iter().map(|n| (normal_matrix * n.as_dvec3()).as_vec3()));
                }
            }
            if textured {
                if mesh.uvs.is_empty() {
                    flat.uvs.extend(std::iter::repeat(Vec2::ZERO).take(mesh.positions.len()));
                } else {
                    flat.uvs.extend_from_slice(&mesh.uvs);
                }
            }
            let mirrored = m.determinant() < 0.0;
            flat.triangles.extend(mesh.triangles.iter().map(|&[a, b, c]| {
                if mirrored { [base + a, base + c, base + b] } else { [base + a, base + b, base + c] }
            }));
            flat.triangle_materials.extend_from_slice(&mesh.triangle_materials);
        }
        Scene {
            meshes: vec![flat],
            instances: vec![Instance { mesh: 0, object_to_world: Mat4::IDENTITY }],
            materials: self.materials.clone(),
            textures: self.textures.clone(),
            lights: self.lights.clone(),
            cameras: self.cameras.clone(),
            environment: self.environment,
            settings: self.settings.clone(),
        }
    }

    pub fn stats(&self) -> SceneStats {
        let emissive = self.emissive_materials();
        let emissive_per_mesh: Vec<u64> = self
            .meshes
            .iter()
            .map(|m| m.triangle_materials.iter().filter(|&&t| emissive.get(t as usize).copied().unwrap_or(false)).count() as u64)
            .collect();
        let mut s = SceneStats {
            unique_triangles: self.meshes.iter().map(|m| m.triangles.len() as u64).sum(),
            objects: self.instances.len() as u32,
            meshes: self.meshes.len() as u32,
            materials: self.materials.len() as u32,
            textures: self.textures.len() as u32,
            punctual_lights: self.lights.len() as u32,
            cameras: self.cameras.len() as u32,
            ..SceneStats::default()
        };
        for inst in &self.instances {
            if let Some(mesh) = self.meshes.get(inst.mesh as usize) {
                s.vertices += mesh.positions.len() as u64;
                s.triangles += mesh.triangles.len() as u64;
                s.emissive_triangles += emissive_per_mesh[inst.mesh as usize];
            }
        }
        s
    }

    /// The environment a loader gives a scene whose file sets none: black when something emits
    /// (so the scene's own lights are the only light), otherwise the default environment so the
    /// image is not black.
    pub(crate) fn default_environment(&self) -> Vec3 {
        if self.has_emitters() {
            Vec3::ZERO
        } else {
            DEFAULT_ENVIRONMENT
        }
    }
}
