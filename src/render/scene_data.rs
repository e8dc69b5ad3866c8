//! A scene laid out in the arrays both the GPU kernels and the CPU reference read.
//!
//! Building it builds the two BIH levels (faces per mesh, in parallel; then objects), reorders
//! triangles and instances into BIH order and lays every array out as `crate::layout` says.
//! Under [`Instances::Flatten`] the scene's instances are first
//! copied into one world-space mesh ([`Scene::flattened`]), so the object level holds one
//! instance and a ray traverses a single face BIH.

use std::time::Instant;

use glam::{Mat4, Vec3};
use rayon::prelude::*;

use crate::bih::{self, Bih, BihParams, BihStats, CutPrice, Instances, NodeLayout, RecordLayout};
use crate::error::{Error, Result};
use crate::geometry::{zero_area, Aabb};
use crate::layout::*;
use crate::scene::{MaterialKind, PunctualLight, Scene};

/// Which levels of the two-level hierarchy are traversed (the rest are scanned linearly).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum Accel {
    /// BIH over objects and a BIH over each mesh's faces (the seed's default).
    #[default]
    Bih,
    /// BIH over faces only: every object is tested.
    Faces,
    /// BIH over objects only: every face of a reached object is tested.
    Objects,
    /// No hierarchy at all: every face of every object is tested.
    Linear,
}

impl Accel {
    pub const ALL: [Accel; 4] = [Accel::Bih, Accel::Faces, Accel::Objects, Accel::Linear];

    pub fn object_bih(self) -> bool {
        matches!(self, Accel::Bih | Accel::Objects)
    }

    pub fn face_bih(self) -> bool {
        matches!(self, Accel::Bih | Accel::Faces)
    }

    pub fn name(self) -> &'static str {
        match self {
            Accel::Bih => "bih",
            Accel::Faces => "faces",
            Accel::Objects => "objects",
            Accel::Linear => "linear",
        }
    }
}

/// Build statistics of both levels.
#[derive(Clone, Debug, Default)]
pub struct BuildReport {
    /// The parameters both levels were built with.
    pub params: BihParams,
    /// The face BIHs of all meshes, summed (build time: wall time of the parallel build).
    pub faces: BihStats,
    pub objects: BihStats,
    /// `Some(n)` when the scene's `n` instances were flattened into one mesh in world space
    /// ([`crate::bih::Instances`]); `faces` is then that mesh's BIH.
    pub flattened: Option<u32>,
    /// Wide records of both levels (`NodeLayout::Wide`; 0 otherwise).
    pub wide_records: u32,
    pub total_seconds: f64,
}

impl std::fmt::Display for BuildReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let p = &self.params;
        writeln!(f, "BIH {p}")?;
        if let Some(n) = self.flattened {
            writeln!(f, "instances flattened: {n} instances copied into one mesh in world space")?;
        }
        writeln!(f, "BIH over faces:   {} nodes ({} leaves, depth {}), {:.3} ms", self.faces.nodes, self.faces.leaves, self.faces.depth, self.faces.build_seconds * 1e3)?;
        writeln!(f, "BIH over objects: {} nodes ({} leaves, depth {}), {:.3} ms", self.objects.nodes, self.objects.leaves, self.objects.depth, self.objects.build_seconds * 1e3)?;
        // The node storage buffer's record: what `--node-layout` chose.
        let node_size = p.node_layout.node_size();
        let nodes = (self.faces.nodes + self.objects.nodes) as usize;
        if p.node_layout == NodeLayout::Wide {
            let records = self.wide_records as usize;
            write!(f, "BIH node size {node_size} bytes (wide: two levels per record); {nodes} nodes in {records} records = {} KiB; build + flatten {:.3} ms", records * node_size / 1024, self.total_seconds * 1e3)
        } else {
            write!(f, "BIH node size {node_size} bytes; {nodes} nodes = {} KiB; build + flatten {:.3} ms", nodes * node_size / 1024, self.total_seconds * 1e3)
        }
    }
}

