//! The hard-case suite (`../shared/HARD_CASES.md`, cases 1–24) on the CPU reference and on the GPU
//! (lavapipe in CI), at CI sizes. The suite itself lives in `strahl::robust::selftest`, shared with
//! `strahl selftest`.
//!
//! - Every case passes its bound with the robust defaults, on both backends.
//! - The fast variant (Möller–Trumbore, no slab margin, fixed epsilon, no non-finite rejection)
//!   fails the cases listed in `FAST_FAILS`: each failure is asserted, so the robust variant's
//!   benefit is demonstrated rather than assumed.

mod common;

use strahl::robust::selftest::{run_case, Backend, Outcome, Size};
use strahl::robust::Robustness;

/// Cases the fast variant fails, on the CPU reference and on lavapipe alike: 2 and 5
/// (Möller–Trumbore lets rays through shared vertices and edges), 12 (a scene-relative epsilon
/// pushes shadow-ray origins through a small object), 21 (far from the origin the fixed epsilon is
/// below the position error: self-shadowing darkens the closed sphere by 11%).
const FAST_FAILS: &[u32] = &[2, 5, 12, 21];

fn check(backend: Backend, cases: impl IntoIterator<Item = u32>) -> Vec<Outcome> {
    let mut failures = Vec::new();
    let mut all = Vec::new();
    for case in cases {
        let robust = run_case(case, backend, "robust", &Robustness::default(), Size::Ci).expect("case runs");
        println!("{robust}");
        if !robust.pass {
            failures.push(format!("{robust}"));
        }
        let fast = run_case(case, backend, "fast", &Robustness::fast(), Size::Ci).expect("case runs");
        println!("{fast}");
        if FAST_FAILS.contains(&case) && fast.pass {
            failures.push(format!("expected the fast variant to fail: {fast}"));
        }
        all.push(robust);
        all.push(fast);
    }
    assert!(failures.is_empty(), "hard cases failed:\n{}", failures.join("\n"));
    all
}

#[test]
fn cpu_reference_survives_every_hard_case() {
    check(Backend::Cpu, 1..=24);
}

#[test]
fn gpu_survives_every_hard_case() {
    let ctx = common::context();
    check(Backend::Gpu(&ctx), 1..=24);
    common::assert_validation_clean(&ctx);
}

/// Each fast knob alone (everything else robust) and a case it fails, so every robust default's
/// benefit is shown on its own: Möller–Trumbore loses rays at shared vertices (2) and along the
/// shared diagonal (5); without the slab margin the BIH culls rays aimed at vertices on the GPU
/// (2; the CPU's exact division is luckier, so it is asserted on the GPU only); no offset re-hits
/// the surface (10) and falsely occludes (12); the fixed epsilon falsely occludes (12).
fn single_knob_failures(backend: Backend) {
    use strahl::robust::{RayOffset, TriangleTest};
    let d = Robustness::default();
    let gpu = matches!(backend, Backend::Gpu(_));
    let mut checks: Vec<(&str, Robustness, u32)> = vec![
        ("moller-trumbore", Robustness { triangle: TriangleTest::MollerTrumbore, ..d }, 2),
        ("moller-trumbore", Robustness { triangle: TriangleTest::MollerTrumbore, ..d }, 5),
        ("offset-none", Robustness { ray_offset: RayOffset::None, ..d }, 10),
        ("offset-none", Robustness { ray_offset: RayOffset::None, ..d }, 12),
        ("offset-fixed", Robustness { ray_offset: RayOffset::Fixed, ..d }, 12),
    ];
    if gpu {
        checks.push(("no-slab-margin", Robustness { slab_margin: false, ..d }, 2));
    }
    let mut unexpected = Vec::new();
    for (name, r, case) in checks {
        let o = run_case(case, backend, name, &r, Size::Ci).expect("case runs");
        println!("{o}");
        if o.pass {
            unexpected.push(format!("expected {name} alone to fail: {o}"));
        }
    }
    assert!(unexpected.is_empty(), "{}", unexpected.join("\n"));
}

#[test]
fn cpu_each_fast_knob_alone_fails_a_case() {
    single_knob_failures(Backend::Cpu);
}

#[test]
fn gpu_each_fast_knob_alone_fails_a_case() {
    let ctx = common::context();
    single_knob_failures(Backend::Gpu(&ctx));
}

