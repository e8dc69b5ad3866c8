//! The strahl scene file: a TOML description of procedural shapes, glTF models, materials, lights,
//! a camera and render defaults. The format is specified in `docs/scenes.md`.
//!
//! Every table rejects keys it does not know, so a typo is an error rather than a silently
//! ignored setting.

use std::collections::{BTreeMap, HashMap};
use std::ops::Range;
use std::path::{Path, PathBuf};

use glam::{Mat4, Vec3};
use serde::Deserialize;
use toml::Spanned;

use super::shapes::{self, TorusKnot};
use super::{Camera, Instance, Material, MaterialKind, Mesh, PunctualLight, Scene, SceneSettings, Texture};
use crate::Error;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    environment: Option<[f32; 3]>,
    render: Option<RenderSection>,
    camera: Option<Spanned<CameraSection>>,
    #[serde(default)]
    materials: BTreeMap<String, Spanned<MaterialSection>>,
    #[serde(default)]
    objects: Vec<Spanned<ObjectSection>>,
    #[serde(default)]
    lights: Vec<LightSection>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RenderSection {
    width: Option<u32>,
    height: Option<u32>,
    frames: Option<u32>,
    bounces: Option<u32>,
    seed: Option<u32>,
    exposure: Option<f32>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraSection {
    position: [f32; 3],
    look_at: [f32; 3],
    up: Option<[f32; 3]>,
    /// Vertical field of view in degrees.
    fov: Option<f32>,
}

#[derive(Clone, Copy, Deserialize)]
#[serde(rename_all = "snake_case")]
enum KindName {
    Diffuse,
    Mirror,
    Dielectric,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MaterialSection {
    kind: Option<KindName>,
    color: Option<[f32; 3]>,
    emission: Option<[f32; 3]>,
    ior: Option<f32>,
    texture: Option<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
enum ShapeName {
    Plane,
    Box,
    Room,
    Sphere,
    TorusKnot,
    Gltf,
}

impl ShapeName {
    fn as_str(self) -> &'static str {
        match self {
            ShapeName::Plane => "plane",
            ShapeName::Box => "box",
            ShapeName::Room => "room",
            ShapeName::Sphere => "sphere",
            ShapeName::TorusKnot => "torus_knot",
            ShapeName::Gltf => "gltf",
        }
    }

    /// The shape parameters this shape accepts (beyond the keys every object has).
    fn parameters(self) -> &'static [&'static str] {
        match self {
            ShapeName::Plane => &["size"],
            ShapeName::Box | ShapeName::Room => &["half_extents", "faces"],
            ShapeName::Sphere => &["radius", "segments", "rings"],
            ShapeName::TorusKnot => &["radius", "tube_radius", "p", "q", "knot_segments", "tube_segments"],
            ShapeName::Gltf => &["file"],
        }
    }
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Scale {
    Uniform(f32),
    PerAxis([f32; 3]),
}

/// Per-face materials of a box or room, overriding the object's `material` face by face.
/// Faces are named for a viewer looking along -Z: left = -X, right = +X, floor = -Y,
/// ceiling = +Y, back = -Z, front = +Z.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Faces {
    left: Option<String>,
    right: Option<String>,
    floor: Option<String>,
    ceiling: Option<String>,
    back: Option<String>,
    front: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectSection {
    shape: ShapeName,
    material: Option<String>,
    position: Option<[f32; 3]>,
    /// Degrees about X, then Y, then Z.
    rotation: Option<[f32; 3]>,
    scale: Option<Scale>,
    // Shape parameters; which ones apply depends on `shape`.
    size: Option<[f32; 2]>,
    half_extents: Option<[f32; 3]>,
    faces: Option<Faces>,
    radius: Option<f32>,
    segments: Option<u32>,
    rings: Option<u32>,
    tube_radius: Option<f32>,
    p: Option<u32>,
    q: Option<u32>,
    knot_segments: Option<u32>,
    tube_segments: Option<u32>,
    file: Option<String>,
}

impl ObjectSection {
    /// Names of the shape parameters that are set.
    fn parameters_set(&self) -> Vec<&'static str> {
        let mut set = Vec::new();
        let mut note = |name, present: bool| {
            if present {
                set.push(name)
            }
        };
        note("size", self.size.is_some());
        note("half_extents", self.half_extents.is_some());
        note("faces", self.faces.is_some());
        note("radius", self.radius.is_some());
        note("segments", self.segments.is_some());
        note("rings", self.rings.is_some());
        note("tube_radius", self.tube_radius.is_some());
        note("p", self.p.is_some());
        note("q", self.q.is_some());
        note("knot_segments", self.knot_segments.is_some());
        note("tube_segments", self.tube_segments.is_some());
        note("file", self.file.is_some());
        set
    }
}

#[derive(Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum LightSection {
    Point { position: [f32; 3], intensity: [f32; 3] },
    Directional { direction: [f32; 3], irradiance: [f32; 3] },
}

