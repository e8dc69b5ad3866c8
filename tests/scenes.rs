//! Scene loading: the seed scenes, the shared glTF sample models, the TOML format's errors, the
//! procedural shapes and the scene-level helpers (validation, bounds, default camera, stats).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{Mat4, Vec3};
use strahl::scene::shapes::{self, TorusKnot};
use strahl::scene::{Camera, Instance, Material, MaterialKind, Mesh, PunctualLight, Scene, DEFAULT_ENVIRONMENT};
use strahl::Error;

fn project_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn load(path: &Path) -> Scene {
    Scene::load(path).unwrap_or_else(|e| panic!("loading {}: {e}", path.display()))
}

/// A fresh directory for one test's temporary files.
fn temp_dir(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("strahl-scenes-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn write(dir: &Path, name: &str, contents: impl AsRef<[u8]>) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, contents).unwrap();
    path
}

fn geometric_normal(mesh: &Mesh, t: [u32; 3]) -> Vec3 {
    let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
    (b - a).cross(c - a)
}

fn centroid(mesh: &Mesh, t: [u32; 3]) -> Vec3 {
    t.iter().map(|&i| mesh.positions[i as usize]).sum::<Vec3>() / 3.0
}

/// Every directed edge appears once and its reverse once: the surface is closed and all its
/// triangles are wound the same way round.
fn assert_closed_and_consistent(mesh: &Mesh) {
    let mut edges: HashMap<(u32, u32), u32> = HashMap::new();
    for t in &mesh.triangles {
        for k in 0..3 {
            *edges.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
        }
    }
    for (&(a, b), &n) in &edges {
        assert_eq!(n, 1, "{}: directed edge {a}->{b} used {n} times (inconsistent winding)", mesh.name);
        assert_eq!(edges.get(&(b, a)), Some(&1), "{}: edge {a}-{b} is a boundary", mesh.name);
    }
}

// ---------------------------------------------------------------------------------------------
// Seed scenes

struct Seed {
    name: &'static str,
    vertices: u64,
    triangles: u64,
    objects: u32,
    spheres: usize,
}

const ROOM_TRIANGLES: u64 = 12 + 2 + 6 * 12;

fn seeds() -> Vec<Seed> {
    let mut v = vec![
        Seed { name: "base", vertices: 60, triangles: ROOM_TRIANGLES, objects: 8, spheres: 0 },
        Seed { name: "cube", vertices: 68, triangles: ROOM_TRIANGLES + 12, objects: 9, spheres: 0 },
        Seed { name: "monkey", vertices: 567, triangles: ROOM_TRIANGLES + 1014, objects: 9, spheres: 0 },
    ];
    let names = ["spheres1", "spheres2", "spheres3", "spheres4", "spheres5"];
    for (i, name) in names.into_iter().enumerate() {
        let n = i as u64 + 1;
        v.push(Seed {
            name,
            vertices: 60 + 1986 * n,
            triangles: ROOM_TRIANGLES + 3968 * n,
            objects: 8 + n as u32,
            spheres: n as usize,
        });
    }
    v
}

/// Material kinds of the triangles of one instance.
fn instance_kinds(scene: &Scene, inst: &Instance) -> Vec<MaterialKind> {
    let mesh = &scene.meshes[inst.mesh as usize];
    mesh.triangle_materials.iter().map(|&m| scene.materials[m as usize].kind).collect()
}

fn world_aabb(scene: &Scene, inst: &Instance) -> strahl::geometry::Aabb {
    scene.meshes[inst.mesh as usize].bounds().transformed(&inst.object_to_world)
}

/// Whether a point is inside the view frustum of `cam` for an image of the given aspect.
fn in_frustum(cam: &Camera, aspect: f32, p: Vec3) -> bool {
    let right = cam.forward.cross(cam.up);
    let d = p - cam.position;
    let z = d.dot(cam.forward);
    let half = (0.5 * cam.yfov).tan();
    z > 0.0 && (d.dot(cam.up) / z).abs() <= half * (1.0 + 1e-4) && (d.dot(right) / z).abs() <= half * aspect * (1.0 + 1e-4)
}

#[test]
fn seed_scenes_have_the_seed_counts() {
    for seed in seeds() {
        let path = project_dir().join("scenes").join(format!("{}.toml", seed.name));
        let scene = load(&path);
        let stats = scene.stats();
        assert_eq!(stats.vertices, seed.vertices, "{}: vertices", seed.name);
        assert_eq!(stats.triangles, seed.triangles, "{}: triangles", seed.name);
        assert_eq!(stats.objects, seed.objects, "{}: objects", seed.name);
        assert_eq!(stats.cameras, 1, "{}: cameras", seed.name);
        assert!(scene.has_emitters(), "{}: no emitter", seed.name);
        assert_eq!(stats.emissive_triangles, 2, "{}: the ceiling quad is the only emitter", seed.name);
        assert_eq!(scene.environment, Vec3::ZERO, "{}: a lit room needs no environment", seed.name);
        assert_eq!((scene.settings.width, scene.settings.height), (Some(640), Some(480)), "{}", seed.name);

        // The room encloses everything, and the camera is inside it.
        let bounds = scene.world_bounds();
        assert!((bounds.min - Vec3::new(-2.5, 0.0, -2.5)).abs().max_element() < 1e-5, "{}: {bounds:?}", seed.name);
        assert!((bounds.max - Vec3::new(2.5, 3.0, 2.5)).abs().max_element() < 1e-5, "{}: {bounds:?}", seed.name);
        let cam = scene.camera(None).unwrap();
        assert!(cam.position.cmpgt(bounds.min).all() && cam.position.cmplt(bounds.max).all(), "{}", seed.name);

        // Objects other than the room don't interpenetrate (their boxes may touch).
        let room = &scene.instances[0];
        assert_eq!(scene.meshes[room.mesh as usize].triangles.len(), 12);
        let boxes: Vec<_> = scene.instances[1..].iter().map(|i| world_aabb(&scene, i)).collect();
        for (i, a) in boxes.iter().enumerate() {
            for (j, b) in boxes.iter().enumerate().skip(i + 1) {
                let overlap = a.max.min(b.max) - a.min.max(b.min);
                assert!(overlap.min_element() <= 1e-4, "{}: objects {} and {} overlap: {a:?} {b:?}", seed.name, i + 1, j + 1);
            }
        }

        // Spheres: the right number, each in view of the camera.
        let spheres: Vec<&Instance> =
            scene.instances.iter().filter(|i| scene.meshes[i.mesh as usize].positions.len() == 1986).collect();
        assert_eq!(spheres.len(), seed.spheres, "{}: spheres", seed.name);
        for s in &spheres {
            let b = world_aabb(&scene, s);
            assert!(in_frustum(&cam, 4.0 / 3.0, b.center()), "{}: sphere at {} not in view", seed.name, b.center());
        }
        let sphere_kinds: Vec<MaterialKind> = spheres.iter().map(|s| instance_kinds(&scene, s)[0]).collect();
        if seed.spheres == 1 {
            assert!(matches!(sphere_kinds[0], MaterialKind::Dielectric | MaterialKind::Mirror), "{}", seed.name);
        }
        if seed.spheres >= 2 {
            assert!(sphere_kinds.contains(&MaterialKind::Mirror), "{}: no mirror sphere", seed.name);
            assert!(sphere_kinds.contains(&MaterialKind::Dielectric), "{}: no glass sphere", seed.name);
            let glass = scene.materials.iter().find(|m| m.kind == MaterialKind::Dielectric).unwrap();
            assert_eq!(glass.ior, 1.5);
        }

        // Multi-bounce paths: a mirror surface in the room itself.
        let mirror_boxes = scene.instances[1..]
            .iter()
            .filter(|i| scene.meshes[i.mesh as usize].positions.len() == 8)
            .filter(|i| instance_kinds(&scene, i).contains(&MaterialKind::Mirror))
            .count();
        assert_eq!(mirror_boxes, 1, "{}: mirror panel", seed.name);
    }
}

#[test]
fn seed_room_has_coloured_side_walls_and_a_downward_light() {
    let scene = load(&project_dir().join("scenes/base.toml"));
    let room = &scene.meshes[scene.instances[0].mesh as usize];
    let colour_of_wall = |outward: Vec3| {
        let t = room.triangles.iter().position(|&t| geometric_normal(room, t).normalize().dot(-outward) > 0.99).unwrap();
        scene.materials[room.triangle_materials[t] as usize].name.clone()
    };
    assert_eq!(colour_of_wall(Vec3::NEG_X), "red");
    assert_eq!(colour_of_wall(Vec3::X), "green");
    assert_eq!(colour_of_wall(Vec3::Y), "white");
    // The light quad's front faces the floor after its 180° turn.
    let light = scene.instances.iter().find(|i| instance_kinds(&scene, i).len() == 2).unwrap();
    let mesh = &scene.meshes[light.mesh as usize];
    for &t in &mesh.triangles {
        let n = light.object_to_world.transform_vector3(geometric_normal(mesh, t));
        assert!(n.normalize().dot(Vec3::NEG_Y) > 0.99, "light faces {n}");
    }
    let area: f32 = mesh.triangles.iter().map(|&t| 0.5 * geometric_normal(mesh, t).length()).sum();
    assert!((area - 0.5).abs() < 1e-4, "light area {area}");
}

// ---------------------------------------------------------------------------------------------
// Shared glTF sample models

fn models_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/models"));
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipping: shared models not found at {}", dir.display());
        None
    }
}