/// Everything the kernels read, in `crate::layout` form.
#[derive(Clone, Debug, Default)]
pub struct SceneData {
    /// Face BIHs of all meshes, then the object BIH; child indices are absolute.
    pub nodes: Vec<BihNode>,
    /// With `NodeLayout::Wide`: the same trees as wide records, in the same order (each mesh's
    /// from `GpuMesh::wide_root`, the objects' from `object_wide_root`); empty otherwise.
    pub wide_nodes: Vec<WideBihNode>,
    pub triangle_positions: Vec<TrianglePositions>,
    pub triangles: Vec<GpuTriangle>,
    pub vertices: Vec<GpuVertex>,
    pub meshes: Vec<GpuMesh>,
    /// In object-BIH order, each with its world box; `instance_order[i]` is the scene's index of
    /// instance `i`.
    pub instances: Vec<GpuInstance>,
    pub instance_order: Vec<u32>,
    pub materials: Vec<GpuMaterial>,
    pub textures: Vec<GpuTexture>,
    pub texels: Vec<u32>,
    pub lights: Vec<GpuLight>,
    pub light_weight_total: f32,
    pub object_root: u32,
    pub object_wide_root: u32,
    pub bounds: Aabb,
    pub environment: Vec3,
    pub max_depth: u32,
    pub report: BuildReport,
}

fn rows(m: &Mat4) -> [[f32; 4]; 3] {
    let t = m.transpose();
    [t.x_axis.to_array(), t.y_axis.to_array(), t.z_axis.to_array()]
}

/// Refuses a transform the instance table can't hold: non-finite, or singular (no finite
/// inverse for the world-to-object rows).
pub(crate) fn check_transform(index: usize, object_to_world: &Mat4) -> Result<()> {
    if !object_to_world.is_finite() || !object_to_world.inverse().is_finite() {
        return Err(Error::Invalid(format!("instance {index} has a singular transform")));
    }
    Ok(())
}

/// The instance-table entry of `mesh` placed by the affine `object_to_world` (which
/// [`check_transform`] has accepted), whose world box is `bounds`: both matrices as the three
/// rows the shaders read. A mirroring transform needs nothing more: the shaders take normals
/// through the inverse transpose, which keeps the front side (glsl/path.glsl).
pub(crate) fn placed_instance(object_to_world: &Mat4, mesh: u32, bounds: &Aabb) -> GpuInstance {
    let [o0, o1, o2] = rows(object_to_world);
    let [w0, w1, w2] = rows(&object_to_world.inverse());
    GpuInstance {
        world_to_object_0: w0,
        world_to_object_1: w1,
        world_to_object_2: w2,
        object_to_world_0: o0,
        object_to_world_1: o1,
        object_to_world_2: o2,
        world_min: bounds.min.into(),
        mesh,
        world_max: bounds.max.into(),
        _pad: 0,
    }
}

fn luminance(c: Vec3) -> f32 {
    c.dot(Vec3::new(0.2126, 0.7152, 0.0722))
}

struct FlatMesh {
    bih: Bih,
    positions: Vec<TrianglePositions>,
    triangles: Vec<[u32; 3]>,
    materials: Vec<u32>,
}