/// Loads and validates a strahl scene file.
pub fn load(path: &Path) -> Result<Scene, Error> {
    let scene = import(path)?;
    scene.validate()?;
    Ok(scene)
}

/// Loads a strahl scene file without validating the result (the caller does).
pub(crate) fn import(path: &Path) -> Result<Scene, Error> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    let ctx = Ctx { path, text: &text };
    let file: SceneFile = toml::from_str(&text).map_err(|e| {
        // toml's own Display spans several lines with a source excerpt; the CLI prints errors on
        // one line, so keep the message and turn the span into a line and column.
        let at = e.span().map(|s| format!("{}: ", ctx.position(s))).unwrap_or_default();
        ctx.error(format!("{at}{}", e.message().trim()))
    })?;
    Builder::new(ctx).build(file)
}

#[derive(Clone, Copy)]
struct Ctx<'a> {
    path: &'a Path,
    text: &'a str,
}

impl Ctx<'_> {
    fn error(&self, message: String) -> Error {
        Error::Scene { path: self.path.to_path_buf(), message }
    }

    /// "line L, column C" (1-based) of a byte span's start.
    fn position(&self, span: Range<usize>) -> String {
        let before = &self.text[..span.start.min(self.text.len())];
        let line = before.matches('\n').count() + 1;
        let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
        format!("line {line}, column {column}")
    }

    fn line(&self, span: Range<usize>) -> usize {
        self.text[..span.start.min(self.text.len())].matches('\n').count() + 1
    }

    fn resolve(&self, relative: &str) -> PathBuf {
        self.path.parent().unwrap_or_else(|| Path::new(".")).join(relative)
    }
}

/// A procedural mesh's identity: same shape, parameters and material means the same mesh.
type MeshKey = Vec<u32>;

/// What a glTF file contributed, so placing it again adds only instances, lights and cameras.
struct ImportedGltf {
    scene: Scene,
    mesh_base: u32,
}

struct Builder<'a> {
    ctx: Ctx<'a>,
    scene: Scene,
    material_index: HashMap<String, u32>,
    shape_meshes: HashMap<MeshKey, u32>,
    gltf_files: HashMap<(PathBuf, Option<u32>), ImportedGltf>,
    texture_files: HashMap<PathBuf, u32>,
}

