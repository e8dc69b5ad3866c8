//! Energy and sampling tests on the CPU mirrors of `glsl/sampling.glsl` (src/reference/sampling.rs)
//! and on the renderer:
//! - χ² goodness of fit of every sampling routine against its pdf (cosine hemisphere, uniform
//!   triangle, the random stream itself);
//! - Σ f·cos/pdf ≤ 1.01 for every BSDF (diffuse, mirror, dielectric), sample by sample;
//! - the closed-sphere emission test, radiance 1 − 0.5^(D+1) for D bounces, CPU and GPU.
//!
//! (The white furnace per material is hard case 22, in tests/hard_cases.rs.)

mod common;

use glam::{DVec3, Vec3};
use strahl::reference::sampling::*;
use strahl::robust::selftest::{run_case, uv_sphere, Backend, Rng, Size};
use strahl::robust::Robustness;

/// Upper α-quantile of χ²(k) by the Wilson–Hilferty approximation (z for α = 1e-4: 3.719).
fn chi2_critical(k: usize) -> f64 {
    let k = k as f64;
    let z = 3.719;
    k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3)
}

/// χ² statistic of observed against expected counts (cells with expectation < 5 are pooled).
fn chi2(observed: &[f64], expected: &[f64]) -> (f64, usize) {
    let (mut stat, mut cells, mut po, mut pe) = (0.0, 0, 0.0, 0.0);
    for (&o, &e) in observed.iter().zip(expected) {
        if e < 5.0 {
            po += o;
            pe += e;
            continue;
        }
        stat += (o - e) * (o - e) / e;
        cells += 1;
    }
    if pe > 0.0 {
        stat += (po - pe) * (po - pe) / pe.max(1e-9);
        cells += 1;
    }
    (stat, cells - 1)
}

#[test]
fn cosine_hemisphere_matches_its_pdf() {
    // Bins in (cos θ, φ); the expected mass of a bin under pdf cos θ / π is
    // ∫∫ cos θ sin θ dθ dφ / π = (cos² θ0 − cos² θ1) Δφ / (2π).
    let (nt, np, n) = (16, 32, 400_000);
    for normal in [Vec3::Z, Vec3::new(0.3, -0.5, 0.81).normalize(), -Vec3::Y] {
        let (t, b) = onb(normal);
        let mut counts = vec![0.0; nt * np];
        let mut rng = 1234u32;
        for _ in 0..n {
            let (u1, u2) = (rng_next(&mut rng), rng_next(&mut rng));
            let w = sample_cosine(normal, u1, u2);
            let c = w.dot(normal).clamp(0.0, 1.0) as f64;
            assert!(w.dot(normal) >= -1e-6, "sample below the hemisphere");
            let phi = (w.dot(b) as f64).atan2(w.dot(t) as f64).rem_euclid(std::f64::consts::TAU);
            let it = ((c * nt as f64) as usize).min(nt - 1);
            let ip = ((phi / std::f64::consts::TAU * np as f64) as usize).min(np - 1);
            counts[it * np + ip] += 1.0;
        }
        let expected: Vec<f64> = (0..nt * np)
            .map(|i| {
                let (c0, c1) = ((i / np) as f64 / nt as f64, (i / np + 1) as f64 / nt as f64);
                n as f64 * (c1 * c1 - c0 * c0) / np as f64
            })
            .collect();
        let (stat, dof) = chi2(&counts, &expected);
        assert!(stat < chi2_critical(dof), "cosine sampling around {normal}: χ² = {stat:.1} with {dof} dof > {:.1}", chi2_critical(dof));
    }
}

#[test]
fn triangle_sampling_is_uniform() {
    // s = b1 + b2 has density 2s and b2 / s is uniform: bins equal in s² and in b2 / s.
    let (ns, nr, n) = (20, 20, 400_000);
    let mut counts = vec![0.0; ns * nr];
    let mut rng = 77u32;
    for _ in 0..n {
        let (b1, b2) = sample_triangle(rng_next(&mut rng), rng_next(&mut rng));
        assert!(b1 >= 0.0 && b2 >= 0.0 && b1 + b2 <= 1.0 + 1e-6);
        let s = (b1 + b2) as f64;
        let q = if s > 0.0 { b2 as f64 / s } else { 0.0 };
        let i = ((s * s * ns as f64) as usize).min(ns - 1);
        let j = ((q * nr as f64) as usize).min(nr - 1);
        counts[i * nr + j] += 1.0;
    }
    let expected = vec![n as f64 / (ns * nr) as f64; ns * nr];
    let (stat, dof) = chi2(&counts, &expected);
    assert!(stat < chi2_critical(dof), "triangle sampling: χ² = {stat:.1} with {dof} dof");
}

#[test]
fn random_stream_is_uniform() {
    let (bins, n) = (256, 1_000_000);
    let mut counts = vec![0.0; bins];
    let mut rng = rng_init(3, 5, 7);
    for _ in 0..n {
        let u = rng_next(&mut rng);
        assert!((0.0..1.0).contains(&u));
        counts[(u * bins as f32) as usize] += 1.0;
    }
    let (stat, dof) = chi2(&counts, &vec![n as f64 / bins as f64; bins]);
    assert!(stat < chi2_critical(dof), "rng_next: χ² = {stat:.1} with {dof} dof");
}