impl SceneData {
    /// Flattens `scene`, building both BIH levels with `params`.
    pub fn build(scene: &Scene, params: &BihParams) -> Result<SceneData> {
        let start = Instant::now();
        if params.max_depth == 0 || params.max_depth > 64 {
            return Err(Error::Invalid(format!("BIH max depth {} is outside 1..=64", params.max_depth)));
        }
        if params.leaf_size == 0 || params.object_leaf_size == 0 {
            return Err(Error::Invalid("BIH leaf sizes must be at least 1".into()));
        }
        if !(params.empty_cut > 0.0 && params.empty_cut <= 1.0) {
            return Err(Error::Invalid(format!("BIH empty cut {} is outside (0, 1]", params.empty_cut)));
        }
        if let CutPrice::Fixed(k) = params.empty_cut_price {
            if !(k >= 0.0 && k.is_finite()) {
                return Err(Error::Invalid(format!("BIH empty cut price {k} is not a finite number >= 0")));
            }
        }
        scene.validate()?;
        if params.instances == Instances::Flatten && !(scene.instances.len() == 1 && scene.instances[0].object_to_world == Mat4::IDENTITY) {
            let mut data = SceneData::build(&scene.flattened(), &BihParams { instances: Instances::Keep, ..*params })?;
            data.report.params = *params;
            data.report.flattened = Some(scene.instances.len() as u32);
            data.report.total_seconds = start.elapsed().as_secs_f64();
            return Ok(data);
        }

        // Level 1: a BIH over each mesh's faces, meshes in parallel.
        let faces_start = Instant::now();
        let flat: Vec<FlatMesh> = scene
            .meshes
            .par_iter()
            .map(|mesh| {
                let corners = |t: &[u32; 3]| t.map(|i| mesh.positions[i as usize]);
                // Zero-area triangles are never hit (pbrt-v4), so they are left out here rather
                // than tested for in every triangle test on the GPU.
                let kept: Vec<usize> = (0..mesh.triangles.len())
                    .filter(|&i| {
                        let [p0, p1, p2] = corners(&mesh.triangles[i]);
                        !zero_area(p0, p1, p2)
                    })
                    .collect();
                let bounds: Vec<Aabb> = kept.iter().map(|&i| Aabb::from_points(corners(&mesh.triangles[i]))).collect();
                let bih = bih::build(&bounds, params);
                let triangles: Vec<[u32; 3]> = bih.order.iter().map(|&i| mesh.triangles[kept[i as usize]]).collect();
                let materials = bih.order.iter().map(|&i| mesh.triangle_materials[kept[i as usize]]).collect();
                let positions = triangles
                    .iter()
                    .map(|t| {
                        TrianglePositions::new(corners(t))
                    })
                    .collect();
                FlatMesh { bih, positions, triangles, materials }
            })
            .collect();
        let faces_seconds = faces_start.elapsed().as_secs_f64();

        let mut data = SceneData { max_depth: params.max_depth, environment: scene.environment, ..Default::default() };
        data.report.params = *params;
        let mut face_stats = BihStats { build_seconds: faces_seconds, ..Default::default() };
        for (mesh, f) in scene.meshes.iter().zip(&flat) {
            let root_node = data.nodes.len() as u32;
            let vertex_base = data.vertices.len() as u32;
            let first_triangle = data.triangles.len() as u32;
            data.nodes.extend(f.bih.relocated_nodes(root_node));
            let wide_root = data.wide_nodes.len() as u32;
            if data.node_layout() == NodeLayout::Wide {
                data.wide_nodes.extend(bih::wide::collapse(&data.nodes, root_node, wide_root));
            }
            data.vertices.extend((0..mesh.positions.len()).map(|i| GpuVertex {
                normal: mesh.normals.get(i).copied().unwrap_or(Vec3::ZERO).into(),
                uv: mesh.uvs.get(i).copied().unwrap_or_default().into(),
            }));
            data.triangle_positions.extend_from_slice(&f.positions);
            data.triangles.extend(f.triangles.iter().zip(&f.materials).map(|(t, &m)| GpuTriangle {
                v0: vertex_base + t[0],
                v1: vertex_base + t[1],
                v2: vertex_base + t[2],
                material: m,
            }));
            let b = if f.bih.bounds.is_empty() { Aabb { min: Vec3::ZERO, max: Vec3::ZERO } } else { f.bih.bounds };
            data.meshes.push(GpuMesh {
                bounds_min: b.min.into(),
                root_node,
                bounds_max: b.max.into(),
                first_triangle,
                triangle_count: f.triangles.len() as u32,
                wide_root,
            });
            face_stats.nodes += f.bih.stats.nodes;
            face_stats.leaves += f.bih.stats.leaves;
            face_stats.empty_leaves += f.bih.stats.empty_leaves;
            face_stats.depth = face_stats.depth.max(f.bih.stats.depth);
            face_stats.largest_leaf = face_stats.largest_leaf.max(f.bih.stats.largest_leaf);
        }

        // Level 2: a BIH over the instances' world boxes. Instances of empty meshes are dropped.
        let placed: Vec<(usize, Aabb)> = scene
            .instances
            .iter()
            .enumerate()
            .filter(|(_, inst)| !flat[inst.mesh as usize].bih.bounds.is_empty())
            .map(|(i, inst)| (i, flat[inst.mesh as usize].bih.bounds.transformed(&inst.object_to_world)))
            .collect();
        let boxes: Vec<Aabb> = placed.iter().map(|p| p.1).collect();
        let objects = bih::build(&boxes, &params.for_objects());
        data.object_root = data.nodes.len() as u32;
        data.nodes.extend(objects.relocated_nodes(data.object_root));
        data.object_wide_root = data.wide_nodes.len() as u32;
        data.collapse_objects();
        data.bounds = if objects.bounds.is_empty() { Aabb { min: Vec3::ZERO, max: Vec3::ZERO } } else { objects.bounds };
        for &k in &objects.order {
            let (index, bounds) = placed[k as usize];
            let inst = &scene.instances[index];
            check_transform(index, &inst.object_to_world)?;
            data.instances.push(placed_instance(&inst.object_to_world, inst.mesh, &bounds));
            data.instance_order.push(index as u32);
        }

        data.materials = scene
            .materials
            .iter()
            .map(|m| GpuMaterial {
                base_color: m.base_color.into(),
                kind: match m.kind {
                    MaterialKind::Diffuse => material::DIFFUSE,
                    MaterialKind::Mirror => material::MIRROR,
                    MaterialKind::Dielectric => material::DIELECTRIC,
                },
                emission: m.emission.into(),
                ior: m.ior,
                base_color_texture: m.base_color_texture.unwrap_or(limits::NONE),
                flags: 0,
            })
            .collect();
        for t in &scene.textures {
            data.textures.push(GpuTexture { offset: data.texels.len() as u32, width: t.width, height: t.height, _pad: 0 });
            data.texels.extend(t.texels.iter().map(|&c| u32::from_le_bytes(c)));
        }
        data.build_lights(scene);
        data.report = BuildReport { params: *params, faces: face_stats, objects: objects.stats.clone(), flattened: None, wide_records: data.wide_nodes.len() as u32, total_seconds: start.elapsed().as_secs_f64() };
        Ok(data)
    }

