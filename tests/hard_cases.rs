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
        let world = |p: Vec3| Vec3::new(rows[0].truncate().dot(p) + rows[0].w, rows[1].truncate().dot(p) + rows[1].w, rows[2].truncate().dot(p) + rows[2].w);
        for t in &data.triangle_positions[m.first_triangle as usize..(m.first_triangle + m.triangle_count) as usize] {
            for p in t.corners() {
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

/// Rays of the H100 peer run (`bench --trace`'s diffuse batch in `base`, docs/results/peer-h100)
/// that start next to a second surface and head into it: the origin sits 9e-7 to 7.7e-6 off the
/// floor (or a block's face) at a seam, and the true crossing is 3e-6 to 1.4e-5 ahead, inside
/// pbrt-v4's error bound on t. (origin, direction) as the batch had them.
const SEAM_RAYS: [([f32; 3], [f32; 3]); 4] = [
    ([-2.499923, 1.1400009, -0.7984538], [0.7664774, -0.27625194, 0.5798252]),
    ([-2.499923, 2.6226044e-6, -1.6885574], [0.4752491, -0.6128888, 0.63127303]),
    ([0.619362, 7.748604e-6, -1.4999237], [-0.43312746, -0.5688651, 0.6991374]),
    ([1.4491104, 7.748604e-6, -1.4999237], [-0.22255386, -0.6801037, 0.698519]),
];

/// The CPU watertight test on the floor a seam ray heads into: the crossing 4.28e-6 ahead lies
/// within the f32 error bound on t, so without f64 pbrt-v4's test rejects it and the ray passes
/// through the floor; with f64 it is found at the f64 distance. A ray leaving the floor (its
/// origin above the plane, heading up) still never hits it, nor does one starting on the plane.
#[test]
fn cpu_watertight_finds_a_crossing_within_the_error_bound_of_t() {
    use glam::Vec3;
    use strahl::geometry::{intersect_triangle_mt, intersect_triangle_watertight, Ray};
    let floor = [Vec3::new(-2.5, 0.0, -2.5), Vec3::new(-2.5, 0.0, 2.5), Vec3::new(2.5, 0.0, 2.5)];
    let (o, d) = (Vec3::from(SEAM_RAYS[1].0), Vec3::from(SEAM_RAYS[1].1));
    let exact = o.y as f64 / -(d.y as f64);
    let ray = Ray::new(o, d);
    let hit = intersect_triangle_watertight(&ray, floor[0], floor[1], floor[2], f32::INFINITY, true).expect("the floor 4.28e-6 ahead");
    assert!(((hit.t as f64 - exact) / exact).abs() < 1e-4, "t {} against {exact}", hit.t);
    assert!(intersect_triangle_watertight(&ray, floor[0], floor[1], floor[2], f32::INFINITY, false).is_none(), "f32 alone can't decide this t: pbrt-v4's bound rejects it");
    assert!(intersect_triangle_mt(&ray, floor[0], floor[1], floor[2], f32::INFINITY).is_some());
    for (origin, what) in [(Vec3::new(o.x, 2.6e-6, o.z), "leaving the floor"), (Vec3::new(o.x, 0.0, o.z), "starting on the floor")] {
        let up = Ray::new(origin, Vec3::new(d.x, -d.y, d.z));
        assert!(intersect_triangle_watertight(&up, floor[0], floor[1], floor[2], f32::INFINITY, true).is_none(), "{what}: hit itself");
    }
    let on = Ray::new(Vec3::new(o.x, 0.0, o.z), d);
    assert!(intersect_triangle_watertight(&on, floor[0], floor[1], floor[2], f32::INFINITY, true).is_none(), "a ray starting on the floor reported it at t > 0");
}

/// The same rays on the GPU in the closed `base` room: with f64 (the default where the device has
/// shaderFloat64) every one hits the surface next to its origin within 2e-5, as the NVIDIA
/// driver's own traversal does; the f64-free module keeps pbrt-v4's conservative rejection, and
/// there they leave the closed room.
#[test]
fn gpu_seam_rays_hit_the_surface_next_to_their_origin() {
    use strahl::bih::BihParams;
    use strahl::layout::{limits, GpuRay};
    use strahl::render::{Accel, NodeMemory, Renderer, SceneData};
    let ctx = common::context();
    let scene = strahl::scene::Scene::load(common::scene_file("base").as_ref()).unwrap();
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    let rays: Vec<GpuRay> = SEAM_RAYS.iter().map(|&(o, d)| GpuRay { origin: o, tmin: 0.0, direction: d, tmax: f32::INFINITY }).collect();
    let mut r = Renderer::new(&ctx, data).unwrap();
    if ctx.info.shader_float64 {
        // The kernel decides such a t after traversal (`resolve_pending` in glsl/scene_trace.glsl):
        // closest-hit and any-hit queries, through the BIH and the linear scan.
        for accel in [Accel::Bih, Accel::Linear] {
            let hits = r.trace(&rays, accel, NodeMemory::Storage, false).unwrap();
            for (i, h) in hits.iter().enumerate() {
                assert!(h.instance != limits::NONE && h.t > 0.0 && h.t < 2e-5, "{accel:?} ray {i}: {h:?}");
            }
            let any = r.trace(&rays, accel, NodeMemory::Storage, true).unwrap();
            assert!(any.iter().all(|h| h.instance != limits::NONE), "{accel:?} any-hit: {any:?}");
        }
    } else {
        eprintln!("{} has no shaderFloat64: only the f64-free module's behaviour is checked", ctx.info.name);
    }
    r.force_float64_free(true);
    let hits = r.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
    // Rays 1–3 cross only the floor there and escape; ray 0 goes on to a block 0.29 away.
    println!("f64-free module: {hits:?}");
    assert!(hits[1..].iter().all(|h| h.instance == limits::NONE), "the f64-free module was expected to reject the crossings within t's bound: {hits:?}");
    assert!(hits[0].instance != limits::NONE && hits[0].t > 0.1, "{:?}", hits[0]);
    common::assert_validation_clean(&ctx);
}

/// `geometry::exact_edge` (Kahan's 2×2 determinant with FMA, what the watertight test decides an
/// edge function that rounds to 0 with) has the sign of the exact `a·d − b·c` — the f64 value, whose
/// products of two floats are exact — on random inputs and on near-cancellations built to round
/// to 0 in plain f32, and answers 0 exactly where the determinant is 0 (or a product is tiny).
#[test]
fn exact_edge_has_the_sign_of_the_exact_determinant() {
    use strahl::geometry::{exact_edge, EXACT_EDGE_MIN};
    let exact = |a: f32, d: f32, b: f32, c: f32| (a as f64) * (d as f64) - (b as f64) * (c as f64);
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut unit = || (next() >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0;
    let (mut zero_in_f32, mut decided) = (0, 0);
    for i in 0..200_000 {
        let scale = [1.0f32, 1e-6, 1e6, 3e-9][i % 4];
        let (a, b, c) = (unit() * scale, unit() * scale, unit() * scale);
        // Near-cancellation: d chosen so that a·d ≈ b·c, then nudged by a few ulp.
        let d = if a != 0.0 { f32::from_bits(((b * c / a).to_bits() as i64 + (i as i64 % 7 - 3)) as u32) } else { unit() };
        let e = exact(a, d, b, c);
        let k = exact_edge(a, d, b, c);
        if (a * d).abs().max((b * c).abs()) < EXACT_EDGE_MIN {
            assert_eq!(k, 0.0, "tiny products answer 0: {a:e} {d:e} {b:e} {c:e}");
            continue;
        }
        assert_eq!(k.partial_cmp(&0.0), e.partial_cmp(&0.0), "sign of {a:e}·{d:e} − {b:e}·{c:e}: exact {e:e}, exact_edge {k:e}");
        assert!((k as f64 - e).abs() <= 2.0 * f32::EPSILON as f64 * e.abs(), "2u relative error: exact {e:e}, exact_edge {k:e}");
        if a * d - b * c == 0.0 {
            zero_in_f32 += 1;
            decided += (k != 0.0) as u32;
        }
    }
    // The plain f32 difference rounds to 0 on many of the near-cancellations; exact_edge decides
    // most of them (the rest are exact zeros).
    println!("{zero_in_f32} plain-f32 zeros, {decided} of them given a sign");
    assert!(zero_in_f32 > 10_000 && decided > zero_in_f32 / 2, "{zero_in_f32} zeros, {decided} decided");
}