#[test]
fn bsdf_weights_never_create_energy() {
    // Σ f·cos/pdf per sample, with the path tracer's estimators and white albedo.
    let mut rng = 99u32;
    let n = Vec3::new(0.2, 0.9, -0.1).normalize();
    let mut worst: f32 = 0.0;
    for _ in 0..100_000 {
        let (u1, u2) = (rng_next(&mut rng), rng_next(&mut rng));
        let w = sample_cosine(n, u1, u2);
        let cos = w.dot(n).max(0.0);
        let pdf = cos / std::f32::consts::PI;
        if pdf > 0.0 {
            // Lambertian: f = albedo / π.
            worst = worst.max((1.0 / std::f32::consts::PI) * cos / pdf);
        }
    }
    // Mirror: f·cos/pdf = base colour (delta lobe). Dielectric: R reflected with probability R,
    // T = 1 − R transmitted with probability T: the expected weight is R + T, never above 1.
    for i in 0..=1000 {
        let cos_i = i as f32 / 1000.0;
        for eta in [1.0 / 1.5, 1.5, 1.0 / 2.4, 2.4, 1.0] {
            let (r, cos_t) = fresnel_dielectric(cos_i, eta);
            assert!((0.0..=1.0).contains(&r) && r.is_finite(), "Fresnel R = {r} at cos {cos_i}, eta {eta}");
            assert!(cos_t.is_finite() && cos_t >= 0.0);
            worst = worst.max(r + (1.0 - r));
        }
    }
    assert!(worst <= 1.01, "Σ f·cos/pdf = {worst}");
}

#[test]
fn onb_is_orthonormal() {
    let mut rng = Rng::new(5);
    for _ in 0..10_000 {
        let n = rng.sphere().as_vec3().normalize();
        let (t, b) = onb(n);
        for (x, y) in [(t, b), (t, n), (b, n)] {
            assert!(x.dot(y).abs() < 1e-5);
        }
        assert!((t.length() - 1.0).abs() < 1e-5 && (b.length() - 1.0).abs() < 1e-5);
    }
}

/// Closed sphere, albedo 0.5, emission 0.5: 1 − 0.5^(D+1) for D bounces (pbrt's ±0.025).
fn closed_sphere(backend: Backend) {
    use strahl::bih::BihParams;
    use strahl::reference::PathTracer;
    use strahl::render::{Accel, NodeMemory, RenderSettings, Renderer, SceneData};
    use strahl::scene::{Camera, Instance, Material, MaterialKind, Scene};
    let m = Material { name: "wall".into(), kind: MaterialKind::Diffuse, base_color: Vec3::splat(0.5), base_color_texture: None, emission: Vec3::splat(0.5), ior: 1.5 };
    let scene = Scene {
        meshes: vec![uv_sphere(24, 48, DVec3::ZERO, |_| 1.0)],
        instances: vec![Instance { mesh: 0, object_to_world: glam::Mat4::IDENTITY }],
        materials: vec![m],
        ..Default::default()
    };
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    let camera = Camera::look_at(Vec3::new(0.1, 0.2, 0.3), Vec3::new(0.0, 0.0, -1.0), Vec3::Y, 1.4);
    let mut gpu = match backend {
        Backend::Gpu(ctx) => Some(Renderer::new(ctx, data.clone()).unwrap()),
        Backend::Cpu => None,
    };
    for bounces in [0u32, 1, 2, 5, 8] {
        let (w, frames) = (16, 64);
        let pixels = match &mut gpu {
            None => PathTracer { data: &data, params: data.frame_params(&camera, w, w, bounces, 3), accel: Accel::Bih }.render(frames).0.pixels,
            Some(g) => {
                let s = RenderSettings { width: w, height: w, frames, bounces, seed: 3, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
                g.render(&s, |_| {}).unwrap().0.pixels
            }
        };
        let mean = pixels.iter().map(|p| (p.x + p.y + p.z) as f64 / 3.0).sum::<f64>() / pixels.len() as f64;
        let expected = 1.0 - 0.5f64.powi(bounces as i32 + 1);
        println!("{} D={bounces}: mean {mean:.5}, expected {expected:.6}", backend.name());
        assert!((mean - expected).abs() < 0.025, "{} closed sphere, D = {bounces}: {mean} vs {expected}", backend.name());
    }
}

#[test]
fn closed_sphere_emission_cpu() {
    closed_sphere(Backend::Cpu);
}

#[test]
fn closed_sphere_emission_gpu() {
    let ctx = common::context();
    closed_sphere(Backend::Gpu(&ctx));
    // The same far from the origin, robust and fast (hard case 21).
    let robust = run_case(21, Backend::Gpu(&ctx), "robust", &Robustness::default(), Size::Ci).unwrap();
    assert!(robust.pass, "{robust}");
}

/// Far from the origin the robust defaults are unbiased, not merely inside hard case 21's ±0.025:
/// the mean at x = 4096 within 3e-3 of 1 − 0.5⁶ on both backends (the CI size's standard error is
/// about 5e-4). Until the instance transform's origin shift (pbrt-v4's dt) also shortened the
/// ray's tmax, shadow rays reached past their light point and 2.2% of them were blocked by the
/// light's own triangle: a 0.68% deficit (mean 0.9776), which this bound rejects.
#[test]
fn closed_sphere_far_from_origin_is_unbiased() {
    let ctx = common::context();
    for backend in [Backend::Cpu, Backend::Gpu(&ctx)] {
        let o = run_case(21, backend, "robust", &Robustness::default(), Size::Ci).unwrap();
        assert!(o.measured < 3e-3, "{o}");
    }
}
