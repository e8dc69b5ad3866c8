//! GPU renders on lavapipe against known answers.

mod common;

use strahl::bih::BihParams;
use strahl::render::{Accel, NodeMemory, RenderSettings, Renderer, SceneData};

fn settings(scene: &strahl::scene::Scene, bounces: u32, frames: u32) -> RenderSettings {
    RenderSettings { width: 32, height: 24, frames, bounces, seed: 7, accel: Accel::Bih, nodes: NodeMemory::Storage, camera: scene.cameras[0], tile: (8, 8) }
}

#[test]
fn closed_box_furnace_sums_the_geometric_series() {
    let ctx = common::context();
    let scene = common::furnace_box(0.5);
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    let mut renderer = Renderer::new(&ctx, data).unwrap();
    for bounces in [0u32, 1, 2, 5] {
        let (image, stats) = renderer.render(&settings(&scene, bounces, 8), |_| {}).unwrap();
        let expected: f32 = (0..=bounces).map(|k| 0.5f32.powi(k as i32)).sum();
        let mean = image.mean();
        eprintln!("bounces {bounces}: mean {mean} expected {expected}");
        assert_eq!(stats.non_finite_samples, 0);
        for c in mean.to_array() {
            assert!((c - expected).abs() < 0.01 * expected, "bounces {bounces}: mean {c}, expected {expected}");
        }
    }
    drop(renderer);
    common::assert_validation_clean(&ctx);
}