    /// One light per emissive triangle of every instance, plus the punctual lights, chosen with
    /// probability proportional to emitted power: pi * area * luminance(Le) for a two-sided
    /// Lambertian emitter's one side (the constant factor only has to be consistent), 4 pi I for
    /// a point light and pi R^2 E for a directional light over the scene's bounding disc.
    fn build_lights(&mut self, scene: &Scene) {
        let mut lights = Vec::new();
        for (i, inst) in self.instances.iter().enumerate() {
            let mesh = &self.meshes[inst.mesh as usize];
            let m = scene.instances[self.instance_order[i] as usize].object_to_world;
            for t in mesh.first_triangle..mesh.first_triangle + mesh.triangle_count {
                let emission = Vec3::from(self.materials[self.triangles[t as usize].material as usize].emission);
                if luminance(emission) <= 0.0 {
                    continue;
                }
                let light = GpuLight { kind: light::TRIANGLE, instance: i as u32, triangle: t, ..Default::default() };
                if let Some(l) = self.with_world_area(light, &m) {
                    lights.push(l);
                }
            }
        }
        lights.extend(scene.lights.iter().map(|l| match *l {
            PunctualLight::Point { position, intensity } => {
                GpuLight { kind: light::POINT, vector: position.into(), power: intensity.into(), ..Default::default() }
            }
            PunctualLight::Directional { direction, irradiance } => {
                GpuLight { kind: light::DIRECTIONAL, vector: direction.normalize().into(), power: irradiance.into(), ..Default::default() }
            }
        }));
        self.set_lights(lights);
    }