/// Every variant of a model that exists: (variant, path).
fn variants(models: &Path, model: &str) -> Vec<(String, PathBuf)> {
    let mut out = Vec::new();
    for (variant, ext) in [("glTF", "gltf"), ("glTF-Binary", "glb"), ("glTF-Embedded", "gltf")] {
        let path = models.join(model).join(variant).join(format!("{model}.{ext}"));
        if path.is_file() {
            out.push((variant.to_string(), path));
        }
    }
    assert!(!out.is_empty(), "no variant of {model} found");
    out
}

struct Expected {
    model: &'static str,
    triangles: u64,
    unique: u64,
    meshes: u32,
    objects: u32,
    textures: u32,
    cameras: u32,
}

const MODELS: &[Expected] = &[
    Expected { model: "2CylinderEngine", triangles: 121496, unique: 75730, meshes: 29, objects: 67, textures: 0, cameras: 1 },
    Expected { model: "Box", triangles: 12, unique: 12, meshes: 1, objects: 1, textures: 0, cameras: 0 },
    Expected { model: "BoxInterleaved", triangles: 12, unique: 12, meshes: 1, objects: 1, textures: 0, cameras: 0 },
    Expected { model: "BoxTextured", triangles: 12, unique: 12, meshes: 1, objects: 1, textures: 1, cameras: 0 },
    Expected { model: "BoxVertexColors", triangles: 12, unique: 12, meshes: 1, objects: 1, textures: 0, cameras: 0 },
    Expected { model: "Cameras", triangles: 2, unique: 2, meshes: 1, objects: 1, textures: 0, cameras: 1 },
    Expected { model: "Duck", triangles: 4212, unique: 4212, meshes: 1, objects: 1, textures: 1, cameras: 1 },
    Expected { model: "EmissiveStrengthTest", triangles: 90, unique: 90, meshes: 6, objects: 6, textures: 1, cameras: 0 },
    Expected { model: "MeshPrimitiveModes", triangles: 16, unique: 16, meshes: 7, objects: 7, textures: 0, cameras: 0 },
    Expected { model: "SimpleMeshes", triangles: 2, unique: 1, meshes: 1, objects: 2, textures: 0, cameras: 0 },
    Expected { model: "SimpleSparseAccessor", triangles: 12, unique: 12, meshes: 1, objects: 1, textures: 0, cameras: 0 },
    Expected { model: "TextureCoordinateTest", triangles: 10, unique: 10, meshes: 5, objects: 5, textures: 1, cameras: 0 },
    Expected { model: "Triangle", triangles: 1, unique: 1, meshes: 1, objects: 1, textures: 0, cameras: 0 },
    Expected { model: "TriangleWithoutIndices", triangles: 1, unique: 1, meshes: 1, objects: 1, textures: 0, cameras: 0 },
];

