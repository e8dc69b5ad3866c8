//! glTF 2.0 import (`.gltf` with external or `data:` buffers, and `.glb`).
//!
//! What maps to what is documented in `docs/scenes.md`; in short: every glTF mesh becomes one
//! strahl [`Mesh`] (its triangle primitives merged), every node with a mesh an [`Instance`],
//! perspective cameras [`Camera`]s, `KHR_lights_punctual` lights [`PunctualLight`]s, and the
//! metallic-roughness material is reduced to strahl's three material kinds.

use std::collections::HashMap;
use std::path::Path;

use ::gltf::image::Format;
use ::gltf::mesh::Mode;
use glam::{Mat4, Vec2, Vec3};

use super::{Camera, Instance, Material, MaterialKind, Mesh, PunctualLight, Scene, Texture};
use crate::Error;

/// `extensionsRequired` entries strahl can honour. Anything else that a file *requires* would be
/// rendered wrongly (or not decodable at all), so it is refused up front.
const SUPPORTED_REQUIRED: &[&str] = &[
    "KHR_lights_punctual",
    "KHR_materials_transmission",
    "KHR_materials_ior",
    "KHR_materials_emissive_strength",
];

/// Loads and validates a glTF 2.0 file.
pub fn load(path: &Path) -> Result<Scene, Error> {
    let scene = import(path)?;
    scene.validate()?;
    Ok(scene)
}

/// Loads a glTF 2.0 file without validating the result (the caller does).
pub(crate) fn import(path: &Path) -> Result<Scene, Error> {
    let scene_err = |message: String| Error::Scene { path: path.to_path_buf(), message };
    let bytes = std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    // Parse without validation first: the crate's validation rejects unknown required extensions
    // with a generic message, and we want to name the extension in an `Unsupported` error.
    let ::gltf::Gltf { document, blob } = ::gltf::Gltf::from_slice_without_validation(&bytes)
        .map_err(|e| scene_err(format!("not a readable glTF 2.0 file: {e}")))?;
    if let Some(ext) = document.extensions_required().find(|e| !SUPPORTED_REQUIRED.contains(e)) {
        return Err(Error::Unsupported { path: path.to_path_buf(), feature: ext.to_string() });
    }
    // gltf-json 1.4 indexes the POSITION accessor unchecked while validating, so a dangling
    // index would panic instead of being reported; check it first.
    let json = document.as_json();
    for (m, mesh) in json.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            for accessor in prim.attributes.values() {
                if accessor.value() >= json.accessors.len() {
                    return Err(scene_err(format!(
                        "mesh {m} primitive {p}: an attribute uses accessor {} but there are {} accessors",
                        accessor.value(),
                        json.accessors.len()
                    )));
                }
            }
        }
    }
    // The parser may still panic on inputs its validation lets through (it slices buffers on
    // trust); a malformed file must come back as an error, not bring the program down.
    let converted = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| -> Result<Scene, Error> {
        let document = ::gltf::Document::from_json(document.into_json())
            .map_err(|e| scene_err(format!("invalid glTF: {e}")))?;
        let base = path.parent().unwrap_or_else(|| Path::new("."));
        let buffers = ::gltf::import_buffers(&document, Some(base), blob).map_err(|e| {
            // The reader's I/O error does not say which file; name the first one that is missing.
            let missing = document.buffers().find_map(|b| match b.source() {
                ::gltf::buffer::Source::Uri(uri) if !uri.starts_with("data:") && !base.join(uri).exists() => {
                    Some(format!(" (buffer {} file '{}' not found)", b.index(), base.join(uri).display()))
                }
                _ => None,
            });
            scene_err(format!("cannot load buffer data: {e}{}", missing.unwrap_or_default()))
        })?;
        let images = ::gltf::import_images(&document, Some(base), &buffers)
            .map_err(|e| scene_err(format!("cannot load image data: {e}")))?;
        let mut importer = Importer { path, scene: Scene::default(), default_material: None, image_textures: HashMap::new() };
        importer.convert(&document, &buffers, &images)?;
        Ok(importer.scene)
    }));
    let mut scene = match converted {
        Ok(result) => result?,
        Err(panic) => {
            let what = panic
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| panic.downcast_ref::<&str>().copied())
                .unwrap_or("unknown error");
            return Err(scene_err(format!("malformed glTF (the glTF reader failed: {what})")));
        }
    };
    scene.environment = scene.default_environment();
    Ok(scene)
}