    /// An emissive-triangle light with its area under the transform `m`; None if degenerate.
    pub(crate) fn with_world_area(&self, light: GpuLight, m: &Mat4) -> Option<GpuLight> {
        let p = &self.triangle_positions[light.triangle as usize];
        let [a, b, c] = p.corners().map(|q| m.transform_point3(q));
        let area = 0.5 * (b - a).cross(c - a).length();
        (area > 0.0 && area.is_finite()).then_some(GpuLight { area, ..light })
    }

    /// The selection weight of a light: its emitted power (see `build_lights`).
    fn light_weight(&self, l: &GpuLight) -> f32 {
        use std::f32::consts::PI;
        match l.kind {
            light::TRIANGLE => PI * l.area * luminance(self.materials[self.triangles[l.triangle as usize].material as usize].emission.into()),
            light::POINT => 4.0 * PI * luminance(l.power.into()),
            _ => {
                let radius = 0.5 * self.bounds.extent().length().max(1e-3);
                PI * radius * radius * luminance(l.power.into())
            }
        }
    }

    /// Installs `lights` (dropping those that emit nothing) with their selection pdfs and CDF.
    pub(crate) fn set_lights(&mut self, lights: Vec<GpuLight>) {
        let weighted: Vec<(f32, GpuLight)> = lights.into_iter().map(|l| (self.light_weight(&l), l)).filter(|(w, _)| *w > 0.0).collect();
        let total: f64 = weighted.iter().map(|l| l.0 as f64).sum();
        let mut cdf = 0.0f64;
        let count = weighted.len();
        self.lights = weighted
            .into_iter()
            .enumerate()
            .map(|(i, (w, mut l))| {
                cdf += w as f64;
                l.select_pdf = (w as f64 / total) as f32;
                // The last CDF entry is exactly 1 so a random number in [0, 1) always finds a light.
                l.cdf = if i + 1 == count { 1.0 } else { (cdf / total) as f32 };
                l
            })
            .collect();
        self.light_weight_total = total as f32;
    }

    /// Frame constants for a render with this camera and these settings.
    pub fn frame_params(&self, camera: &crate::scene::Camera, width: u32, height: u32, bounces: u32, seed: u32) -> FrameParams {
        let tan_y = (0.5 * camera.yfov).tan();
        let aspect = width as f32 / height as f32;
        let right = camera.forward.cross(camera.up).normalize();
        let extent = self.bounds.extent().length();
        FrameParams {
            camera_origin: camera.position.into(),
            width,
            camera_forward: camera.forward.into(),
            height,
            camera_right: (right * tan_y * aspect).into(),
            bounces,
            camera_up: (camera.up * tan_y).into(),
            seed,
            environment: self.environment.into(),
            light_count: self.lights.len() as u32,
            scene_min: self.bounds.min.into(),
            instance_count: self.instances.len() as u32,
            scene_max: self.bounds.max.into(),
            light_weight_total: self.light_weight_total,
            object_root: self.object_root,
            frame: 0,
            // Relative to the scene's size: float positions carry ~1e-7 relative error, so 1e-5 of
            // the diagonal clears self-intersection at every scale without visible light leaks.
            ray_epsilon: (extent * 1e-5).max(1e-6),
            object_wide_root: self.object_wide_root,
        }
    }

    /// Triangles of every instance (a mesh placed twice counts twice): what a linear scan tests
    /// per ray.
    pub fn instanced_triangles(&self) -> u64 {
        self.instances.iter().map(|i| self.meshes[i.mesh as usize].triangle_count as u64).sum()
    }

    /// Whether the GPU's corner buffer holds `PackedCorners` (the `PACKED_CORNERS` constant).
    pub fn packed_corners(&self) -> bool {
        self.report.params.triangle_layout == RecordLayout::Packed
    }