#[test]
fn shared_models_load_with_the_documented_counts() {
    let Some(models) = models_dir() else { return };
    for e in MODELS {
        let mut first: Option<(String, Scene)> = None;
        for (variant, path) in variants(&models, e.model) {
            let scene = load(&path);
            let s = scene.stats();
            let what = format!("{} ({variant})", e.model);
            assert_eq!(s.triangles, e.triangles, "{what}: scene triangles");
            assert_eq!(s.unique_triangles, e.unique, "{what}: unique triangles");
            assert_eq!(s.meshes, e.meshes, "{what}: meshes");
            assert_eq!(s.objects, e.objects, "{what}: instances");
            assert_eq!(s.textures, e.textures, "{what}: textures");
            assert_eq!(s.cameras, e.cameras, "{what}: cameras");
            for t in &scene.textures {
                assert_eq!(t.texels.len() as u64, t.width as u64 * t.height as u64, "{what}: texture size");
            }
            if let Some((v0, s0)) = &first {
                // Variants of one model differ only in packaging: the scene must come out the same.
                assert_eq!(scene.stats(), s0.stats(), "{what} vs {v0}");
                for (a, b) in scene.meshes.iter().zip(&s0.meshes) {
                    assert_eq!(a.positions, b.positions, "{what} vs {v0}: positions of {}", a.name);
                    assert_eq!(a.triangles, b.triangles, "{what} vs {v0}: triangles of {}", a.name);
                    assert_eq!(a.uvs, b.uvs, "{what} vs {v0}: uvs of {}", a.name);
                }
                for (a, b) in scene.textures.iter().zip(&s0.textures) {
                    assert!(a.texels == b.texels, "{what} vs {v0}: texture {}", a.name);
                }
            } else {
                first = Some((variant, scene));
            }
        }
    }
}

#[test]
fn emissive_strength_multiplies_the_emissive_factor() {
    let Some(models) = models_dir() else { return };
    for (variant, path) in variants(&models, "EmissiveStrengthTest") {
        let scene = load(&path);
        for strength in [1.0f32, 2.0, 4.0, 8.0, 16.0] {
            let name = format!("Emit{strength}");
            let m = scene.materials.iter().find(|m| m.name == name).unwrap_or_else(|| panic!("{variant}: no {name}"));
            let expected = Vec3::new(0.1, 0.5, 0.9) * strength;
            assert!((m.emission - expected).abs().max_element() < 1e-5, "{variant} {name}: {}", m.emission);
        }
        assert!(scene.has_emitters());
        assert_eq!(scene.environment, Vec3::ZERO, "emitters present: black environment");
        // Five emissive cubes of 12 triangles; the backdrop does not emit.
        assert_eq!(scene.stats().emissive_triangles, 60, "{variant}");
    }
}

