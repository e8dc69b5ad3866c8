//! Ray assignment (the seed's reordering): every strategy traces exactly the paths `tiles`
//! traces (each pixel owns its random stream), so images and ray counts must be bit-identical;
//! and the sorted keys and permutation the GPU leaves behind must be a valid sort.

mod common;

use strahl::bih::BihParams;
use strahl::render::sort::SortScope;
use strahl::render::{Accel, Assign, NodeMemory, RenderSettings, Renderer, SceneData};
use strahl::scene::Scene;

fn seed_scene(name: &str) -> Scene {
    Scene::load(format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR")).as_ref()).unwrap()
}

#[test]
fn every_strategy_renders_the_image_tiles_renders() {
    let ctx = common::context();
    for name in ["cube", "spheres3"] {
        let scene = seed_scene(name);
        let camera = scene.camera(None).unwrap();
        let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
        // 3 frames: frames 1 and 2 run in the order frame 0's (and 1's) keys sorted them to.
        let s = RenderSettings { width: 20, height: 14, frames: 3, bounces: 5, seed: 9, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
        let (reference, ref_stats) = r.render(&s, |_| {}).unwrap();
        let bits = |i: &strahl::render::Image| i.pixels.iter().flat_map(|p| p.to_array().map(f32::to_bits)).collect::<Vec<_>>();
        for assign in Assign::ALL {
            for scope in [SortScope::Global, SortScope::Local] {
                r.set_assignment(assign, scope);
                let (img, stats) = r.render(&s, |_| {}).unwrap();
                assert_eq!(bits(&img), bits(&reference), "{name}: {assign:?} {scope:?} changed the image");
                assert_eq!(stats.rays, ref_stats.rays, "{name}: {assign:?} {scope:?} changed the rays cast");
                if assign != Assign::Tiles {
                    let (keys, permutation) = r.assignment_state().unwrap();
                    let n = (s.width * s.height) as usize;
                    let mut sorted = permutation[..n].to_vec();
                    sorted.sort_unstable();
                    assert_eq!(sorted, (0..n as u32).collect::<Vec<_>>(), "{name}: {assign:?}: not a permutation of the pixels");
                    let mask = if assign.key_bits() >= 32 { u32::MAX } else { (1u32 << assign.key_bits()) - 1 };
                    match scope {
                        SortScope::Global => assert!(keys[..n].windows(2).all(|w| (w[0] & mask) <= (w[1] & mask)), "{name}: {assign:?}: keys not sorted"),
                        SortScope::Local => {}
                    }
                    if assign == Assign::Bounce {
                        // In a closed room without Russian roulette every path runs to the bounce
                        // limit: s.bounces + 1 surface interactions, so the key can't reorder anything.
                        assert!(keys[..n].iter().all(|&k| k == s.bounces + 1), "{name}: bounce keys count surface interactions");
                    }
                    if assign == Assign::Compact {
                        assert!(keys[..n].iter().all(|&k| k <= 1), "{name}: one-bit keys");
                    }
                }
            }
        }
        r.set_assignment(Assign::Tiles, SortScope::Global);
        drop(r);
    }
    common::assert_validation_clean(&ctx);
}
