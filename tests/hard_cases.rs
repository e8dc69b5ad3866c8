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
