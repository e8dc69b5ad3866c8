//! The driver's ray tracing pipeline as strahl's same-GPU peer (`src/rtpipeline.rs`,
//! `strahl bench --trace --backend rtpipeline|both`).
//!
//! On lavapipe (no VK_KHR_acceleration_structure, no VK_KHR_ray_tracing_pipeline) these check
//! the skip path, the CPU-side arithmetic (shader binding table layout, instance records, the
//! instance/primitive → global triangle mapping, the cross-check) and print that the GPU
//! cross-check is skipped; on a device with the extensions (the NVIDIA machine) the cross-check
//! runs for real and must agree on at least 99.9% of the rays of every batch.

mod common;

use std::path::Path;

use glam::{Mat4, Quat, Vec3};
use strahl::bench::trace::{camera_rays, secondary_rays};
use strahl::geometry::Ray;
use strahl::gpu::context::{ContextFeatures, RayTracing};
use strahl::gpu::{Context, ContextExtensions, ContextOptions};
use strahl::layout::{limits, GpuHit, GpuRay, TrianglePositions};
use strahl::render::{Accel, NodeMemory, Renderer, SceneData};
use strahl::reference::{exact_closest_hit, exact_triangle, trace_scene, ExactHit};
use strahl::rtpipeline::{self, CrossCheck, RtPipeline, SbtLayout};
use strahl::scene::{Camera, Instance, Material, MaterialKind, Scene};

fn rt_context(validation: bool) -> Context {
    let options = ContextOptions { device_index: None, validation };
    Context::with_features(&options, &ContextExtensions::default(), &ContextFeatures { ray_tracing: true }).expect("a Vulkan device")
}

/// Whether the default device has the driver's ray tracing (asked of a context of our own).
fn device_has_ray_tracing() -> bool {
    let _gpu = common::gpu_lock();
    *rt_context(false).ray_tracing() == RayTracing::Enabled
}

// ---------------------------------------------------------------------------------------------
// The command line.