    /// The GPU's corner buffer: `triangle_positions` as they are (padded), or packed to nine
    /// floats per triangle. The CPU keeps the padded form (the reference reads it).
    pub fn corner_bytes(&self) -> Vec<u8> {
        if !self.packed_corners() {
            return bytemuck::cast_slice(&self.triangle_positions).to_vec();
        }
        let packed: Vec<PackedCorners> = self
            .triangle_positions
            .iter()
            .map(|t| {
                let xyz = |p: [f32; 4]| [p[0], p[1], p[2]];
                PackedCorners { p0: xyz(t.p0), p1: xyz(t.p1), p2: xyz(t.p2) }
            })
            .collect();
        bytemuck::cast_slice(&packed).to_vec()
    }

    /// Bytes of the GPU's corner buffer.
    pub fn corner_buffer_bytes(&self) -> u64 {
        (self.report.params.triangle_layout.corner_size() * self.triangle_positions.len()) as u64
    }

    /// How the GPU's node storage buffer holds the trees (the `PACKED_NODES` and `WIDE_NODES`
    /// constants).
    pub fn node_layout(&self) -> NodeLayout {
        self.report.params.node_layout
    }

    /// The GPU's node storage buffer: `nodes` as they are (padded), packed to three words per
    /// node, or the wide records. The CPU keeps the padded nodes (the uniform buffer holds them,
    /// and the reference reads them or, with `NodeLayout::Wide`, the wide records).
    pub fn node_bytes(&self) -> Vec<u8> {
        match self.node_layout() {
            NodeLayout::Padded => bytemuck::cast_slice(&self.nodes).to_vec(),
            NodeLayout::Packed => {
                let packed: Vec<PackedBihNode> = self.nodes.iter().map(|n| PackedBihNode { header: n.header, left_max: n.left_max, right_min: n.right_min }).collect();
                bytemuck::cast_slice(&packed).to_vec()
            }
            NodeLayout::Wide => bytemuck::cast_slice(&self.wide_nodes).to_vec(),
        }
    }

    /// With `NodeLayout::Wide`: replaces the object BIH's wide records (the last in the buffer)
    /// with those of `nodes[object_root..]`, as built or rebuilt.
    pub(crate) fn collapse_objects(&mut self) {
        if self.node_layout() == NodeLayout::Wide {
            self.wide_nodes.truncate(self.object_wide_root as usize);
            self.wide_nodes.extend(bih::wide::collapse(&self.nodes, self.object_root, self.object_wide_root));
        }
    }

    /// The uniform node buffer of `--nodes uniform` (the seed's constant memory): always padded
    /// nodes, the first `UNIFORM_NODES` of them, zeros after (a larger tree is refused before
    /// any kernel reads it).
    pub fn uniform_node_bytes(&self) -> Vec<u8> {
        let mut uniform = vec![BihNode::default(); limits::UNIFORM_NODES as usize];
        let n = self.nodes.len().min(uniform.len());
        uniform[..n].copy_from_slice(&self.nodes[..n]);
        bytemuck::cast_slice(&uniform).to_vec()
    }

    /// Bytes of the GPU's node storage buffer.
    pub fn node_buffer_bytes(&self) -> u64 {
        let records = if self.node_layout() == NodeLayout::Wide { self.wide_nodes.len() } else { self.nodes.len() };
        (self.node_layout().node_size() * records) as u64
    }

    /// Bytes of device memory the arrays need.
    pub fn device_bytes(&self) -> u64 {
        use std::mem::size_of_val;
        (self.node_buffer_bytes() as usize + self.corner_buffer_bytes() as usize + size_of_val(&self.triangles[..])
            + size_of_val(&self.vertices[..]) + size_of_val(&self.meshes[..]) + size_of_val(&self.instances[..])
            + size_of_val(&self.materials[..]) + size_of_val(&self.textures[..]) + size_of_val(&self.texels[..])
            + size_of_val(&self.lights[..])) as u64
    }
}