#[test]
fn model_details_come_through() {
    let Some(models) = models_dir() else { return };
    // Sparse accessor: three positions replaced by the sparse values.
    let scene = load(&models.join("SimpleSparseAccessor/glTF/SimpleSparseAccessor.gltf"));
    let p = &scene.meshes[0].positions;
    assert_eq!((p[8], p[10], p[12]), (Vec3::new(1.0, 2.0, 0.0), Vec3::new(3.0, 3.0, 0.0), Vec3::new(5.0, 4.0, 0.0)));

    // No material: one shared default material, white diffuse; no emitter → default environment.
    let scene = load(&models.join("BoxVertexColors/glTF/BoxVertexColors.gltf"));
    assert_eq!(scene.materials.len(), 1);
    assert_eq!(scene.materials[0].base_color, Vec3::ONE);
    assert_eq!(scene.materials[0].kind, MaterialKind::Diffuse);
    assert!(!scene.has_emitters());
    assert_eq!(scene.environment, DEFAULT_ENVIRONMENT);

    // Flat triangle without normals stays flat; Box has normals for every vertex.
    let scene = load(&models.join("Triangle/glTF/Triangle.gltf"));
    assert!(scene.meshes[0].normals.is_empty());
    let scene = load(&models.join("Box/glTF/Box.gltf"));
    assert_eq!(scene.meshes[0].normals.len(), scene.meshes[0].positions.len());

    // Textured box: texture referenced by its material, UVs present.
    let scene = load(&models.join("BoxTextured/glTF/BoxTextured.gltf"));
    assert_eq!(scene.materials[0].base_color_texture, Some(0));
    assert_eq!(scene.meshes[0].uvs.len(), scene.meshes[0].positions.len());

    // Cameras: the perspective camera at (0.5, 0.5, 3) looking down -Z; orthographic skipped.
    let scene = load(&models.join("Cameras/glTF/Cameras.gltf"));
    let cam = scene.camera(None).unwrap();
    assert!((cam.position - Vec3::new(0.5, 0.5, 3.0)).length() < 1e-6);
    assert!((cam.forward - Vec3::NEG_Z).length() < 1e-6 && (cam.up - Vec3::Y).length() < 1e-6);
    assert!((cam.yfov - 0.7).abs() < 1e-6);
    assert!(matches!(scene.camera(Some(1)), Err(Error::Invalid(_))));

    // MeshPrimitiveModes: points and lines give empty meshes, the fan's triangles all share vertex 0.
    let scene = load(&models.join("MeshPrimitiveModes/glTF/MeshPrimitiveModes.gltf"));
    let per_mesh: Vec<usize> = scene.meshes.iter().map(|m| m.triangles.len()).collect();
    assert_eq!(per_mesh, vec![0, 0, 0, 0, 6, 4, 6]);
    // All triangles of the three triangle meshes face the same way (+Z, the file's front).
    for mesh in &scene.meshes[4..] {
        for &t in &mesh.triangles {
            let n = geometric_normal(mesh, t);
            assert!(n.z > 0.0 || n.length() == 0.0, "{}: triangle {t:?} faces {n}", mesh.name);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Hand-written glTF files

fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

fn f32_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// A glTF whose one buffer holds `positions` (VEC3 floats) as a data: URI, with the given extra
/// JSON members spliced into the root object and the given primitive mode.
fn gltf_json(positions: &[f32], mode: u32, extra: &str) -> String {
    let bytes = f32_bytes(positions);
    let count = positions.len() / 3;
    let (mut min, mut max) = (Vec3::INFINITY, Vec3::NEG_INFINITY);
    for p in positions.chunks(3) {
        min = min.min(Vec3::from_slice(p));
        max = max.max(Vec3::from_slice(p));
    }
    format!(
        r#"{{
  "asset": {{ "version": "2.0" }},
  "buffers": [{{ "byteLength": {len}, "uri": "data:application/octet-stream;base64,{data}" }}],
  "bufferViews": [{{ "buffer": 0, "byteLength": {len} }}],
  "accessors": [{{ "bufferView": 0, "componentType": 5126, "count": {count}, "type": "VEC3",
                   "min": [{}, {}, {}], "max": [{}, {}, {}] }}],
  "meshes": [{{ "primitives": [{{ "attributes": {{ "POSITION": 0 }}, "mode": {mode} }}] }}],
  {extra}
}}"#,
        min.x,
        min.y,
        min.z,
        max.x,
        max.y,
        max.z,
        len = bytes.len(),
        data = base64(&bytes),
    )
}

#[test]
fn negative_scale_node_loads_with_negative_determinant() {
    let dir = temp_dir("negative-scale");
    let json = gltf_json(
        &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        4,
        r#""nodes": [{ "mesh": 0, "scale": [-1, 1, 1] }], "scenes": [{ "nodes": [0] }], "scene": 0"#,
    );
    let scene = load(&write(&dir, "mirrored.gltf", json));
    assert_eq!(scene.instances.len(), 1);
    assert!(scene.instances[0].object_to_world.determinant() < 0.0);
    // The mesh itself is untouched: the renderer flips the winding per instance.
    assert_eq!(scene.meshes[0].triangles, vec![[0, 1, 2]]);

    let toml = r#"
[materials.white]
[[objects]]
shape = "box"
material = "white"
scale = [-1.0, 1.0, 1.0]
"#;
    let scene = load(&write(&dir, "mirrored.toml", toml));
    assert!(scene.instances[0].object_to_world.determinant() < 0.0);
}

#[test]
fn strips_and_fans_keep_the_front_face() {
    let dir = temp_dir("strips");
    // A quad in the XY plane as a strip (0,1,2,3 zig-zag) and as a fan; both CCW seen from +Z.
    let strip = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 2.0, 0.0, 1.0, 2.0, 0.0];
    let fan = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0];
    let nodes = r#""nodes": [{ "mesh": 0 }]"#;
    for (name, positions, mode, tris) in [("strip", &strip[..], 5, 4), ("fan", &fan[..], 6, 2)] {
        let scene = load(&write(&dir, &format!("{name}.gltf"), gltf_json(positions, mode, nodes)));
        let mesh = &scene.meshes[0];
        assert_eq!(mesh.triangles.len(), tris, "{name}");
        for &t in &mesh.triangles {
            assert!(geometric_normal(mesh, t).z > 0.0, "{name}: triangle {t:?} is wound backwards");
        }
    }
}