/// The SPIR-V words of an embedded module (little-endian, as build.rs writes them).
fn words(module: &[u8]) -> Vec<u32> {
    assert_eq!(module.len() % 4, 0);
    let w: Vec<u32> = module.chunks_exact(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    assert_eq!(w[0], 0x0723_0203, "SPIR-V magic number");
    w
}

/// Every instruction of a module as (opcode, operands): after the 5-word header, each instruction's
/// first word is its word count (high 16 bits) and opcode (low 16 bits).
fn instructions(module: &[u8]) -> Vec<(u32, Vec<u32>)> {
    let w = words(module);
    let mut out = Vec::new();
    let mut i = 5;
    while i < w.len() {
        let (count, opcode) = ((w[i] >> 16) as usize, w[i] & 0xffff);
        assert!(count >= 1 && i + count <= w.len(), "malformed instruction at word {i}");
        out.push((opcode, w[i + 1..i + count].to_vec()));
        i += count;
    }
    out
}

const OP_CAPABILITY: u32 = 17;
const OP_TYPE_FLOAT: u32 = 22;
const CAPABILITY_FLOAT64: u32 = 10;

fn capabilities(module: &[u8]) -> Vec<u32> {
    instructions(module).into_iter().filter(|(op, _)| *op == OP_CAPABILITY).map(|(_, o)| o[0]).collect()
}

/// Widths of the module's OpTypeFloat declarations (operands: result id, width).
fn float_widths(module: &[u8]) -> Vec<u32> {
    instructions(module).into_iter().filter(|(op, _)| *op == OP_TYPE_FLOAT).map(|(_, o)| o[1]).collect()
}

/// build.rs embeds each kernel with the watertight test's f64 fallback twice: the normal module
/// declares `OpCapability Float64` (so a device without shaderFloat64 must reject it), the
/// `*_NO_FLOAT64` one declares no Float64 and has no 64-bit float type at all; every other
/// capability is the same. Kernels without f64 code are their own f64-free module.
#[test]
fn f64_free_modules_declare_no_float64_capability() {
    use strahl::gpu::pipeline::spirv;
    for (name, normal, free) in [("render", spirv::RENDER, spirv::RENDER_NO_FLOAT64), ("trace", spirv::TRACE, spirv::TRACE_NO_FLOAT64)] {
        let (caps, free_caps) = (capabilities(normal), capabilities(free));
        println!("{name}: capabilities {caps:?}, f64-free {free_caps:?}; float widths {:?} / {:?}", float_widths(normal), float_widths(free));
        assert!(caps.contains(&CAPABILITY_FLOAT64), "{name}: the normal module should declare Float64 (the f64 fallback is in it)");
        assert!(float_widths(normal).contains(&64), "{name}: the normal module has no double type");
        assert!(!free_caps.contains(&CAPABILITY_FLOAT64), "{name}: the f64-free module declares Float64");
        assert!(!float_widths(free).contains(&64), "{name}: the f64-free module declares a 64-bit float type");
        let rest: Vec<u32> = caps.iter().copied().filter(|&c| c != CAPABILITY_FLOAT64).collect();
        assert_eq!(rest, free_caps, "{name}: the modules should differ in Float64 only");
    }
    for (name, module, free) in [("resolve", spirv::RESOLVE, spirv::RESOLVE_NO_FLOAT64), ("layout_probe", spirv::LAYOUT_PROBE, spirv::LAYOUT_PROBE_NO_FLOAT64)] {
        assert!(!capabilities(module).contains(&CAPABILITY_FLOAT64), "{name} declares Float64");
        assert_eq!(module.as_ptr(), free.as_ptr(), "{name}: without f64 code the module is its own f64-free module");
    }
}

/// The cases that exercise the watertight ray/triangle test and its fallback (closed meshes,
/// shared vertices and edges, far geometry, grids, barycentric accuracy, degenerate and needle
/// triangles, the f64 oracle) and the renders that go through the render kernel (21: closed
/// sphere far from the origin; 23: the image against the CPU reference).
const WATERTIGHT_CASES: &[u32] = &[1, 2, 3, 4, 5, 7, 8, 9, 21, 23, 24];

/// A device without shaderFloat64, as strahl sees one: every renderer on the context then builds
/// its pipelines from the f64-free modules (the f32 fallback: a zero edge function counts as on
/// the edge) and the watertight cases still pass their bounds on lavapipe.
#[test]
fn gpu_f64_free_module_survives_the_watertight_cases() {
    use strahl::bih::BihParams;
    use strahl::render::{Renderer, SceneData};
    // Declared first, so the context is torn down while this test still holds the device.
    let _turn = common::gpu_lock();
    let mut ctx = strahl::gpu::Context::new(&strahl::gpu::ContextOptions { device_index: None, validation: true }).expect("a Vulkan device");
    ctx.info.shader_float64 = false;
    let data = SceneData::build(&common::furnace_box(0.5), &BihParams::default()).unwrap();
    let r = Renderer::new(&ctx, data).unwrap();
    assert!(r.float64_free(), "without shaderFloat64 the renderer must pick the f64-free module");
    assert!(!r.robustness().f64_fallback, "the f64-free module has no f64 fallback");
    drop(r);
    let mut failures = Vec::new();
    for &case in WATERTIGHT_CASES {
        let o = run_case(case, Backend::Gpu(&ctx), "f64-free module", &Robustness::default(), Size::Ci).expect("case runs");
        println!("{o}");
        if !o.pass {
            failures.push(format!("{o}"));
        }
    }
    assert!(failures.is_empty(), "hard cases failed with the f64-free module:\n{}", failures.join("\n"));
    common::assert_validation_clean(&ctx);
}

/// `Renderer::force_float64_free` on a device that has shaderFloat64: the f64-free module computes
/// what the normal module computes with the f32 fallback (`f64_fallback: false`), bit for bit, in
/// traces (hard case 2's rays at shared vertices, where edge functions are exactly 0) and renders.
#[test]
fn forced_f64_free_module_equals_the_f32_fallback() {
    use glam::Vec3;
    use strahl::bih::BihParams;
    use strahl::layout::GpuRay;
    use strahl::render::{Accel, NodeMemory, RenderSettings, Renderer, SceneData};
    let ctx = common::context();
    if !ctx.info.shader_float64 {
        eprintln!("skipping: {} has no shaderFloat64, so the f64-free module is the only one", ctx.info.name);
        return;
    }
    let scene = strahl::scene::Scene::load(format!("{}/scenes/spheres1.toml", env!("CARGO_MANIFEST_DIR")).as_ref()).unwrap();
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    let camera = scene.camera(None).unwrap();
    // Rays from the camera through every (world-space) vertex of the scene: edge functions of
    // exactly 0, where the fallback decides.
    let o = camera.position;
    let mut rays = Vec::new();
    for inst in &data.instances {
        let m = &data.meshes[inst.mesh as usize];
        let rows = [inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2].map(glam::Vec4::from);
        let world = |p: [f32; 3]| Vec3::new(rows[0].truncate().dot(p.into()) + rows[0].w, rows[1].truncate().dot(p.into()) + rows[1].w, rows[2].truncate().dot(p.into()) + rows[2].w);
        for t in &data.triangle_positions[m.first_triangle as usize..(m.first_triangle + m.triangle_count) as usize] {
            for p in [t.p0, t.p1, t.p2] {
                rays.push(GpuRay { origin: o.into(), tmin: 0.0, direction: (world(p) - o).into(), tmax: f32::INFINITY });
            }
        }
    }
    let s = RenderSettings { width: 16, height: 12, frames: 2, bounces: 3, seed: 3, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
    let mut results = Vec::new();
    for forced in [false, true] {
        let mut r = Renderer::new(&ctx, data.clone()).unwrap();
        r.set_robustness(Robustness { f64_fallback: false, ..Robustness::default() });
        r.force_float64_free(forced);
        assert_eq!(r.float64_free(), forced);
        let hits = r.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
        let (img, _) = r.render(&s, |_| {}).unwrap();
        let bits: Vec<u32> = img.pixels.iter().flat_map(|p| p.to_array().map(f32::to_bits)).collect();
        results.push((hits, bits));
    }
    let misses = results[1].0.iter().filter(|h| h.instance == strahl::layout::limits::NONE).count();
    println!("{} vertex rays, {misses} misses with the f64-free module", rays.len());
    assert!(results[0].0 == results[1].0, "traces differ between the f32 fallback and the f64-free module");
    assert!(results[0].1 == results[1].1, "renders differ between the f32 fallback and the f64-free module");
    common::assert_validation_clean(&ctx);
}