fn finite(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl<'a> Builder<'a> {
    fn new(ctx: Ctx<'a>) -> Self {
        Builder {
            ctx,
            scene: Scene::default(),
            material_index: HashMap::new(),
            shape_meshes: HashMap::new(),
            gltf_files: HashMap::new(),
            texture_files: HashMap::new(),
        }
    }

    fn build(mut self, file: SceneFile) -> Result<Scene, Error> {
        if let Some(r) = &file.render {
            self.scene.settings = SceneSettings {
                width: r.width,
                height: r.height,
                frames: r.frames,
                bounces: r.bounces,
                seed: r.seed,
                exposure: r.exposure,
            };
        }
        for (name, section) in &file.materials {
            self.material(name, section)?;
        }
        if let Some(cam) = &file.camera {
            self.camera(cam)?;
        }
        for (i, object) in file.objects.iter().enumerate() {
            self.object(i, object)?;
        }
        for light in &file.lights {
            self.scene.lights.push(match *light {
                LightSection::Point { position, intensity } => {
                    PunctualLight::Point { position: position.into(), intensity: intensity.into() }
                }
                LightSection::Directional { direction, irradiance } => {
                    let d = Vec3::from(direction);
                    if !(d.is_finite() && d.length_squared() > 0.0) {
                        return Err(self.ctx.error(format!("directional light: direction {d} must be a non-zero vector")));
                    }
                    PunctualLight::Directional { direction: d.normalize(), irradiance: irradiance.into() }
                }
            });
        }
        self.scene.environment = match file.environment {
            Some(e) => e.into(),
            None => self.scene.default_environment(),
        };
        Ok(self.scene)
    }

    fn material(&mut self, name: &str, section: &Spanned<MaterialSection>) -> Result<(), Error> {
        let m = section.get_ref();
        let at = self.ctx.line(section.span());
        let kind = match m.kind.unwrap_or(KindName::Diffuse) {
            KindName::Diffuse => MaterialKind::Diffuse,
            KindName::Mirror => MaterialKind::Mirror,
            KindName::Dielectric => MaterialKind::Dielectric,
        };
        let base_color_texture = match &m.texture {
            Some(file) => Some(self.texture(file).map_err(|e| match e {
                Error::Scene { path, message } => Error::Scene { path, message: format!("material '{name}' (line {at}): {message}") },
                other => other,
            })?),
            None => None,
        };
        let defaults = Material::default();
        let material = Material {
            name: name.to_string(),
            kind,
            base_color: m.color.map_or(defaults.base_color, Vec3::from),
            base_color_texture,
            emission: m.emission.map_or(Vec3::ZERO, Vec3::from),
            ior: m.ior.unwrap_or(defaults.ior),
        };
        // Catch bad numbers here, where the file line is known, rather than in `validate`.
        if !(colour_ok(material.base_color) && colour_ok(material.emission)) {
            return Err(self.ctx.error(format!("material '{name}' (line {at}): colours must be finite and non-negative")));
        }
        if !(material.ior.is_finite() && material.ior > 0.0) {
            return Err(self.ctx.error(format!("material '{name}' (line {at}): ior must be positive")));
        }
        self.material_index.insert(name.to_string(), self.scene.materials.len() as u32);
        self.scene.materials.push(material);
        Ok(())
    }

    fn texture(&mut self, file: &str) -> Result<u32, Error> {
        let path = self.ctx.resolve(file);
        if let Some(&t) = self.texture_files.get(&path) {
            return Ok(t);
        }
        let image = image::open(&path)
            .map_err(|e| self.ctx.error(format!("texture '{}': {e}", path.display())))?
            // Stored values are kept as they are: PNG/JPEG colour is sRGB-encoded, as the renderer
            // expects of base-colour textures.
            .into_rgba8();
        let (width, height) = image.dimensions();
        let texels = image.pixels().map(|p| p.0).collect();
        let index = self.scene.textures.len() as u32;
        self.scene.textures.push(Texture { name: file.to_string(), width, height, texels });
        self.texture_files.insert(path, index);
        Ok(index)
    }

    fn lookup_material(&self, name: &str, what: &str) -> Result<u32, Error> {
        self.material_index.get(name).copied().ok_or_else(|| {
            let mut known: Vec<&str> = self.material_index.keys().map(String::as_str).collect();
            known.sort_unstable();
            self.ctx.error(format!(
                "{what}: unknown material '{name}' (defined: {})",
                if known.is_empty() { "none".to_string() } else { known.join(", ") }
            ))
        })
    }

    fn camera(&mut self, section: &Spanned<CameraSection>) -> Result<(), Error> {
        let c = section.get_ref();
        let at = self.ctx.line(section.span());
        let position = Vec3::from(c.position);
        let target = Vec3::from(c.look_at);
        let up = Vec3::from(c.up.unwrap_or([0.0, 1.0, 0.0]));
        let fov = c.fov.unwrap_or(45.0);
        if !(position.is_finite() && target.is_finite() && up.is_finite()) {
            return Err(self.ctx.error(format!("[camera] (line {at}): values must be finite")));
        }
        if (target - position).length_squared() == 0.0 {
            return Err(self.ctx.error(format!("[camera] (line {at}): look_at equals position")));
        }
        if (target - position).cross(up).length_squared() == 0.0 {
            return Err(self.ctx.error(format!("[camera] (line {at}): up is parallel to the view direction")));
        }
        if !(fov > 0.0 && fov < 180.0) {
            return Err(self.ctx.error(format!("[camera] (line {at}): fov {fov} must be between 0 and 180 degrees")));
        }
        self.scene.cameras.push(Camera::look_at(position, target, up, fov.to_radians()));
        Ok(())
    }

    fn object(&mut self, index: usize, spanned: &Spanned<ObjectSection>) -> Result<(), Error> {
        let o = spanned.get_ref();
        let what = format!("objects[{index}] ({}, line {})", o.shape.as_str(), self.ctx.line(spanned.span()));
        let ctx = self.ctx;
        let err = |m: String| ctx.error(format!("{what}: {m}"));
        let allowed = o.shape.parameters();
        if let Some(extra) = o.parameters_set().into_iter().find(|p| !allowed.contains(p)) {
            return Err(err(format!(
                "key `{extra}` does not apply to shape {} (its parameters: {})",
                o.shape.as_str(),
                allowed.join(", ")
            )));
        }
        let transform = self.transform(o).map_err(err)?;
        let material = match &o.material {
            Some(name) => Some(self.lookup_material(name, &what)?),
            None if o.shape == ShapeName::Gltf => None,
            None => return Err(err("`material` is required".into())),
        };
        if o.shape == ShapeName::Gltf {
            let file = o.file.as_deref().ok_or_else(|| err("`file` is required for shape gltf".into()))?;
            return self.place_gltf(file, material, transform);
        }
        let material = material.expect("non-glTF shapes require a material");
        let positive = |name: &str, v: &[f32]| -> Result<(), Error> {
            if finite(v) && v.iter().all(|&x| x > 0.0) {
                Ok(())
            } else {
                Err(err(format!("`{name}` must be positive")))
            }
        };
        let at_least = |name: &str, v: u32, min: u32| -> Result<u32, Error> {
            if v >= min {
                Ok(v)
            } else {
                Err(err(format!("`{name}` must be at least {min}")))
            }
        };
        // The key lists every number that shapes the mesh, bit for bit, plus the materials.
        let tag = o.shape as u32;
        let (key, make): (MeshKey, Box<dyn Fn() -> Mesh>) = match o.shape {
            ShapeName::Plane => {
                let [sx, sz] = o.size.unwrap_or([1.0, 1.0]);
                positive("size", &[sx, sz])?;
                (vec![tag, material, sx.to_bits(), sz.to_bits()], Box::new(move || shapes::plane(sx, sz, material)))
            }
            ShapeName::Box | ShapeName::Room => {
                let h = o.half_extents.unwrap_or([0.5; 3]);
                positive("half_extents", &h)?;
                let faces = self.face_materials(o.faces.as_ref(), material, &what)?;
                let inward = o.shape == ShapeName::Room;
                let mut key = vec![tag, h[0].to_bits(), h[1].to_bits(), h[2].to_bits()];
                key.extend_from_slice(&faces);
                let h = Vec3::from(h);
                (
                    key,
                    Box::new(move || {
                        let mut mesh = if inward { shapes::cuboid_inward(h, 0) } else { shapes::cuboid(h, 0) };
                        // Triangles 2f and 2f+1 make face f (see `shapes::BOX_FACES`).
                        for (t, m) in mesh.triangle_materials.iter_mut().enumerate() {
                            *m = faces[t / 2];
                        }
                        mesh
                    }),
                )
            }
            ShapeName::Sphere => {
                let r = o.radius.unwrap_or(1.0);
                positive("radius", &[r])?;
                let segments = at_least("segments", o.segments.unwrap_or(64), 3)?;
                let rings = at_least("rings", o.rings.unwrap_or(32), 2)?;
                (
                    vec![tag, material, r.to_bits(), segments, rings],
                    Box::new(move || shapes::uv_sphere(r, segments, rings, material)),
                )
            }
            ShapeName::TorusKnot => {
                let d = TorusKnot::default();
                let k = TorusKnot {
                    p: at_least("p", o.p.unwrap_or(d.p), 1)?,
                    q: o.q.unwrap_or(d.q),
                    knot_segments: at_least("knot_segments", o.knot_segments.unwrap_or(d.knot_segments), 3)?,
                    tube_segments: at_least("tube_segments", o.tube_segments.unwrap_or(d.tube_segments), 3)?,
                    radius: o.radius.unwrap_or(d.radius),
                    tube_radius: o.tube_radius.unwrap_or(d.tube_radius),
                };
                positive("radius", &[k.radius])?;
                positive("tube_radius", &[k.tube_radius])?;
                (
                    vec![tag, material, k.p, k.q, k.knot_segments, k.tube_segments, k.radius.to_bits(), k.tube_radius.to_bits()],
                    Box::new(move || shapes::torus_knot(&k, material)),
                )
            }
            ShapeName::Gltf => unreachable!("handled above"),
        };
        let mesh = match self.shape_meshes.get(&key) {
            Some(&m) => m,
            None => {
                let m = self.scene.meshes.len() as u32;
                self.scene.meshes.push(make());
                self.shape_meshes.insert(key, m);
                m
            }
        };
        self.scene.instances.push(Instance { mesh, object_to_world: transform });
        Ok(())
    }

    /// Material of each of the six faces, in `shapes::BOX_FACES` order.
    fn face_materials(&self, faces: Option<&Faces>, default: u32, what: &str) -> Result<[u32; 6], Error> {
        let mut out = [default; 6];
        if let Some(f) = faces {
            let named = [&f.left, &f.right, &f.floor, &f.ceiling, &f.back, &f.front];
            for (slot, name) in out.iter_mut().zip(named) {
                if let Some(name) = name {
                    *slot = self.lookup_material(name, what)?;
                }
            }
        }
        Ok(out)
    }

    fn transform(&self, o: &ObjectSection) -> Result<Mat4, String> {
        let position = Vec3::from(o.position.unwrap_or([0.0; 3]));
        let [rx, ry, rz] = o.rotation.unwrap_or([0.0; 3]);
        let scale = match o.scale {
            None => Vec3::ONE,
            Some(Scale::Uniform(s)) => Vec3::splat(s),
            Some(Scale::PerAxis(s)) => Vec3::from(s),
        };
        if !(position.is_finite() && finite(&[rx, ry, rz]) && scale.is_finite()) {
            return Err("position, rotation and scale must be finite".into());
        }
        if scale.x * scale.y * scale.z == 0.0 {
            return Err(format!("scale {scale} has a zero component"));
        }
        // X first, then Y, then Z: the rightmost factor acts first.
        let rotation = Mat4::from_rotation_z(rz.to_radians())
            * Mat4::from_rotation_y(ry.to_radians())
            * Mat4::from_rotation_x(rx.to_radians());
        Ok(Mat4::from_translation(position) * rotation * Mat4::from_scale(scale))
    }

    fn place_gltf(&mut self, file: &str, material: Option<u32>, transform: Mat4) -> Result<(), Error> {
        let path = self.ctx.resolve(file);
        let key = (path.clone(), material);
        if !self.gltf_files.contains_key(&key) {
            let imported = self.merge_gltf(&path, material)?;
            self.gltf_files.insert(key.clone(), imported);
        }
        let imported = &self.gltf_files[&key];
        for inst in &imported.scene.instances {
            self.scene.instances.push(Instance {
                mesh: inst.mesh + imported.mesh_base,
                object_to_world: transform * inst.object_to_world,
            });
        }
        for light in &imported.scene.lights {
            self.scene.lights.push(match *light {
                PunctualLight::Point { position, intensity } => {
                    PunctualLight::Point { position: transform.transform_point3(position), intensity }
                }
                PunctualLight::Directional { direction, irradiance } => PunctualLight::Directional {
                    direction: transform.transform_vector3(direction).normalize(),
                    irradiance,
                },
            });
        }
        for cam in &imported.scene.cameras {
            let forward = transform.transform_vector3(cam.forward).normalize();
            let right = forward.cross(transform.transform_vector3(cam.up)).normalize();
            self.scene.cameras.push(Camera {
                position: transform.transform_point3(cam.position),
                forward,
                up: right.cross(forward),
                yfov: cam.yfov,
            });
        }
        Ok(())
    }

    /// Adds a glTF file's meshes (and, without an override, its materials and textures).
    fn merge_gltf(&mut self, path: &Path, material: Option<u32>) -> Result<ImportedGltf, Error> {
        let mut gltf = super::gltf::import(path)?;
        let mesh_base = self.scene.meshes.len() as u32;
        let material_base = self.scene.materials.len() as u32;
        let texture_base = self.scene.textures.len() as u32;
        if material.is_none() {
            for mut m in gltf.materials.drain(..) {
                m.base_color_texture = m.base_color_texture.map(|t| t + texture_base);
                self.scene.materials.push(m);
            }
            self.scene.textures.append(&mut gltf.textures);
        }
        for mut mesh in gltf.meshes.drain(..) {
            for m in &mut mesh.triangle_materials {
                *m = material.unwrap_or(*m + material_base);
            }
            self.scene.meshes.push(mesh);
        }
        Ok(ImportedGltf { scene: gltf, mesh_base })
    }
}

fn colour_ok(v: Vec3) -> bool {
    v.is_finite() && v.min_element() >= 0.0
}