#[test]
fn gltf_lights_and_material_kinds() {
    let dir = temp_dir("lights");
    let extra = r#"
  "extensionsUsed": ["KHR_lights_punctual", "KHR_materials_transmission", "KHR_materials_ior"],
  "extensions": { "KHR_lights_punctual": { "lights": [
      { "type": "point", "color": [1, 0.5, 0.25], "intensity": 4 },
      { "type": "directional", "color": [1, 1, 1], "intensity": 3 },
      { "type": "spot", "intensity": 2, "spot": { "outerConeAngle": 0.5 } } ] } },
  "materials": [
      { "pbrMetallicRoughness": { "metallicFactor": 1, "roughnessFactor": 0 } },
      { "extensions": { "KHR_materials_transmission": { "transmissionFactor": 1 },
                        "KHR_materials_ior": { "ior": 1.33 } } },
      { "pbrMetallicRoughness": { "baseColorFactor": [0.2, 0.4, 0.6, 0.5], "metallicFactor": 0 } } ],
  "nodes": [
      { "translation": [1, 2, 3], "extensions": { "KHR_lights_punctual": { "light": 0 } } },
      { "rotation": [-0.70710678, 0, 0, 0.70710678], "extensions": { "KHR_lights_punctual": { "light": 1 } } },
      { "translation": [0, 5, 0], "children": [3] },
      { "translation": [0, 1, 0], "extensions": { "KHR_lights_punctual": { "light": 2 } } } ],
  "scenes": [{ "nodes": [0, 1, 2] }]"#;
    let scene = load(&write(&dir, "lights.gltf", gltf_json(&[0.0; 9], 4, extra)));
    assert_eq!(scene.lights.len(), 3);
    assert_eq!(
        scene.lights[0],
        PunctualLight::Point { position: Vec3::new(1.0, 2.0, 3.0), intensity: Vec3::new(4.0, 2.0, 1.0) }
    );
    match scene.lights[1] {
        // -90° about X turns -Z into -Y: light travelling straight down.
        PunctualLight::Directional { direction, irradiance } => {
            assert!((direction - Vec3::NEG_Y).length() < 1e-5, "{direction}");
            assert_eq!(irradiance, Vec3::splat(3.0));
        }
        other => panic!("expected a directional light, got {other:?}"),
    }
    // Spot lights become point lights; child transforms compose with their parent's.
    assert_eq!(scene.lights[2], PunctualLight::Point { position: Vec3::new(0.0, 6.0, 0.0), intensity: Vec3::splat(2.0) });
    assert!(scene.has_emitters());
    assert_eq!(scene.environment, Vec3::ZERO);
    let kinds: Vec<MaterialKind> = scene.materials.iter().map(|m| m.kind).collect();
    // The primitive has no material, so the glTF default material is appended after the file's.
    assert_eq!(kinds, vec![MaterialKind::Mirror, MaterialKind::Dielectric, MaterialKind::Diffuse, MaterialKind::Diffuse]);
    assert_eq!(scene.materials[3].base_color, Vec3::ONE);
    assert_eq!(scene.materials[1].ior, 1.33);
    assert_eq!(scene.materials[2].base_color, Vec3::new(0.2, 0.4, 0.6));
}

