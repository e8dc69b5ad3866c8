//! A full render and teardown under the Khronos validation layer: no error, no leaked object.

mod common;

use strahl::bih::{BihParams, Split};
use strahl::layout::limits;
use strahl::render::{Accel, NodeMemory, RenderSettings, Renderer, SceneData};
use strahl::scene::Scene;

#[test]
fn render_and_teardown_are_validation_clean() {
    let installed = ["/usr/share/vulkan/explicit_layer.d/VkLayer_khronos_validation.json", "/etc/vulkan/explicit_layer.d/VkLayer_khronos_validation.json"]
        .iter()
        .any(|p| std::path::Path::new(p).exists());
    let ctx = common::context();
    let counter = ctx.validation_counter();
    if installed {
        assert!(counter.is_some(), "the validation layer is installed but was not enabled");
    }
    let scene = Scene::load(format!("{}/scenes/spheres1.toml", env!("CARGO_MANIFEST_DIR")).as_ref()).unwrap();
    let camera = scene.camera(None).unwrap();
    // spheres1's SAH tree at leaf size 3 without empty-space cuts (3987 nodes) nearly fills the
    // 64 KiB uniform buffer (4095 nodes), so the uniform path runs close to its limit.
    let params = BihParams { split: Split::Sah, leaf_size: 3, empty_cut: 1.0, ..BihParams::default() };
    let data = SceneData::build(&scene, &params).unwrap();
    assert!((3900..=limits::UNIFORM_NODES as usize).contains(&data.nodes.len()), "{} nodes", data.nodes.len());
    let mut renderer = Renderer::new(&ctx, data).unwrap();
    for (accel, nodes) in [(Accel::Bih, NodeMemory::Storage), (Accel::Bih, NodeMemory::Uniform), (Accel::Linear, NodeMemory::Storage)] {
        // Two bounces keep the linear scan under lavapipe's 65535 loop iterations per invocation.
        let s = RenderSettings { width: 16, height: 12, frames: 2, bounces: 2, seed: 1, accel, nodes, camera, tile: (8, 8) };
        renderer.render(&s, |_| {}).unwrap();
    }
    drop(renderer);
    drop(ctx);
    // Teardown messages (leaked objects are reported at vkDestroyDevice) are counted too.
    if let Some(c) = counter {
        let errors = c.errors.load(std::sync::atomic::Ordering::Relaxed);
        assert_eq!(errors, 0, "{errors} validation error(s); run with RUST_LOG=error to see them");
    }
}
