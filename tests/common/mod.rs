//! Shared helpers of the integration tests: a validation-enabled context on lavapipe (or any
//! device), and small scenes built in code.
#![allow(dead_code)]

use glam::{Mat4, Vec3};
use strahl::gpu::{Context, ContextOptions};
use strahl::scene::{Camera, Instance, Material, MaterialKind, Mesh, Scene};

/// A context with the validation layer on when it is installed, held by one test at a time.
///
/// Why one at a time: on CI (lavapipe from Mesa 22.3 with the Khronos validation layer, two
/// cores) a test binary whose tests each drove their own device from parallel test threads once
/// died of glibc heap corruption (`malloc_consolidate(): unaligned fastbin chunk detected`)
/// that 14 runs here (fresh caches, MALLOC_CHECK_=3, GPU-assisted validation) and a
/// valgrind memcheck run of its GPU tests (no invalid write) did not reproduce. The CLI drives one device from one thread; the tests now do the same. CPU-only tests still
/// run in parallel, and lavapipe spreads each dispatch over both cores anyway. (A later
/// one-in-sixty crash, inside the layer's `vkCmdEndDebugUtilsLabelEXT`, was the layer's own
/// race on freed command buffers' labels; see `Context::submit_and_wait`.)
pub fn context() -> GpuTest {
    let guard = gpu_lock();
    let ctx = Context::new(&ContextOptions { device_index: None, validation: true }).expect("a Vulkan device (lavapipe: apt-get install mesa-vulkan-drivers)");
    GpuTest { ctx, _guard: guard }
}

/// A [`Context`] plus this test's turn on the device; derefs to the context.
pub struct GpuTest {
    // Declared first, so it is torn down while the lock is still held.
    ctx: Context,
    _guard: GpuGuard,
}

impl std::ops::Deref for GpuTest {
    type Target = Context;
    fn deref(&self) -> &Context {
        &self.ctx
    }
}

impl std::ops::DerefMut for GpuTest {
    fn deref_mut(&mut self) -> &mut Context {
        &mut self.ctx
    }
}

static GPU: std::sync::Mutex<()> = std::sync::Mutex::new(());

thread_local! {
    /// How many `GpuGuard`s this thread holds: a test that makes a second context (or a host
    /// device of its own) under `gpu_lock` must not wait for itself.
    static HELD: std::cell::Cell<u32> = const { std::cell::Cell::new(0) };
}

/// This thread's turn on the GPU, for tests that create Vulkan devices without `context()`.
pub struct GpuGuard(Option<std::sync::MutexGuard<'static, ()>>);

pub fn gpu_lock() -> GpuGuard {
    let guard = (HELD.get() == 0).then(|| GPU.lock().unwrap_or_else(|poisoned| poisoned.into_inner()));
    HELD.set(HELD.get() + 1);
    GpuGuard(guard)
}

impl Drop for GpuGuard {
    fn drop(&mut self) {
        HELD.set(HELD.get() - 1);
        drop(self.0.take());
    }
}

/// Asserts the validation layer reported no error (when it is enabled).
pub fn assert_validation_clean(ctx: &Context) {
    if let Some((errors, _)) = ctx.validation_messages() {
        assert_eq!(errors, 0, "the validation layer reported {errors} error(s)");
    }
}

/// An axis-aligned box from -h to h with 8 shared corners, triangles facing inward.
pub fn box_mesh(h: Vec3, material: u32, inward: bool) -> Mesh {
    let p = |x: f32, y: f32, z: f32| Vec3::new(x * h.x, y * h.y, z * h.z);
    let positions = vec![
        p(-1., -1., -1.), p(1., -1., -1.), p(1., 1., -1.), p(-1., 1., -1.),
        p(-1., -1., 1.), p(1., -1., 1.), p(1., 1., 1.), p(-1., 1., 1.),
    ];
    // Outward counter-clockwise quads.
    let quads = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [3, 7, 6, 2], [0, 4, 7, 3], [1, 2, 6, 5]];
    let mut triangles = Vec::new();
    for q in quads {
        let (a, b) = ([q[0], q[1], q[2]], [q[0], q[2], q[3]]);
        if inward {
            triangles.push([a[0], a[2], a[1]]);
            triangles.push([b[0], b[2], b[1]]);
        } else {
            triangles.push(a);
            triangles.push(b);
        }
    }
    let n = triangles.len();
    Mesh { name: "box".into(), positions, normals: vec![], uvs: vec![], triangles, triangle_materials: vec![material; n] }
}