struct Importer<'p> {
    path: &'p Path,
    scene: Scene,
    /// The shared glTF default material, added the first time a primitive lacks a material.
    default_material: Option<u32>,
    /// glTF image index → strahl texture index, for images used as base colour.
    image_textures: HashMap<usize, u32>,
}

impl Importer<'_> {
    fn convert(
        &mut self,
        document: &::gltf::Document,
        buffers: &[::gltf::buffer::Data],
        images: &[::gltf::image::Data],
    ) -> Result<(), Error> {
        for material in document.materials() {
            let m = self.material(&material, images)?;
            self.scene.materials.push(m);
        }
        for mesh in document.meshes() {
            let m = self.mesh(&mesh, buffers)?;
            self.scene.meshes.push(m);
        }
        self.walk_nodes(document)
    }

    fn warn(&self, what: std::fmt::Arguments) {
        log::warn!("{}: {}", self.path.display(), what);
    }

    fn material(&mut self, material: &::gltf::Material, images: &[::gltf::image::Data]) -> Result<Material, Error> {
        let index = material.index().unwrap_or(0);
        let name = material.name().map(str::to_string).unwrap_or_else(|| format!("material{index}"));
        let pbr = material.pbr_metallic_roughness();
        let [r, g, b, _alpha] = pbr.base_color_factor();
        let mut base_color_texture = None;
        if let Some(info) = pbr.base_color_texture() {
            if info.tex_coord() != 0 {
                self.warn(format_args!(
                    "material '{name}': base colour texture uses TEXCOORD_{}, only TEXCOORD_0 is supported; texture ignored",
                    info.tex_coord()
                ));
            } else {
                base_color_texture = Some(self.texture(&info.texture(), images)?);
            }
        }
        let mirror = pbr.metallic_factor() == 1.0
            && pbr.roughness_factor() == 0.0
            && pbr.metallic_roughness_texture().is_none();
        let transmissive = material.transmission().is_some_and(|t| t.transmission_factor() > 0.0);
        // A perfect metal reflects whatever the transmission says (transmission only applies to
        // the dielectric part of the glTF BRDF), so the mirror test comes first.
        let kind = if mirror {
            MaterialKind::Mirror
        } else if transmissive {
            MaterialKind::Dielectric
        } else {
            MaterialKind::Diffuse
        };
        if material.emissive_texture().is_some() {
            self.warn(format_args!("material '{name}': emissive texture ignored, using the emissive factor only"));
        }
        let strength = material.emissive_strength().unwrap_or(1.0);
        let emission = Vec3::from(material.emissive_factor()) * strength;
        Ok(Material {
            name,
            kind,
            base_color: Vec3::new(r, g, b),
            base_color_texture,
            emission,
            ior: material.ior().unwrap_or(1.5),
        })
    }

    fn texture(&mut self, texture: &::gltf::Texture, images: &[::gltf::image::Data]) -> Result<u32, Error> {
        let image = texture.source();
        if let Some(&t) = self.image_textures.get(&image.index()) {
            return Ok(t);
        }
        let data = images.get(image.index()).ok_or_else(|| Error::Scene {
            path: self.path.to_path_buf(),
            message: format!("image {} has no decoded data", image.index()),
        })?;
        let name = image
            .name()
            .map(str::to_string)
            .or_else(|| match image.source() {
                ::gltf::image::Source::Uri { uri, .. } if !uri.starts_with("data:") => Some(uri.to_string()),
                _ => None,
            })
            .unwrap_or_else(|| format!("image{}", image.index()));
        let texels = rgba8(data);
        let index = self.scene.textures.len() as u32;
        self.scene.textures.push(Texture { name, width: data.width, height: data.height, texels });
        self.image_textures.insert(image.index(), index);
        Ok(index)
    }

    fn default_material(&mut self) -> u32 {
        *self.default_material.get_or_insert_with(|| {
            // glTF's default material: white base colour, fully rough dielectric → diffuse white.
            self.scene.materials.push(Material {
                name: "glTF default".into(),
                base_color: Vec3::ONE,
                ..Material::default()
            });
            self.scene.materials.len() as u32 - 1
        })
    }

    fn mesh(&mut self, mesh: &::gltf::Mesh, buffers: &[::gltf::buffer::Data]) -> Result<Mesh, Error> {
        let name = mesh.name().map(str::to_string).unwrap_or_else(|| format!("mesh{}", mesh.index()));
        let scene_err = |message: String| Error::Scene { path: self.path.to_path_buf(), message };

        // Decode the triangle primitives first: whether the merged mesh carries normals and texture
        // coordinates depends on all of them.
        struct Part {
            positions: Vec<Vec3>,
            normals: Option<Vec<Vec3>>,
            uvs: Option<Vec<Vec2>>,
            triangles: Vec<[u32; 3]>,
            material: u32,
        }
        let mut parts = Vec::new();
        for prim in mesh.primitives() {
            let mode = prim.mode();
            if !matches!(mode, Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan) {
                self.warn(format_args!(
                    "mesh '{name}' primitive {}: mode {mode:?} has no triangles; skipped",
                    prim.index()
                ));
                continue;
            }
            // The reader yields nothing for an accessor that runs past its data, which would make
            // a malformed file's positions look absent, its normals flat or its indices implicit.
            let read = [::gltf::Semantic::Positions, ::gltf::Semantic::Normals, ::gltf::Semantic::TexCoords(0)];
            for accessor in read.iter().filter_map(|s| prim.get(s)).chain(prim.indices()) {
                check_accessor_fits(&accessor, buffers).map_err(|m| scene_err(format!("mesh '{name}' primitive {}: {m}", prim.index())))?;
            }
            let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
            let Some(positions) = reader.read_positions() else {
                self.warn(format_args!("mesh '{name}' primitive {}: no POSITION; skipped", prim.index()));
                continue;
            };
            let positions: Vec<Vec3> = positions.map(Vec3::from).collect();
            let n = positions.len();
            let normals: Option<Vec<Vec3>> = reader.read_normals().map(|it| it.map(Vec3::from).collect());
            let uvs: Option<Vec<Vec2>> = reader.read_tex_coords(0).map(|it| it.into_f32().map(Vec2::from).collect());
            for (what, len) in [("NORMAL", normals.as_ref().map(Vec::len)), ("TEXCOORD_0", uvs.as_ref().map(Vec::len))] {
                if let Some(len) = len {
                    if len != n {
                        return Err(scene_err(format!(
                            "mesh '{name}' primitive {}: {len} {what} values for {n} positions",
                            prim.index()
                        )));
                    }
                }
            }
            let indices: Vec<u32> = match reader.read_indices() {
                Some(it) => it.into_u32().collect(),
                None => (0..n as u32).collect(),
            };
            if let Some(&bad) = indices.iter().find(|&&i| i as usize >= n) {
                return Err(scene_err(format!(
                    "mesh '{name}' primitive {}: index {bad} out of range for {n} vertices",
                    prim.index()
                )));
            }
            let triangles = triangulate(mode, &indices);
            if mode == Mode::Triangles && indices.len() % 3 != 0 {
                self.warn(format_args!(
                    "mesh '{name}' primitive {}: {} indices is not a multiple of 3; the rest ignored",
                    prim.index(),
                    indices.len()
                ));
            }
            let material = match prim.material().index() {
                Some(i) => i as u32,
                None => self.default_material(),
            };
            parts.push(Part { positions, normals, uvs, triangles, material });
        }

        let any_normals = parts.iter().any(|p| p.normals.is_some());
        let any_uvs = parts.iter().any(|p| p.uvs.is_some());
        let mut out = Mesh { name, ..Mesh::default() };
        for part in parts {
            let material = part.material;
            match (any_normals, part.normals) {
                (true, None) => {
                    // This primitive is flat but its siblings are smooth, and a mesh has normals for
                    // all vertices or none: give each of its triangles its own three vertices with
                    // the face normal, which shades exactly as flat.
                    for t in &part.triangles {
                        let base = out.positions.len() as u32;
                        let p = t.map(|i| part.positions[i as usize]);
                        let n = (p[1] - p[0]).cross(p[2] - p[0]).normalize_or_zero();
                        for (k, &i) in t.iter().enumerate() {
                            out.positions.push(p[k]);
                            out.normals.push(n);
                            if any_uvs {
                                out.uvs.push(part.uvs.as_ref().map_or(Vec2::ZERO, |u| u[i as usize]));
                            }
                        }
                        out.triangles.push([base, base + 1, base + 2]);
                        out.triangle_materials.push(material);
                    }
                }
                (_, normals) => {
                    let base = out.positions.len() as u32;
                    let n = part.positions.len();
                    out.positions.extend_from_slice(&part.positions);
                    if let Some(normals) = normals {
                        out.normals.extend(normals);
                    }
                    if any_uvs {
                        match &part.uvs {
                            Some(u) => out.uvs.extend_from_slice(u),
                            None => out.uvs.extend(std::iter::repeat(Vec2::ZERO).take(n)),
                        }
                    }
                    out.triangles.extend(part.triangles.iter().map(|t| t.map(|i| i + base)));
                    out.triangle_materials.extend(std::iter::repeat(material).take(part.triangles.len()));
                }
            }
        }
        Ok(out)
    }

    fn walk_nodes(&mut self, document: &::gltf::Document) -> Result<(), Error> {
        let roots: Vec<::gltf::Node> = match document.default_scene().or_else(|| document.scenes().next()) {
            Some(scene) => scene.nodes().collect(),
            None => {
                // No scene at all: every node that is nobody's child is a root.
                let mut is_child = vec![false; document.nodes().len()];
                for node in document.nodes() {
                    for child in node.children() {
                        is_child[child.index()] = true;
                    }
                }
                document.nodes().filter(|n| !is_child[n.index()]).collect()
            }
        };
        let mut on_path = vec![false; document.nodes().len()];
        for root in roots {
            self.node(&root, Mat4::IDENTITY, &mut on_path)?;
        }
        Ok(())
    }

    fn node(&mut self, node: &::gltf::Node, parent: Mat4, on_path: &mut [bool]) -> Result<(), Error> {
        if on_path[node.index()] {
            // Validation does not catch a node that is its own ancestor; recursing would never end.
            return Err(Error::Scene {
                path: self.path.to_path_buf(),
                message: format!("node {} is its own ancestor (cyclic node hierarchy)", node.index()),
            });
        }
        on_path[node.index()] = true;
        let local = Mat4::from_cols_array_2d(&node.transform().matrix());
        let world = parent * local;
        let label = node.name().map(str::to_string).unwrap_or_else(|| format!("node {}", node.index()));

        if let Some(mesh) = node.mesh() {
            if world.determinant() == 0.0 {
                // glTF uses zero scale to hide nodes; such an instance has no visible surface and no
                // inverse, which the renderers need.
                self.warn(format_args!("{label}: zero-scale transform, mesh not placed"));
            } else {
                self.scene.instances.push(Instance { mesh: mesh.index() as u32, object_to_world: world });
            }
        }
        if let Some(camera) = node.camera() {
            match camera.projection() {
                ::gltf::camera::Projection::Perspective(p) => {
                    let position = world.transform_point3(Vec3::ZERO);
                    let forward = world.transform_vector3(-Vec3::Z).normalize();
                    let up_hint = world.transform_vector3(Vec3::Y);
                    // Orthonormalise: node scale or shear must not skew the view basis.
                    let right = forward.cross(up_hint).normalize();
                    let up = right.cross(forward);
                    self.scene.cameras.push(Camera { position, forward, up, yfov: p.yfov() });
                }
                ::gltf::camera::Projection::Orthographic(_) => {
                    self.warn(format_args!("{label}: orthographic camera skipped (only perspective cameras are supported)"));
                }
            }
        }
        if let Some(light) = node.light() {
            let colour = Vec3::from(light.color()) * light.intensity();
            use ::gltf::khr_lights_punctual::Kind;
            let position = world.transform_point3(Vec3::ZERO);
            match light.kind() {
                Kind::Point => self.scene.lights.push(PunctualLight::Point { position, intensity: colour }),
                Kind::Spot { .. } => {
                    self.warn(format_args!("{label}: spot light treated as a point light (cone ignored)"));
                    self.scene.lights.push(PunctualLight::Point { position, intensity: colour });
                }
                Kind::Directional => {
                    let direction = world.transform_vector3(-Vec3::Z).normalize();
                    self.scene.lights.push(PunctualLight::Directional { direction, irradiance: colour });
                }
            }
        }
        for child in node.children() {
            self.node(&child, world, on_path)?;
        }
        on_path[node.index()] = false;
        Ok(())
    }
}