#[test]
fn gltf_errors_are_clear() {
    let dir = temp_dir("gltf-errors");
    let missing = dir.join("no-such-model.gltf");
    let err = Scene::load(&missing).unwrap_err();
    assert!(err.to_string().contains("no-such-model.gltf"), "{err}");

    let garbage = write(&dir, "garbage.gltf", "{ this is not json ]");
    let err = Scene::load(&garbage).unwrap_err();
    assert!(matches!(err, Error::Scene { .. }), "{err:?}");
    assert!(err.to_string().contains("garbage.gltf"), "{err}");

    let draco = write(
        &dir,
        "draco.gltf",
        r#"{ "asset": { "version": "2.0" },
             "extensionsUsed": ["KHR_draco_mesh_compression"],
             "extensionsRequired": ["KHR_draco_mesh_compression"] }"#,
    );
    match Scene::load(&draco) {
        Err(Error::Unsupported { feature, .. }) => assert_eq!(feature, "KHR_draco_mesh_compression"),
        other => panic!("expected Unsupported, got {other:?}"),
    }

    // A buffer file that is not there.
    let lost = write(
        &dir,
        "lost-buffer.gltf",
        r#"{ "asset": { "version": "2.0" }, "buffers": [{ "byteLength": 12, "uri": "gone.bin" }] }"#,
    );
    let err = Scene::load(&lost).unwrap_err();
    assert!(err.to_string().contains("lost-buffer.gltf"), "{err}");

    // An accessor that claims more elements than its buffer view holds: the reader would yield
    // no positions and the mesh would vanish with a warning; it is an error naming the accessor.
    let tri = gltf_json(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], 4, r#""nodes": [{ "mesh": 0 }], "scenes": [{ "nodes": [0] }]"#);
    assert!(tri.contains(r#""count": 3,"#));
    let short = write(&dir, "short-view.gltf", tri.replace(r#""count": 3,"#, r#""count": 5,"#));
    let err = Scene::load(&short).unwrap_err();
    assert!(matches!(err, Error::Scene { .. }) && err.to_string().contains("accessor 0 (5 elements) needs 60 bytes of buffer view 0, which holds 36"), "{err}");

    let err = Scene::load(Path::new("scene.obj")).unwrap_err();
    assert!(matches!(err, Error::Scene { .. }) && err.to_string().contains(".obj"), "{err}");
}

// ---------------------------------------------------------------------------------------------
// TOML scene files

fn toml_error(test: &str, text: &str) -> String {
    let dir = temp_dir(test);
    let path = write(&dir, "scene.toml", text);
    match Scene::load(&path) {
        Ok(_) => panic!("{test}: loaded a bad scene file"),
        Err(e) => {
            let msg = e.to_string();
            assert!(msg.contains("scene.toml"), "{test}: error does not name the file: {msg}");
            msg
        }
    }
}

#[test]
fn toml_errors_name_the_problem() {
    let msg = toml_error("unknown-key", "[materials.white]\ncolour = [1.0, 1.0, 1.0]\n");
    assert!(msg.contains("colour") && msg.contains("line 2"), "{msg}");

    let msg = toml_error("unknown-top-key", "enviroment = [0.0, 0.0, 0.0]\n");
    assert!(msg.contains("enviroment"), "{msg}");

    let msg = toml_error("unknown-shape", "[materials.m]\n[[objects]]\nshape = \"cone\"\nmaterial = \"m\"\n");
    assert!(msg.contains("cone"), "{msg}");

    let msg = toml_error("wrong-parameter", "[materials.m]\n[[objects]]\nshape = \"box\"\nmaterial = \"m\"\nradius = 1.0\n");
    assert!(msg.contains("radius") && msg.contains("box"), "{msg}");

    let msg = toml_error("unknown-material", "[[objects]]\nshape = \"sphere\"\nmaterial = \"gold\"\n");
    assert!(msg.contains("gold"), "{msg}");

    let msg = toml_error("no-material", "[[objects]]\nshape = \"sphere\"\n");
    assert!(msg.contains("material"), "{msg}");

    let msg = toml_error("light-key", "[[lights]]\nkind = \"point\"\nposition = [0.0, 1.0, 0.0]\nintensity = [1.0, 1.0, 1.0]\nrange = 3.0\n");
    assert!(msg.contains("range"), "{msg}");

    let msg = toml_error("bad-syntax", "[render\nwidth = 3\n");
    assert!(msg.contains("line 1"), "{msg}");

    let msg = toml_error("zero-scale", "[materials.m]\n[[objects]]\nshape = \"box\"\nmaterial = \"m\"\nscale = 0.0\n");
    assert!(msg.contains("scale"), "{msg}");

    let err = Scene::load(Path::new("/nonexistent/strahl/scene.toml")).unwrap_err();
    assert!(err.to_string().contains("/nonexistent/strahl/scene.toml"), "{err}");
}

#[test]
fn toml_scene_features() {
    let dir = temp_dir("toml-features");
    let text = r#"
environment = [0.1, 0.2, 0.3]

[render]
width = 320
height = 200
frames = 16
bounces = 5
seed = 7
exposure = -1.0

[camera]
position = [0.0, 0.0, 5.0]
look_at = [0.0, 0.0, 0.0]
fov = 60.0

[materials.a]
color = [0.5, 0.5, 0.5]

[materials.b]
kind = "dielectric"
ior = 1.4

[[objects]]
shape = "sphere"
radius = 0.5
segments = 8
rings = 4
material = "a"
position = [1, 0, 0]

[[objects]]
shape = "sphere"
radius = 0.5
segments = 8
rings = 4
material = "a"
position = [-1, 0, 0]
rotation = [90, 0, 0]
scale = 2

[[objects]]
shape = "sphere"
radius = 0.5
segments = 8
rings = 4
material = "b"

[[objects]]
shape = "torus_knot"
material = "a"

[[lights]]
kind = "point"
position = [0.0, 3.0, 0.0]
intensity = [5.0, 5.0, 5.0]

[[lights]]
kind = "directional"
direction = [0.0, -2.0, 0.0]
irradiance = [1.0, 1.0, 1.0]
"#;
    let scene = load(&write(&dir, "features.toml", text));
    assert_eq!(scene.environment, Vec3::new(0.1, 0.2, 0.3));
    let s = &scene.settings;
    assert_eq!((s.width, s.height, s.frames, s.bounces, s.seed, s.exposure), (Some(320), Some(200), Some(16), Some(5), Some(7), Some(-1.0)));
    // Identical spheres share a mesh; a different material makes a different mesh.
    assert_eq!(scene.meshes.len(), 3);
    assert_eq!(scene.instances[0].mesh, scene.instances[1].mesh);
    assert_ne!(scene.instances[0].mesh, scene.instances[2].mesh);
    assert_eq!(scene.meshes[scene.instances[3].mesh as usize].positions.len(), 507);
    let t = scene.instances[1].object_to_world;
    let expected = Mat4::from_translation(Vec3::new(-1.0, 0.0, 0.0)) * Mat4::from_rotation_x(90f32.to_radians()) * Mat4::from_scale(Vec3::splat(2.0));
    assert!(t.abs_diff_eq(expected, 1e-6), "{t}");
    assert_eq!(scene.materials.iter().find(|m| m.name == "b").unwrap().kind, MaterialKind::Dielectric);
    let cam = scene.camera(None).unwrap();
    assert_eq!(cam.position, Vec3::new(0.0, 0.0, 5.0));
    assert!((cam.forward - Vec3::NEG_Z).length() < 1e-6 && (cam.yfov - 60f32.to_radians()).abs() < 1e-6);
    match scene.lights[1] {
        PunctualLight::Directional { direction, .. } => assert_eq!(direction, Vec3::NEG_Y),
        other => panic!("{other:?}"),
    }
    // No emitting surface but punctual lights: emitters, and the file's environment is kept.
    assert!(scene.has_emitters());

    // Without lights or emission and without an `environment` key, the default environment.
    let scene = load(&write(&dir, "dark.toml", "[materials.a]\n[[objects]]\nshape = \"plane\"\nmaterial = \"a\"\n"));
    assert!(!scene.has_emitters());
    assert_eq!(scene.environment, DEFAULT_ENVIRONMENT);
}

#[test]
fn toml_places_gltf_models() {
    let Some(models) = models_dir() else { return };
    let dir = temp_dir("toml-gltf");
    let duck = models.join("Duck/glTF-Binary/Duck.glb");
    let simple = models.join("SimpleMeshes/glTF/SimpleMeshes.gltf");
    let text = format!(
        r#"
[camera]
position = [0.0, 1.0, 10.0]
look_at = [0.0, 0.0, 0.0]

[materials.grey]
color = [0.5, 0.5, 0.5]

[[objects]]
shape = "gltf"
file = "{duck}"
position = [10.0, 0.0, 0.0]

[[objects]]
shape = "gltf"
file = "{duck}"
position = [-10.0, 0.0, 0.0]

[[objects]]
shape = "gltf"
file = "{simple}"
material = "grey"
"#,
        duck = duck.display(),
        simple = simple.display()
    );
    let scene = load(&write(&dir, "models.toml", text));
    let s = scene.stats();
    // The duck's mesh is stored once and placed twice; SimpleMeshes adds one mesh placed twice.
    assert_eq!(s.meshes, 2);
    assert_eq!(s.objects, 4);
    assert_eq!(s.triangles, 2 * 4212 + 2);
    assert_eq!(s.textures, 1);
    // The file's camera first, then the duck's camera (once per placement), moved with it.
    assert_eq!(s.cameras, 3);
    let duck_only = load(&duck);
    let c = duck_only.cameras[0];
    assert!((scene.cameras[1].position - (c.position + Vec3::new(10.0, 0.0, 0.0))).length() < 1e-3);
    assert!((scene.cameras[1].forward - c.forward).length() < 1e-5);
    // The override material replaces the model's own (it has none: no glTF default material added).
    let simple = scene.instances.iter().find(|i| scene.meshes[i.mesh as usize].triangles.len() == 1).unwrap();
    let m = scene.meshes[simple.mesh as usize].triangle_materials[0];
    assert_eq!(scene.materials[m as usize].name, "grey");
    assert_eq!(scene.materials.len(), 2, "grey + the duck's material");
    let duck_inst = scene.instances.iter().find(|i| scene.meshes[i.mesh as usize].triangles.len() == 4212).unwrap();
    let dm = &scene.materials[scene.meshes[duck_inst.mesh as usize].triangle_materials[0] as usize];
    assert_eq!(dm.base_color_texture, Some(0));
}

// ---------------------------------------------------------------------------------------------
// Scene helpers

fn one_box_scene(mesh: Mesh, transform: Mat4) -> Scene {
    Scene {
        meshes: vec![mesh],
        instances: vec![Instance { mesh: 0, object_to_world: transform }],
        materials: vec![Material::default()],
        ..Scene::default()
    }
}

#[test]
fn validate_rejects_bad_data() {
    let good = one_box_scene(shapes::cuboid(Vec3::ONE, 0), Mat4::IDENTITY);
    good.validate().unwrap();

    let mut s = good.clone();
    s.meshes[0].positions[3].y = f32::NAN;
    match s.validate() {
        Err(Error::Invalid(msg)) => assert!(msg.contains("box") && msg.contains("position 3"), "{msg}"),
        other => panic!("NaN position accepted: {other:?}"),
    }

    let mut s = good.clone();
    s.meshes[0].triangles[5][1] = 8;
    assert!(matches!(s.validate(), Err(Error::Invalid(m)) if m.contains("triangle 5")));

    let mut s = good.clone();
    s.instances.push(Instance { mesh: 1, object_to_world: Mat4::IDENTITY });
    assert!(matches!(s.validate(), Err(Error::Invalid(m)) if m.contains("instance 1")));

    let mut s = good.clone();
    s.instances[0].object_to_world.x_axis.x = f32::INFINITY;
    assert!(matches!(s.validate(), Err(Error::Invalid(_))));

    let mut s = good.clone();
    s.instances[0].object_to_world = Mat4::from_scale(Vec3::new(1.0, 0.0, 1.0));
    assert!(matches!(s.validate(), Err(Error::Invalid(_))));

    let mut s = good.clone();
    s.materials[0].emission = Vec3::new(1.0, f32::NAN, 0.0);
    assert!(matches!(s.validate(), Err(Error::Invalid(m)) if m.contains("material 0")));

    let mut s = good.clone();
    s.materials[0].base_color_texture = Some(0);
    assert!(matches!(s.validate(), Err(Error::Invalid(m)) if m.contains("texture")));

    let mut s = good.clone();
    s.meshes[0].triangle_materials[0] = 3;
    assert!(matches!(s.validate(), Err(Error::Invalid(m)) if m.contains("material 3")));

    let mut s = good.clone();
    s.meshes[0].normals = vec![Vec3::Y; 3];
    assert!(matches!(s.validate(), Err(Error::Invalid(m)) if m.contains("normals")));

    let mut s = good;
    s.meshes.push(Mesh::default());
    s.validate().expect("empty meshes are allowed");
}

#[test]
fn default_camera_frames_the_bounds() {
    let transform = Mat4::from_translation(Vec3::new(3.0, -2.0, 7.0)) * Mat4::from_rotation_y(0.6) * Mat4::from_scale(Vec3::new(4.0, 1.0, 0.5));
    let mut scene = one_box_scene(shapes::cuboid(Vec3::new(1.0, 2.0, 3.0), 0), transform);
    scene.instances.push(Instance { mesh: 0, object_to_world: Mat4::from_translation(Vec3::new(-5.0, 4.0, -1.0)) });
    let bounds = scene.world_bounds();
    let cam = scene.camera(None).unwrap();
    assert_eq!(cam.forward, Vec3::NEG_Z);
    assert_eq!(cam.up, Vec3::Y);
    assert!((cam.yfov - 45f32.to_radians()).abs() < 1e-6);
    assert!(cam.position.z > bounds.max.z);
    for i in 0..8 {
        let corner = Vec3::new(
            if i & 1 == 0 { bounds.min.x } else { bounds.max.x },
            if i & 2 == 0 { bounds.min.y } else { bounds.max.y },
            if i & 4 == 0 { bounds.min.z } else { bounds.max.z },
        );
        assert!(in_frustum(&cam, 1.0, corner), "corner {corner} outside the default view");
    }
    assert!(matches!(scene.camera(Some(0)), Err(Error::Invalid(_))));
    // An empty scene still gets a camera.
    Scene::default().camera(None).unwrap();
}

#[test]
fn stats_count_instances_and_unique_geometry() {
    let mut scene = one_box_scene(shapes::cuboid(Vec3::ONE, 0), Mat4::IDENTITY);
    scene.instances.push(Instance { mesh: 0, object_to_world: Mat4::from_translation(Vec3::X * 3.0) });
    scene.materials.push(Material { emission: Vec3::ONE, ..Material::default() });
    scene.meshes.push(shapes::plane(1.0, 1.0, 1));
    scene.instances.push(Instance { mesh: 1, object_to_world: Mat4::IDENTITY });
    let s = scene.stats();
    assert_eq!((s.vertices, s.triangles, s.unique_triangles, s.objects, s.meshes), (20, 26, 14, 3, 2));
    assert_eq!((s.materials, s.emissive_triangles), (2, 2));
    assert!(scene.has_emitters());
    let text = s.to_string();
    assert!(text.contains("triangles") && text.contains("26") && text.lines().count() >= 5, "{text}");
    // An emissive material that no placed triangle uses lights nothing.
    scene.instances.pop();
    assert!(!scene.has_emitters());
}

// ---------------------------------------------------------------------------------------------
// Procedural shapes

#[test]
fn plane_faces_up() {
    let m = shapes::plane(2.0, 3.0, 4);
    assert_eq!((m.positions.len(), m.triangles.len(), m.uvs.len()), (4, 2, 4));
    assert!(m.normals.is_empty());
    assert_eq!(m.triangle_materials, vec![4, 4]);
    for &t in &m.triangles {
        assert!(geometric_normal(&m, t).normalize().dot(Vec3::Y) > 0.999);
    }
    let b = m.bounds();
    assert_eq!((b.min, b.max), (Vec3::new(-1.0, 0.0, -1.5), Vec3::new(1.0, 0.0, 1.5)));
}

#[test]
fn cuboids_face_out_and_in() {
    let h = Vec3::new(1.0, 2.0, 3.0);
    let out = shapes::cuboid(h, 0);
    let inward = shapes::cuboid_inward(h, 0);
    for (mesh, sign) in [(&out, 1.0), (&inward, -1.0)] {
        assert_eq!((mesh.positions.len(), mesh.triangles.len()), (8, 12));
        assert!(mesh.normals.is_empty());
        for (i, &t) in mesh.triangles.iter().enumerate() {
            let n = geometric_normal(mesh, t).normalize();
            assert!(sign * n.dot(centroid(mesh, t)) > 0.0, "{} triangle {i}", mesh.name);
            assert!(sign * n.dot(shapes::BOX_FACES[i / 2]) > 0.999, "{} triangle {i} not on face {}", mesh.name, i / 2);
        }
        assert_closed_and_consistent(mesh);
    }
}

#[test]
fn uv_sphere_counts_and_orientation() {
    let m = shapes::uv_sphere(2.0, 64, 32, 1);
    assert_eq!(m.positions.len(), 64 * 31 + 2);
    assert_eq!(m.positions.len(), 1986);
    assert_eq!(m.triangles.len(), 64 * 2 + 64 * 30 * 2);
    assert_eq!(m.triangles.len(), 3968);
    assert_eq!((m.normals.len(), m.uvs.len()), (1986, 1986));
    for (p, n) in m.positions.iter().zip(&m.normals) {
        assert!(n.dot(*p) > 0.0 && (p.length() - 2.0).abs() < 1e-5 && (n.length() - 1.0).abs() < 1e-5);
    }
    for &t in &m.triangles {
        assert!(geometric_normal(&m, t).dot(centroid(&m, t)) > 0.0, "triangle {t:?} faces inward");
    }
    assert_closed_and_consistent(&m);
}

#[test]
fn torus_knot_is_a_smooth_closed_tube_of_507_vertices() {
    let m = shapes::torus_knot(&TorusKnot::default(), 0);
    assert_eq!(m.positions.len(), 507);
    assert_eq!(m.triangles.len(), 1014);
    assert_eq!(m.normals.len(), 507);
    for &t in &m.triangles {
        let smooth: Vec3 = t.iter().map(|&i| m.normals[i as usize]).sum();
        assert!(geometric_normal(&m, t).dot(smooth) > 0.0, "triangle {t:?} faces into the tube");
    }
    assert_closed_and_consistent(&m);
    // The tube does not run into itself: centres of rings that are not neighbours along the knot
    // stay more than a tube diameter apart.
    let k = TorusKnot::default();
    let rings = k.knot_segments as usize;
    let per_ring = k.tube_segments as usize;
    let centres: Vec<Vec3> =
        (0..rings).map(|i| m.positions[i * per_ring..(i + 1) * per_ring].iter().sum::<Vec3>() / per_ring as f32).collect();
    for i in 0..rings {
        for j in i + 1..rings {
            let apart = (j - i).min(rings - (j - i));
            if apart >= 4 {
                let d = centres[i].distance(centres[j]);
                assert!(d > 2.0 * k.tube_radius, "rings {i} and {j} are {d} apart");
            }
        }
    }
    let b = m.bounds();
    assert!(b.max.x <= k.radius + k.tube_radius + 1e-4, "{b:?}");
}

#[test]
fn toml_material_textures_are_decoded_to_rgba8() {
    let dir = temp_dir("toml-texture");
    let mut img = image::RgbImage::new(2, 1);
    img.put_pixel(0, 0, image::Rgb([255, 0, 0]));
    img.put_pixel(1, 0, image::Rgb([10, 20, 30]));
    img.save(dir.join("tex.png")).unwrap();
    let text = "[materials.t]\ntexture = \"tex.png\"\n[materials.u]\ntexture = \"tex.png\"\n[[objects]]\nshape = \"plane\"\nmaterial = \"t\"\n";
    let scene = load(&write(&dir, "textured.toml", text));
    // Two materials, one decoded texture; values kept as stored (sRGB-encoded), alpha opaque.
    assert_eq!(scene.textures.len(), 1);
    let t = &scene.textures[0];
    assert_eq!((t.width, t.height), (2, 1));
    assert_eq!(t.texels, vec![[255, 0, 0, 255], [10, 20, 30, 255]]);
    assert!(scene.materials.iter().all(|m| m.base_color_texture == Some(0)));

    let msg = toml_error("missing-texture", "[materials.t]\ntexture = \"nope.png\"\n");
    assert!(msg.contains("nope.png") && msg.contains("material 't'"), "{msg}");
}