/// The brief's closed box: every wall emits 1 and reflects with albedo `albedo`, so the
/// radiance everywhere is 1 + a + ... + a^B after B bounces.
pub fn furnace_box(albedo: f32) -> Scene {
    let material = Material { name: "wall".into(), kind: MaterialKind::Diffuse, base_color: Vec3::splat(albedo), base_color_texture: None, emission: Vec3::ONE, ior: 1.5 };
    Scene {
        meshes: vec![box_mesh(Vec3::splat(1.0), 0, true)],
        instances: vec![Instance { mesh: 0, object_to_world: Mat4::IDENTITY }],
        materials: vec![material],
        cameras: vec![Camera::look_at(Vec3::new(0.1, 0.2, 0.5), Vec3::new(0.0, 0.0, -1.0), Vec3::Y, 1.2)],
        ..Default::default()
    }
}

/// Means of the 4×3 blocks of an image (for the block-wise Welch z-tests of tests/reference.rs
/// and tests/effects.rs).
pub fn block_means(img: &strahl::render::Image) -> Vec<glam::Vec3> {
    let (bx, by) = (img.width / 4, img.height / 3);
    let mut out = vec![glam::Vec3::ZERO; 12];
    for y in 0..img.height {
        for x in 0..img.width {
            out[((y / by) * 4 + x / bx) as usize] += img.at(x, y) / (bx * by) as f32;
        }
    }
    out
}

/// Per-block mean and unbiased variance over independent renders.
pub fn mean_and_var(samples: &[Vec<glam::Vec3>]) -> (Vec<glam::Vec3>, Vec<glam::Vec3>) {
    let n = samples.len() as f32;
    let blocks = samples[0].len();
    let mean: Vec<glam::Vec3> = (0..blocks).map(|b| samples.iter().map(|s| s[b]).sum::<glam::Vec3>() / n).collect();
    let var = (0..blocks).map(|b| samples.iter().map(|s| (s[b] - mean[b]).powf(2.0)).sum::<glam::Vec3>() / (n - 1.0)).collect();
    (mean, var)
}

/// Runs the `strahl` binary; an empty STRAHL_CACHE_DIR keeps pipeline caches off disk (no
/// writes to ~/.cache).
pub fn strahl(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_strahl")).args(args).env("STRAHL_CACHE_DIR", "").output().expect("run strahl")
}

/// Runs `strahl bench --trace` with `args` into a temporary folder (`tag`), which must succeed,
/// and returns its trace.json and trace.md (the folder is removed).
pub fn bench_trace(tag: &str, args: &[&str]) -> (serde_json::Value, String) {
    let dir = temp_dir(tag);
    let mut all = vec!["bench", "--trace"];
    all.extend_from_slice(args);
    all.extend(["--out", dir.to_str().unwrap()]);
    let out = strahl(&all);
    assert!(out.status.success(), "strahl {all:?}: {}", String::from_utf8_lossy(&out.stderr));
    let json = serde_json::from_slice(&std::fs::read(dir.join("trace.json")).unwrap()).unwrap();
    let md = std::fs::read_to_string(dir.join("trace.md")).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    (json, md)
}

/// The path of seed scene `name` (scenes/NAME.toml).
pub fn scene_file(name: &str) -> String {
    format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR"))
}

/// An empty (not yet created) temporary folder for this test binary, process and `tag`.
pub fn temp_dir(tag: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("strahl-{}-{tag}-{}", env!("CARGO_CRATE_NAME"), std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// The furnace box with, behind its back wall (z = -1.5, outside the box), a stack of `n`
/// identical triangles: one BIH leaf, since no plane can split copies. Rays inside the box never
/// reach it (every one hits a wall first, and the BIH culls what lies behind a hit); a camera
/// behind the box sees it first, and each of its rays then tests all `n` copies — past
/// lavapipe's loop limiter (65535 iterations per invocation) for n above that, whatever the
/// hierarchy. Box and stack are one mesh, so front-to-back order, not instance order, decides.
pub fn box_with_stack_behind(n: u32) -> (Scene, Camera, Camera) {
    let mut scene = furnace_box(0.5);
    let mesh = &mut scene.meshes[0];
    let base = mesh.positions.len() as u32;
    mesh.positions.extend([Vec3::new(-0.9, -0.9, -1.5), Vec3::new(0.9, -0.9, -1.5), Vec3::new(0.0, 0.9, -1.5)]);
    mesh.triangles.extend((0..n).map(|_| [base, base + 1, base + 2]));
    mesh.triangle_materials.extend((0..n).map(|_| 0));
    let inside = Camera::look_at(Vec3::new(0.1, 0.2, 0.5), Vec3::new(0.0, 0.0, -1.0), Vec3::Y, 1.2);
    let behind = Camera::look_at(Vec3::new(0.0, 0.0, -3.0), Vec3::new(0.0, 0.0, -1.5), Vec3::Y, 0.8);
    (scene, inside, behind)
}