/// Triangle lists from any triangle topology, keeping the front face counter-clockwise as the
/// glTF specification defines it for strips and fans.
fn triangulate(mode: Mode, idx: &[u32]) -> Vec<[u32; 3]> {
    match mode {
        Mode::Triangles => idx.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        // Every second triangle of a strip runs the other way round; swapping its last two
        // vertices restores a consistent winding.
        Mode::TriangleStrip => (0..idx.len().saturating_sub(2))
            .map(|i| if i % 2 == 0 { [idx[i], idx[i + 1], idx[i + 2]] } else { [idx[i], idx[i + 2], idx[i + 1]] })
            .collect(),
        Mode::TriangleFan => (0..idx.len().saturating_sub(2)).map(|i| [idx[i + 1], idx[i + 2], idx[0]]).collect(),
        _ => Vec::new(),
    }
}

/// Decoded glTF image data to RGBA8, keeping the stored (sRGB-encoded) values: no colour
/// conversion, only bit-depth reduction and channel expansion.
fn rgba8(data: &::gltf::image::Data) -> Vec<[u8; 4]> {
    let px = &data.pixels;
    let u16s = || px.chunks_exact(2).map(|b| u16::from_ne_bytes([b[0], b[1]])).map(|v| ((v as u32 * 255 + 32767) / 65535) as u8);
    let f32s = || {
        px.chunks_exact(4)
            .map(|b| f32::from_ne_bytes([b[0], b[1], b[2], b[3]]))
            .map(|v| (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8)
    };
    // Single- and two-channel images are grey (luma, luma + alpha) as decoded from PNG/JPEG.
    let from = |channels: usize, bytes: Vec<u8>| -> Vec<[u8; 4]> {
        bytes
            .chunks_exact(channels)
            .map(|c| match channels {
                1 => [c[0], c[0], c[0], 255],
                2 => [c[0], c[0], c[0], c[1]],
                3 => [c[0], c[1], c[2], 255],
                _ => [c[0], c[1], c[2], c[3]],
            })
            .collect()
    };
    match data.format {
        Format::R8 => from(1, px.clone()),
        Format::R8G8 => from(2, px.clone()),
        Format::R8G8B8 => from(3, px.clone()),
        Format::R8G8B8A8 => from(4, px.clone()),
        Format::R16 => from(1, u16s().collect()),
        Format::R16G16 => from(2, u16s().collect()),
        Format::R16G16B16 => from(3, u16s().collect()),
        Format::R16G16B16A16 => from(4, u16s().collect()),
        Format::R32G32B32FLOAT => from(3, f32s().collect()),
        Format::R32G32B32A32FLOAT => from(4, f32s().collect()),
    }
}

/// Whether every element `accessor` reads lies inside its buffer view (offset + stride ×
/// (count − 1) + element size ≤ the view's length, as glTF 2.0 requires of an accessor), and
/// the view inside its buffer's data; sparse values and accessors without a view (all zeros)
/// have nothing to check here.
fn check_accessor_fits(accessor: &::gltf::Accessor, buffers: &[::gltf::buffer::Data]) -> Result<(), String> {
    let Some(view) = accessor.view() else { return Ok(()) };
    let data = buffers.get(view.buffer().index()).map_or(0, |d| d.0.len());
    if view.offset() + view.length() > data {
        return Err(format!("buffer view {} (bytes {}..{}) runs past its buffer's {data} bytes", view.index(), view.offset(), view.offset() + view.length()));
    }
    let count = accessor.count();
    if count == 0 {
        return Ok(());
    }
    let stride = view.stride().unwrap_or(accessor.size());
    let end = accessor.offset() + stride * (count - 1) + accessor.size();
    if end > view.length() {
        return Err(format!("accessor {} ({count} elements) needs {end} bytes of buffer view {}, which holds {}", accessor.index(), view.index(), view.length()));
    }
    Ok(())
}
