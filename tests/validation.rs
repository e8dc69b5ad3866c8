//! A full render and teardown under the Khronos validation layer: no error, no leaked object.

mod common;

use strahl::bih::{BihParams, Split};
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
    let scene = Scene::load(format!("{}/scenes/spheres2.toml", env!("CARGO_MANIFEST_DIR")).as_ref()).unwrap();
    let camera = scene.camera(None).unwrap();
    // spheres2's global-heuristic tree at leaf size 4 (5324 nodes) nearly fills the 64 KiB uniform
    // buffer (5461 nodes; its SAH tree, 5500, does not fit), so the uniform path runs close to
    // its limit.
    let params = BihParams { split: Split::Global, leaf_size: 4, ..BihParams::default() };
    let data = SceneData::build(&scene, &params).unwrap();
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