#[test]
fn rtpipeline_backend_without_the_extensions_is_one_error_line_and_no_output() {
    let has = device_has_ray_tracing();
    let _gpu = common::gpu_lock();
    let dir = common::temp_dir("error");
    let out = common::strahl(&["bench", "--trace", "--backend", "rtpipeline", "--quick", "--scenes", &common::scene_file("cube"), "--out", dir.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    if has {
        assert!(out.status.success(), "the device has ray tracing, so the peer runs: {stderr}");
        let json: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("trace.json")).unwrap()).unwrap();
        assert!(json["rows"].as_array().unwrap().iter().all(|r| r["backend"] == "rtpipeline"));
        assert_eq!(json["builds"].as_array().unwrap().len(), 1);
        return;
    }
    assert!(!out.status.success(), "expected failure on a device without ray tracing; stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "panic: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "exactly one error line expected, got: {stderr}");
    assert!(lines[0].starts_with("strahl: error:"), "{stderr}");
    assert!(lines[0].contains("lacks") && lines[0].contains("VK_KHR_ray_tracing_pipeline"), "the line names the missing extension: {stderr}");
    assert!(out.stdout.is_empty(), "nothing on stdout: {}", String::from_utf8_lossy(&out.stdout));
    let left: Vec<_> = std::fs::read_dir(&dir).map(|d| d.map(|e| e.unwrap().file_name()).collect()).unwrap_or_default();
    assert!(left.is_empty(), "no output (not even a partial file) expected, found {left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn both_backends_write_the_bih_rows_and_say_the_peer_was_skipped() {
    let has = device_has_ray_tracing();
    let _gpu = common::gpu_lock();
    let dir = common::temp_dir("both");
    // strahl's side on an SAH tree: the report names the tree it traced.
    let out = common::strahl(&["bench", "--trace", "--backend", "both", "--quick", "--bih-split", "sah", "--scenes", &common::scene_file("cube"), "--out", dir.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("trace.json")).unwrap()).unwrap();
    let md = std::fs::read_to_string(dir.join("trace.md")).unwrap();
    assert_eq!((json["bih"]["split"].as_str(), json["bih"]["max_depth"].as_u64()), (Some("sah"), Some(32)));
    assert!(md.contains("max depth 32, leaf size 2, object leaf size 16, sah split"), "{md}");
    let rows = json["rows"].as_array().unwrap();
    let strahl_rows: Vec<_> = rows.iter().filter(|r| r["backend"] == "strahl").collect();
    assert_eq!(strahl_rows.len(), 3, "camera, diffuse and ao from strahl's BIH: {rows:?}");
    assert!(strahl_rows.iter().all(|r| r["accel"] == "bih" && r["mrays_per_second"].as_f64().unwrap() > 0.0));
    assert_eq!(json["backend"], "both");
    assert!(md.contains("| backend |"), "{md}");
    if has {
        assert!(json["peer_skipped"].is_null());
        assert_eq!(json["peer"].as_array().unwrap().len(), 3);
        assert!(md.contains("strahl against the driver"), "{md}");
        return;
    }
    let why = json["peer_skipped"].as_str().expect("a skipped note in trace.json");
    assert!(why.contains("lacks") && why.contains("VK_KHR_ray_tracing_pipeline"), "{why}");
    assert!(json["peer"].as_array().unwrap().is_empty());
    assert!(rows.iter().all(|r| r["backend"] == "strahl"));
    assert!(md.contains("was skipped") && md.contains("VK_KHR_ray_tracing_pipeline"), "{md}");
    let skipped: Vec<&str> = stderr.lines().filter(|l| l.contains("skipped")).collect();
    assert_eq!(skipped.len(), 1, "one skipped line on stderr: {stderr}");
    assert!(!stderr.contains("strahl: error"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--generated N` adds the generated room (`room+N`: the `base` room and N random triangles)
/// to the trace batches, after the scene files, with both backends asked for.
#[test]
fn trace_measures_the_generated_room_after_the_files() {
    let has = device_has_ray_tracing();
    let _gpu = common::gpu_lock();
    let dir = common::temp_dir("generated");
    let (width, height, extra) = (16u64, 12u64, 2000u64);
    let scene_dir = format!("{}/scenes", env!("CARGO_MANIFEST_DIR"));
    let args = ["bench", "--trace", "--backend", "both", "--quick", "--width", "16", "--height", "12", "--repeats", "1", "--scene-dir", &scene_dir];
    let cube = common::scene_file("cube");
    let out = common::strahl(&[&args[..], &["--scenes", &cube, "--generated", "2000", "--out", dir.to_str().unwrap()]].concat());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("trace.json")).unwrap()).unwrap();
    let md = std::fs::read_to_string(dir.join("trace.md")).unwrap();
    let rows = json["rows"].as_array().unwrap();
    let strahl_rows: Vec<_> = rows.iter().filter(|r| r["backend"] == "strahl").collect();
    let scenes: Vec<&str> = strahl_rows.iter().map(|r| r["scene"].as_str().unwrap()).collect();
    assert_eq!(scenes, ["cube", "cube", "cube", "room+2000", "room+2000", "room+2000"], "the file, then the generated room: {rows:?}");
    let room = Scene::load(Path::new(&common::scene_file("base"))).unwrap().stats().triangles;
    let generated: Vec<_> = strahl_rows.iter().filter(|r| r["scene"] == "room+2000").collect();
    let camera = generated.iter().find(|r| r["batch"] == "camera").expect("a camera batch");
    for r in &generated {
        assert_eq!(r["triangles"].as_u64(), Some(room + extra), "the room's triangles + 2000: {r}");
        let (rays, hits) = (r["rays"].as_u64().unwrap(), r["hits"].as_u64().unwrap());
        // Camera rays: one per pixel; the secondary batches: one per camera hit.
        let expected = if r["batch"] == "camera" { width * height } else { camera["hits"].as_u64().unwrap() };
        assert_eq!(rays, expected, "{r}");
        assert!(hits > 0 && hits <= rays, "{r}");
        assert!(r["mrays_per_second"].as_f64().unwrap() > 0.0, "{r}");
    }
    // Inside the closed room every camera ray hits something.
    assert_eq!(camera["hits"].as_u64(), Some(width * height), "{camera}");
    // strahl's rows carry its exact work per ray (the driver's none): at least the root's visit
    // and one triangle test for a ray that hits, and more among the room's 2000 extra triangles
    // than in the cube's box of 98.
    let work = |scene: &str, batch: &str| strahl_rows.iter().find(|r| r["scene"] == scene && r["batch"] == batch).unwrap()["work_per_ray"].as_f64().unwrap();
    assert!(work("cube", "camera") >= 2.0 && work("room+2000", "camera") > work("cube", "camera"), "work/ray: cube {}, room {}", work("cube", "camera"), work("room+2000", "camera"));
    assert!(rows.iter().filter(|r| r["backend"] == "rtpipeline").all(|r| r["work_per_ray"].is_null() && r["nodes_per_ray"].is_null()));
    // Their node visits, from the kernel's counters: at least the root's, and fewer than the
    // work, whose rest (triangle tests) is at least one per hit.
    for r in &strahl_rows {
        let (work, nodes) = (r["work_per_ray"].as_f64().unwrap(), r["nodes_per_ray"].as_f64().unwrap());
        let hit_fraction = r["hits"].as_f64().unwrap() / r["rays"].as_f64().unwrap();
        assert!(nodes >= 1.0 && work - nodes >= hit_fraction - 1e-9, "work {work}, nodes {nodes}, hits per ray {hit_fraction}: {r}");
    }
    assert!(md.contains("| work/ray | nodes/ray |"), "{md}");
    assert!(md.contains(&format!("| room+2000 | {} | strahl |", room + extra)), "{md}");
    if has {
        let builds: Vec<&str> = json["builds"].as_array().unwrap().iter().map(|b| b["scene"].as_str().unwrap()).collect();
        assert_eq!(builds, ["cube", "room+2000"]);
        assert_eq!(json["peer"].as_array().unwrap().iter().filter(|p| p["scene"] == "room+2000").count(), 3);
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn backend_without_trace_is_refused() {
    let dir = common::temp_dir("no-trace");
    let out = common::strahl(&["bench", "--backend", "both", "--quick", "--out", dir.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{stderr}");
    assert!(lines[0].starts_with("strahl: error:") && lines[0].contains("--trace"), "{stderr}");
    assert!(!dir.exists());
}

// ---------------------------------------------------------------------------------------------
// The context: ray tracing only when asked for, and then enabled or named as missing.

#[test]
fn ray_tracing_is_off_unless_asked_and_names_what_is_missing() {
    let _gpu = common::gpu_lock();
    {
        let ctx = Context::new(&ContextOptions { device_index: None, validation: true }).unwrap();
        assert_eq!(*ctx.ray_tracing(), RayTracing::NotRequested);
        assert!(rtpipeline::unsupported(&ctx).unwrap().contains("without the driver's ray tracing"));
        common::assert_validation_clean(&ctx);
    }
    let ctx = rt_context(true);
    match ctx.ray_tracing() {
        RayTracing::Enabled => assert!(rtpipeline::unsupported(&ctx).is_none()),
        RayTracing::Missing(missing) => {
            assert!(!missing.is_empty());
            let why = rtpipeline::unsupported(&ctx).unwrap();
            assert!(why.starts_with(&ctx.info.name) && why.contains(" lacks "), "{why}");
            for m in missing {
                assert!(why.contains(m.as_str()), "{why} names {m}");
            }
            let data = SceneData::build(&in_code_scene(), &Default::default()).unwrap();
            match RtPipeline::new(&ctx, &data) {
                Err(strahl::Error::NoDevice(e)) => assert!(e.contains("lacks"), "{e}"),
                Err(e) => panic!("expected NoDevice, got {e}"),
                Ok(_) => panic!("RtPipeline::new succeeded on a device without ray tracing"),
            }
        }
        RayTracing::NotRequested => panic!("ray tracing was asked for"),
    }
    common::assert_validation_clean(&ctx);
}

// ---------------------------------------------------------------------------------------------
// CPU-side arithmetic, testable without the extensions.

#[test]
fn shader_binding_table_layout_follows_the_alignments() {
    // NVIDIA's values: 32-byte handles, 32-byte handle alignment, 64-byte base alignment.
    let l = SbtLayout::new(32, 32, 64);
    assert_eq!((l.stride, l.raygen, l.miss, l.hit, l.size), (32, 0, 64, 128, 160));
    // A handle smaller than its alignment is padded to it; regions still start on the base.
    let l = SbtLayout::new(16, 32, 64);
    assert_eq!((l.stride, l.raygen, l.miss, l.hit, l.size), (32, 0, 64, 128, 160));
    // A record longer than the base alignment pushes the next region to the next multiple.
    let l = SbtLayout::new(80, 16, 64);
    assert_eq!((l.stride, l.raygen, l.miss, l.hit, l.size), (80, 0, 128, 256, 336));
    for (h, a, b) in [(32u32, 32u32, 64u32), (16, 32, 64), (80, 16, 64), (32, 64, 256), (48, 16, 32), (8, 8, 8)] {
        let l = SbtLayout::new(h, a, b);
        assert_eq!(l.stride % a as u64, 0);
        assert!(l.stride >= h as u64);
        for offset in [l.raygen, l.miss, l.hit] {
            assert_eq!(offset % b as u64, 0, "{l:?}");
        }
        assert!(l.miss >= l.raygen + l.stride && l.hit >= l.miss + l.stride, "regions overlap: {l:?}");
        // Regions at an aligned base: raygen's size equals its stride, callables empty.
        let base = 7 * b as u64 * 1024;
        let [raygen, miss, hit, callable] = l.regions(base);
        assert_eq!(raygen.size, raygen.stride);
        for r in [raygen, miss, hit] {
            assert_eq!(r.device_address % b as u64, 0);
            assert_eq!(r.stride % a as u64, 0);
            assert!(r.size >= h as u64);
        }
        assert_eq!((callable.device_address, callable.size, callable.stride), (0, 0, 0));
        assert_eq!((miss.device_address - base, hit.device_address - base), (l.miss, l.hit));
        // The table puts handle g at its region's record.
        let handles: Vec<u8> = (0..3 * h).map(|i| (i / h + 1) as u8).collect();
        let table = l.fill(&handles);
        assert_eq!(table.len() as u64, l.size);
        for (g, offset) in [l.raygen, l.miss, l.hit].into_iter().enumerate() {
            assert!(table[offset as usize..(offset + h as u64) as usize].iter().all(|&v| v == g as u8 + 1), "group {g} of {l:?}");
        }
    }
    assert_eq!(rtpipeline::align_up(0, 64), 0);
    assert_eq!(rtpipeline::align_up(1, 64), 64);
    assert_eq!(rtpipeline::align_up(128, 64), 128);
    assert_eq!(rtpipeline::align_up(130, 1), 130);
}

#[test]
fn launch_size_is_one_row_until_the_limits_then_rows() {
    assert_eq!(rtpipeline::launch_size(2_073_600, u32::MAX as u64, 65535, 1 << 30).unwrap(), (2_073_600, 1));
    assert_eq!(rtpipeline::launch_size(10_000, 4096, 65535, 1 << 30).unwrap(), (4096, 3));
    assert_eq!(rtpipeline::launch_size(1, 4096, 65535, 1 << 30).unwrap(), (1, 1));
    assert!(rtpipeline::launch_size(1 << 31, u32::MAX as u64, 1, 1 << 30).is_err());
}

/// A room (identity) and one small box mesh placed four times: rotated and moved, scaled
/// unevenly, mirrored (negative determinant), and sheared — so the TLAS transforms, the
/// custom-index mapping and two-sided triangles all matter.
fn in_code_scene() -> Scene {
    let material = Material { name: "grey".into(), kind: MaterialKind::Diffuse, base_color: Vec3::splat(0.5), base_color_texture: None, emission: Vec3::ZERO, ior: 1.5 };
    let mut shear = Mat4::IDENTITY;
    shear.y_axis.x = 0.4;
    let instances = vec![
        Instance { mesh: 0, object_to_world: Mat4::IDENTITY },
        Instance { mesh: 1, object_to_world: Mat4::from_rotation_translation(Quat::from_euler(glam::EulerRot::XYZ, 0.3, 0.7, -0.2), Vec3::new(-1.5, -1.0, -1.0)) },
        Instance { mesh: 1, object_to_world: Mat4::from_scale_rotation_translation(Vec3::new(0.5, 1.5, 0.8), Quat::from_rotation_y(0.9), Vec3::new(1.5, 0.0, -1.5)) },
        Instance { mesh: 1, object_to_world: Mat4::from_translation(Vec3::new(0.0, 1.5, -2.0)) * Mat4::from_scale(Vec3::new(-1.0, 0.6, 1.0)) },
        Instance { mesh: 1, object_to_world: Mat4::from_translation(Vec3::new(1.0, -1.8, 0.5)) * shear },
    ];
    Scene {
        meshes: vec![common::box_mesh(Vec3::splat(4.0), 0, true), common::box_mesh(Vec3::new(0.6, 0.4, 0.5), 0, false)],
        instances,
        materials: vec![material],
        cameras: vec![Camera::look_at(Vec3::new(0.3, 0.5, 3.5), Vec3::new(0.0, -0.2, -1.0), Vec3::Y, 1.1)],
        ..Default::default()
    }
}

/// Möller–Trumbore in f64, two-sided: t of a hit in (tmin, tmax).
fn intersect(o: [f64; 3], d: [f64; 3], p: [[f64; 3]; 3], tmin: f64, tmax: f64) -> Option<f64> {
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let cross = |a: [f64; 3], b: [f64; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (e1, e2) = (sub(p[1], p[0]), sub(p[2], p[0]));
    let pv = cross(d, e2);
    let det = dot(e1, pv);
    if det.abs() < 1e-300 {
        return None;
    }
    let s = sub(o, p[0]);
    let u = dot(s, pv) / det;
    let q = cross(s, e1);
    let v = dot(d, q) / det;
    let t = dot(e2, q) / det;
    (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > tmin && t < tmax).then_some(t)
}

fn read_f32(bytes: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(bytes[at..at + 4].try_into().unwrap())
}

fn read_u32(bytes: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap())
}

/// One TLAS instance as decoded: 3×4 transform, custom index, mask, flags, BLAS reference.
type DriverInstance = ([[f64; 4]; 3], u32, u32, u32, u64);

/// The driver's view of the scene, decoded from exactly the bytes the peer hands it (vertex
/// data and `VkAccelerationStructureInstanceKHR` records), traced by brute force in f64:
/// returns (custom index, primitive) of the closest hit, as the closest-hit shader sees them.
struct DriverModel {
    instances: Vec<DriverInstance>,
    /// BLAS reference → (vertex data byte offset, primitive count).
    blas: std::collections::HashMap<u64, (usize, u32)>,
    vertices: Vec<u8>,
}

fn fake_blas_address(mesh: u32) -> u64 {
    (mesh as u64 + 1) << 20
}

impl DriverModel {
    fn new(data: &SceneData) -> DriverModel {
        let records = rtpipeline::instance_records(data, |mesh| Some(fake_blas_address(mesh))).unwrap();
        assert_eq!(records.len(), rtpipeline::INSTANCE_BYTES * data.instances.len());
        let instances = records
            .chunks_exact(rtpipeline::INSTANCE_BYTES)
            .map(|r| {
                let mut m = [[0.0f64; 4]; 3];
                for (k, v) in m.iter_mut().flatten().enumerate() {
                    *v = read_f32(r, 4 * k) as f64;
                }
                let (a, b) = (read_u32(r, 48), read_u32(r, 52));
                (m, a & 0xff_ffff, a >> 24, b >> 24, u64::from_le_bytes(r[56..64].try_into().unwrap()))
            })
            .collect();
        let bytes_per_triangle = std::mem::size_of::<TrianglePositions>();
        let blas = rtpipeline::blas_inputs(data)
            .iter()
            .map(|b| (fake_blas_address(b.mesh), (b.first_triangle as usize * bytes_per_triangle, b.triangle_count)))
            .collect();
        DriverModel { instances, blas, vertices: bytemuck::cast_slice(&data.triangle_positions).to_vec() }
    }

    /// Vertex `k` of `primitive` in a non-indexed BLAS whose vertex data starts at `offset`
    /// (primitive p reads vertices 3p, 3p + 1, 3p + 2, `VERTEX_STRIDE` bytes apart).
    fn vertex(&self, offset: usize, primitive: u32, k: usize) -> [f64; 3] {
        let at = offset + (3 * primitive as usize + k) * rtpipeline::VERTEX_STRIDE as usize;
        [0, 1, 2].map(|c| read_f32(&self.vertices, at + 4 * c) as f64)
    }

    fn closest(&self, ray: &GpuRay) -> Option<(f64, u32, u32)> {
        let o = ray.origin.map(|v| v as f64);
        let d = ray.direction.map(|v| v as f64);
        let mut best: Option<(f64, u32, u32)> = None;
        for (m, custom, _, _, reference) in &self.instances {
            let Some(&(offset, count)) = self.blas.get(reference) else { continue };
            let world = |p: [f64; 3]| [0, 1, 2].map(|r| m[r][0] * p[0] + m[r][1] * p[1] + m[r][2] * p[2] + m[r][3]);
            for prim in 0..count {
                let tri = [0, 1, 2].map(|k| world(self.vertex(offset, prim, k)));
                let tmax = best.map_or(ray.tmax as f64, |b| b.0);
                if let Some(t) = intersect(o, d, tri, ray.tmin as f64, tmax) {
                    best = Some((t, *custom, prim));
                }
            }
        }
        best
    }
}

/// Rays from random points inside the room towards the world-space centroids of random
/// triangles of random instances (so most hit, and near-ties are rare).
fn centroid_rays(data: &SceneData, n: usize, seed: u64) -> Vec<GpuRay> {
    let mut state = seed;
    let mut next = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 33) as f64 / (1u64 << 31) as f64) as f32
    };
    (0..n)
        .map(|_| {
            let i = ((next() * data.instances.len() as f32) as usize).min(data.instances.len() - 1);
            let inst = &data.instances[i];
            let mesh = &data.meshes[inst.mesh as usize];
            let t = mesh.first_triangle + ((next() * mesh.triangle_count as f32) as u32).min(mesh.triangle_count - 1);
            let tp = &data.triangle_positions[t as usize];
            let c = tp.corners().iter().sum::<Vec3>() / 3.0;
            let rows = [inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2];
            let w = Vec3::new(
                rows[0][0] * c.x + rows[0][1] * c.y + rows[0][2] * c.z + rows[0][3],
                rows[1][0] * c.x + rows[1][1] * c.y + rows[1][2] * c.z + rows[1][3],
                rows[2][0] * c.x + rows[2][1] * c.y + rows[2][2] * c.z + rows[2][3],
            );
            let origin = Vec3::new(next() * 7.0 - 3.5, next() * 7.0 - 3.5, next() * 7.0 - 3.5);
            GpuRay { origin: origin.into(), tmin: 0.0, direction: (w - origin).into(), tmax: f32::INFINITY }
        })
        .collect()
}

#[test]
fn instance_records_and_the_triangle_mapping_reproduce_strahls_hits() {
    let data = SceneData::build(&in_code_scene(), &Default::default()).unwrap();
    let firsts = rtpipeline::first_triangles(&data);
    let model = DriverModel::new(&data);
    assert_eq!(rtpipeline::blas_inputs(&data).len(), 2, "one BLAS per mesh");
    // Every record: the instance's object-to-world rows, custom index = strahl's instance
    // index, mask 0xff, culling off and opaque, the BLAS of the instance's mesh.
    for (i, (m, custom, mask, flags, reference)) in model.instances.iter().enumerate() {
        let inst = &data.instances[i];
        let rows = [inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2];
        for r in 0..3 {
            for c in 0..4 {
                assert_eq!(m[r][c], rows[r][c] as f64);
            }
        }
        assert_eq!((*custom, *mask), (i as u32, 0xff));
        assert_eq!(*flags, (ash::vk::GeometryInstanceFlagsKHR::TRIANGLE_FACING_CULL_DISABLE | ash::vk::GeometryInstanceFlagsKHR::FORCE_OPAQUE).as_raw());
        assert_eq!(*reference, fake_blas_address(inst.mesh));
        // The mapping stays inside the instance's mesh.
        let mesh = &data.meshes[inst.mesh as usize];
        assert_eq!(rtpipeline::global_triangle(&firsts, i as u32, 0), mesh.first_triangle);
        assert_eq!(rtpipeline::global_triangle(&firsts, i as u32, mesh.triangle_count - 1), mesh.first_triangle + mesh.triangle_count - 1);
    }
    // The driver's (custom index, primitive) of each closest hit, mapped, is strahl's
    // (instance, triangle), and t agrees.
    let rays = centroid_rays(&data, 3000, 7);
    let mut agree = 0;
    let mut hits = 0;
    for ray in &rays {
        let r = Ray::from(ray);
        let (strahl_hit, _) = strahl::reference::trace::trace_scene(&data, &r, Accel::Bih, false);
        let driver_hit = model.closest(ray);
        match (strahl_hit, driver_hit) {
            (Some(s), Some((t, custom, prim))) => {
                hits += 1;
                let triangle = rtpipeline::global_triangle(&firsts, custom, prim);
                if (s.instance, s.triangle) == (custom, triangle) && ((s.t as f64 - t).abs() <= 1e-4 * t.abs()) {
                    agree += 1;
                }
            }
            (None, None) => agree += 1,
            _ => {}
        }
    }
    assert!(hits > 2900, "rays at centroids hit: {hits}");
    assert!(agree as f64 >= 0.999 * rays.len() as f64, "{agree} of {} rays agree", rays.len());
}

#[test]
fn cross_check_counts_agreement_and_lists_every_kind_of_mismatch() {
    let none = limits::NONE;
    let hit = |t: f32, triangle: u32, instance: u32| GpuHit { t, triangle, instance, work: 0 };
    let strahl = [hit(1.0, 5, 0), hit(2.0, 6, 0), hit(3.0, 7, 1), hit(4.0, none, none), hit(5.0, 9, 1), hit(f32::INFINITY, none, none)];
    let driver = [
        hit(1.0, 5, 0),                         // same
        hit(2.00001, 8, 0),                     // other triangle, same t: agrees (e.g. a shared edge)
        hit(3.1, 8, 1),                         // other triangle and t: mismatch
        hit(4.0, 2, 0),                         // driver hits, strahl misses: mismatch
        hit(5.0, none, none),                   // strahl hits, driver misses: mismatch
        hit(f32::INFINITY, none, none),         // both miss
    ];
    let c = CrossCheck::new(&strahl, &driver, false);
    assert_eq!((c.rays, c.hit_miss_agree, c.both_hit, c.same_triangle, c.hits_agree, c.agree), (6, 4, 3, 1, 2, 3));
    assert_eq!(c.mismatch_count(), 3);
    assert_eq!(c.mismatches.iter().map(|m| m.ray).collect::<Vec<_>>(), vec![2, 3, 4]);
    assert!((c.agreement - 0.5).abs() < 1e-12);
    // Any-hit queries compare hit or miss only (the driver reports no triangle).
    let unknown = rtpipeline::UNKNOWN;
    let any_driver = [hit(-1.0, unknown, unknown), hit(-1.0, unknown, unknown), hit(-1.0, unknown, unknown), hit(-1.0, unknown, unknown), hit(5.0, none, none), hit(1.0, none, none)];
    let c = CrossCheck::new(&strahl, &any_driver, true);
    assert_eq!((c.hit_miss_agree, c.both_hit, c.agree), (4, 3, 4));
    assert_eq!(c.mismatches.iter().map(|m| m.ray).collect::<Vec<_>>(), vec![3, 4]);
    assert_eq!(CrossCheck::new(&[], &[], false).agreement, 1.0);
}

#[test]
fn cross_check_judges_each_mismatch_by_the_exact_answer() {
    let none = limits::NONE;
    let hit = |t: f32, triangle: u32, instance: u32| GpuHit { t, triangle, instance, work: 0 };
    let exact = |t: f64, triangle: u32| Some(ExactHit { t, triangle, instance: 0, min_barycentric: 1e-6 });
    let strahl = [hit(3.0, 7, 0), hit(4.0, none, none), hit(5.0, 9, 0), hit(6.0, 3, 0), hit(7.0, 4, 0)];
    let driver = [hit(3.1, 8, 0), hit(4.0, 2, 0), hit(5.0, none, none), hit(6.5, 5, 0), hit(7.5, 6, 0)];
    let mut c = CrossCheck::new(&strahl, &driver, false);
    assert_eq!(c.mismatch_count(), 5);
    // Ray 0: strahl names the exact triangle; 1: strahl missed a true hit; 2: strahl hit where
    // nothing is; 3: both wrong (a third triangle is nearer); 4: strahl's t is the exact t.
    let answers = [exact(3.0, 7), exact(4.0, 2), None, exact(1.0, 11), exact(7.0, 10)];
    c.judge(false, |ray| answers[ray as usize], |ray, triangle, _| Some(ray as f64 + triangle as f64 * 1e-3));
    let right: Vec<&str> = c.mismatches.iter().map(|m| m.right.expect("judged").name()).collect();
    assert_eq!(right, ["strahl", "driver", "driver", "neither", "strahl"]);
    assert_eq!((c.judged(), c.strahl_right(), c.driver_right()), (5, 2, 2));
    assert_eq!(c.mismatches[1].exact.map(|e| e.triangle), Some(2));
    // Margins are asked for each side's own triangle, and not for a miss.
    assert_eq!((c.mismatches[0].strahl_margin, c.mismatches[0].driver_margin), (Some(0.007), Some(0.008)));
    assert_eq!((c.mismatches[1].strahl_margin, c.mismatches[2].driver_margin), (None, None));
    // Any-hit: only whether something lies within the ray's interval counts.
    let unknown = rtpipeline::UNKNOWN;
    let mut c = CrossCheck::new(&[hit(1.0, 7, 0), hit(f32::INFINITY, none, none)], &[hit(1.0, none, none), hit(-1.0, unknown, unknown)], true);
    c.judge(true, |ray| [exact(1.0, 7), exact(2.0, 3)][ray as usize], |_, _, _| Some(0.5));
    assert_eq!(c.mismatches.iter().map(|m| m.right.expect("judged").name()).collect::<Vec<_>>(), ["strahl", "driver"]);
    assert_eq!(c.mismatches[1].driver_margin, None, "the driver's any-hit answer names no triangle");
}

/// The judge's oracle: the f64 brute force names the triangle the CPU traversal finds (the
/// same hit, at the f32 tests' error), lies inside it, and honours `tmax`.
#[test]
fn exact_answer_agrees_with_the_traversal_and_honours_tmax() {
    let scene = in_code_scene();
    let data = SceneData::build(&scene, &strahl::bih::BihParams::default()).unwrap();
    let origin = Vec3::new(0.3, 0.5, 3.5);
    let n = 600;
    let mut same = 0;
    for i in 0..n {
        // A spherical Fibonacci set of directions from inside the closed room: every ray hits.
        let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
        let phi = i as f32 * 2.399_963;
        let d = Vec3::new((1.0 - z * z).sqrt() * phi.cos(), (1.0 - z * z).sqrt() * phi.sin(), z);
        let ray = Ray::new(origin, d);
        let exact = exact_closest_hit(&data, &ray).expect("inside a closed room every ray hits");
        assert!((0.0..=1.0 / 3.0 + 1e-12).contains(&exact.min_barycentric), "ray {i}: {exact:?}");
        assert_eq!(exact_triangle(&data, &ray, exact.triangle, exact.instance), Some((exact.t, exact.min_barycentric)));
        // The next triangle of the same placed mesh: outside it, or not nearer than the hit.
        let mesh = &data.meshes[data.instances[exact.instance as usize].mesh as usize];
        let other = mesh.first_triangle + (exact.triangle - mesh.first_triangle + 1) % mesh.triangle_count;
        if let Some((t, margin)) = exact_triangle(&data, &ray, other, exact.instance) {
            assert!(margin < 0.0 || t < 0.0 || t >= exact.t * (1.0 - 1e-9), "ray {i}: triangle {other} at {t}, margin {margin}");
        }
        let hit = trace_scene(&data, &ray, Accel::Bih, false).0.expect("the traversal hits too");
        if hit.triangle == exact.triangle {
            same += 1;
            assert!((hit.t as f64 - exact.t).abs() <= 1e-5 * exact.t, "ray {i}: t {} against {}", hit.t, exact.t);
            assert_eq!(hit.instance, exact.instance, "ray {i}");
        }
        let short = Ray { tmax: (exact.t * 0.999) as f32, ..ray };
        assert_eq!(exact_closest_hit(&data, &short), None, "ray {i}: nothing is nearer than the closest hit");
    }
    // Rays through a shared edge may name either triangle; no more than a few do.
    assert!(same >= n - 6, "{same} of {n} rays name the same triangle");
}

#[test]
fn shader_constants_match_the_rust_side() {
    // The shaders see the constants through the header build.rs generates from src/layout.rs.
    let source = strahl::layout::glsl_header();
    let define = |name: &str| -> u32 {
        let line = source.lines().find(|l| l.split_whitespace().nth(1) == Some(name)).unwrap_or_else(|| panic!("#define {name} in layout.glsl"));
        let value = line.split_whitespace().nth(2).unwrap().trim_end_matches('u');
        if let Some(hex) = value.strip_prefix("0x") { u32::from_str_radix(hex, 16).unwrap() } else { value.parse().unwrap() }
    };
    assert_eq!(define("RT_BINDING_TLAS"), rtpipeline::binding::TLAS);
    assert_eq!(define("RT_BINDING_RAYS"), rtpipeline::binding::RAYS);
    assert_eq!(define("RT_BINDING_HITS"), rtpipeline::binding::HITS);
    assert_eq!(define("RT_BINDING_FIRST_TRIANGLES"), rtpipeline::binding::FIRST_TRIANGLES);
    assert_eq!(define("RT_UNKNOWN"), rtpipeline::UNKNOWN);
    assert_ne!(rtpipeline::UNKNOWN, limits::NONE);
    // build.rs compiled and embedded all three stages.
    for (name, code) in [("rgen", strahl::gpu::pipeline::spirv::RT_TRACE_RGEN), ("rmiss", strahl::gpu::pipeline::spirv::RT_TRACE_RMISS), ("rchit", strahl::gpu::pipeline::spirv::RT_TRACE_RCHIT)] {
        assert!(code.len() > 20 && code[..4] == 0x0723_0203u32.to_le_bytes(), "rt_trace.{name} is SPIR-V");
        let version = u32::from_le_bytes(code[4..8].try_into().unwrap());
        assert!(version >= 0x0001_0400, "rt_trace.{name}: SPIR-V {version:#x}, ray tracing needs 1.4 or newer");
    }
}

// ---------------------------------------------------------------------------------------------
// The real cross-check: only where the device has the driver's ray tracing (the NVIDIA machine).

#[test]
fn driver_and_strahl_agree_on_every_batch_where_the_device_has_ray_tracing() {
    let _gpu = common::gpu_lock();
    let ctx = rt_context(true);
    if let Some(why) = rtpipeline::unsupported(&ctx) {
        eprintln!("skipping the driver cross-check: {why}");
        return;
    }
    let mut scenes: Vec<(String, Scene)> = ["cube", "monkey", "spheres1"].iter().map(|n| (n.to_string(), Scene::load(Path::new(&common::scene_file(n))).unwrap())).collect();
    scenes.push(("instanced (in code)".into(), in_code_scene()));
    for (name, scene) in &scenes {
        let data = SceneData::build(scene, &Default::default()).unwrap();
        let camera = scene.camera(None).unwrap();
        let mut renderer = Renderer::new(&ctx, data.clone()).unwrap();
        let mut peer = RtPipeline::new(&ctx, &data).unwrap();
        assert_eq!(peer.blas_count() as usize, rtpipeline::blas_inputs(&data).len());
        assert!(peer.structure_bytes() > 0);
        let cam = camera_rays(&data, &camera, 96, 72);
        let cam_hits = renderer.trace(&cam, Accel::Bih, NodeMemory::Storage, false).unwrap();
        let ao_tmax = 0.1 * data.bounds.extent().length();
        let mut odd = centroid_rays(&data, 64, 3);
        // Rays the driver must not be given: a NaN origin, an infinite direction, a zero
        // direction; and one whose tmax stops short of everything. All misses on both sides.
        let mut nan = odd[0];
        nan.origin[1] = f32::NAN;
        let mut inf = odd[1];
        inf.direction[0] = f32::INFINITY;
        let mut zero = odd[2];
        zero.direction = [0.0; 3];
        let mut short = odd[3];
        short.tmax = 1e-6;
        odd.extend([nan, inf, zero, short]);
        let batches: Vec<(&str, Vec<GpuRay>, bool)> = vec![
            ("camera", cam.clone(), false),
            ("diffuse", secondary_rays(&data, &cam, &cam_hits, f32::INFINITY), false),
            ("ao", secondary_rays(&data, &cam, &cam_hits, ao_tmax), true),
            ("centroids", centroid_rays(&data, 4096, 11), false),
            ("centroids (any)", centroid_rays(&data, 4096, 12), true),
            ("odd", odd, false),
        ];
        for (batch, rays, any) in &batches {
            let strahl_hits = renderer.trace(rays, Accel::Bih, NodeMemory::Storage, *any).unwrap();
            let (driver_hits, times) = peer.trace_timed(rays, *any, 2).unwrap();
            assert_eq!(times.len(), 2);
            assert!(times.iter().all(|t| *t >= 0.0 && t.is_finite()), "{times:?}");
            let check = CrossCheck::new(&strahl_hits, &driver_hits, *any);
            eprintln!("{name} {batch}: {} rays, {} both hit, agreement {:.5}", check.rays, check.both_hit, check.agreement);
            assert!(check.agreement >= 0.999, "{name} {batch}: agreement {} < 0.999; first mismatches {:?}", check.agreement, &check.mismatches[..check.mismatches.len().min(10)]);
            for (h, r) in driver_hits.iter().zip(rays) {
                assert_eq!(h.work, 0);
                if h.instance == limits::NONE {
                    assert_eq!(h.triangle, limits::NONE);
                    assert!(h.t == r.tmax || (h.t.is_nan() && r.tmax.is_nan()), "a miss reports t = tmax");
                } else if *any {
                    assert_eq!((h.triangle, h.instance), (rtpipeline::UNKNOWN, rtpipeline::UNKNOWN));
                } else {
                    assert!((h.instance as usize) < data.instances.len());
                    let mesh = &data.meshes[data.instances[h.instance as usize].mesh as usize];
                    assert!((mesh.first_triangle..mesh.first_triangle + mesh.triangle_count).contains(&h.triangle), "the triangle belongs to the instance's mesh");
                }
            }
            if *batch == "odd" {
                let n = rays.len();
                assert!(driver_hits[n - 4..].iter().all(|h| h.instance == limits::NONE), "invalid and short rays miss: {:?}", &driver_hits[n - 4..]);
            }
        }
        if let Some(ms) = peer.build_seconds() {
            eprintln!("{name}: {} BLAS, build {:.3} ms, {} bytes", peer.blas_count(), ms * 1e3, peer.structure_bytes());
        }
    }
    common::assert_validation_clean(&ctx);
}

/// strahl's side of the cross-check's "odd" rays, on any device: the rays the peer does not
/// hand the driver (NaN origin, infinite or zero direction) and a too-short ray miss in strahl
/// too, so the driver's misses for them are agreement, not a mismatch hidden by the skip.
#[test]
fn strahl_misses_the_rays_the_peer_does_not_trace() {
    let ctx = common::context();
    let data = SceneData::build(&in_code_scene(), &Default::default()).unwrap();
    let mut renderer = Renderer::new(&ctx, data.clone()).unwrap();
    let base = centroid_rays(&data, 4, 5);
    let mut odd = base.clone();
    odd[0].origin[1] = f32::NAN;
    odd[1].direction[0] = f32::INFINITY;
    odd[2].direction = [0.0; 3];
    odd[3].tmax = 1e-6;
    let hits = renderer.trace(&odd, Accel::Bih, NodeMemory::Storage, false).unwrap();
    assert!(hits.iter().all(|h| h.instance == limits::NONE), "{hits:?}");
    let hits = renderer.trace(&base, Accel::Bih, NodeMemory::Storage, false).unwrap();
    assert!(hits.iter().all(|h| h.instance != limits::NONE), "the same rays, made valid, hit: {hits:?}");
    drop(renderer);
    common::assert_validation_clean(&ctx);
}
