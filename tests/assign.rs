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
                        SortScope::Local | SortScope::Ballot => {}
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

/// The ballot scope (no sort: each block binned by subgroup ballots) changes only the order of
/// work, so every reassigning strategy renders the bit-identical image and rays of `tiles`, and
/// the permutation it leaves is binned: within each block, keys in non-decreasing bin order.
#[test]
fn ballot_binning_renders_the_image_tiles_renders() {
    use strahl::render::sort::{RadixSort, BALLOT_BINS, BALLOT_BIN_BITS};
    let ctx = common::context();
    for name in ["cube", "spheres3"] {
        let scene = seed_scene(name);
        let camera = scene.camera(None).unwrap();
        let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
        // More than one sort block of pixels (1024 on lavapipe), with a partial last block.
        let s = RenderSettings { width: 45, height: 31, frames: 3, bounces: 5, seed: 4, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
        let (reference, ref_stats) = r.render(&s, |_| {}).unwrap();
        let bits = |i: &strahl::render::Image| i.pixels.iter().flat_map(|p| p.to_array().map(f32::to_bits)).collect::<Vec<_>>();
        let block = RadixSort::new(&ctx, 0).unwrap().block_size() as usize;
        let n = (s.width * s.height) as usize;
        for assign in Assign::ALL.into_iter().filter(|&a| a != Assign::Tiles) {
            r.set_assignment(assign, SortScope::Ballot);
            let (img, stats) = r.render(&s, |_| {}).unwrap();
            assert_eq!(bits(&img), bits(&reference), "{name}: {assign:?} Ballot changed the image");
            assert_eq!(stats.rays, ref_stats.rays, "{name}: {assign:?} Ballot changed the rays cast");
            let (keys, permutation) = r.assignment_state().unwrap();
            let mut sorted = permutation[..n].to_vec();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..n as u32).collect::<Vec<_>>(), "{name}: {assign:?}: not a permutation of the pixels");
            let mask = if assign.key_bits() >= 32 { u32::MAX } else { (1u32 << assign.key_bits()) - 1 };
            for (b, chunk) in keys[..n].chunks(block).enumerate() {
                // The highest bit where a block's keys differ does not depend on their order.
                let differ = chunk.iter().fold(0u32, |acc, &k| acc | ((k & mask) ^ (chunk[0] & mask)));
                let shift = if differ == 0 { 0 } else { (32 - differ.leading_zeros()).saturating_sub(BALLOT_BIN_BITS) };
                let bin = |k: u32| ((k & mask) >> shift) & (BALLOT_BINS - 1);
                assert!(chunk.windows(2).all(|w| bin(w[0]) <= bin(w[1])), "{name}: {assign:?}: block {b} is not binned");
            }
        }
        r.set_assignment(Assign::Tiles, SortScope::Global);
        drop(r);
    }
    common::assert_validation_clean(&ctx);
}

/// The renderer's subgroup size: the device's default unless set, required where the device has
/// subgroup size control, and every size the device offers renders the same image; sizes it
/// does not offer are refused with a clear error and leave the setting as it was.
#[test]
fn subgroup_size_setting() {
    use strahl::error::Error;
    let ctx = common::context();
    {
        let scene = seed_scene("cube");
        let camera = scene.camera(None).unwrap();
        let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
        assert_eq!(r.subgroup_size(), ctx.info.subgroup_size);
        assert_eq!(r.subgroup_size_required(), ctx.subgroup_size_control_enabled());
        let s = RenderSettings { width: 24, height: 16, frames: 2, bounces: 3, seed: 1, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
        let bits = |i: &strahl::render::Image| i.pixels.iter().flat_map(|p| p.to_array().map(f32::to_bits)).collect::<Vec<_>>();
        let (reference, _) = r.render(&s, |_| {}).unwrap();
        match ctx.info.subgroup_size_control.filter(|c| c.compute()) {
            Some(c) => {
                let mut size = c.min_size;
                while size <= c.max_size {
                    r.set_subgroup_size(Some(size)).unwrap();
                    assert_eq!((r.subgroup_size(), r.subgroup_size_required()), (size, true));
                    for (assign, scope) in [(Assign::Tiles, SortScope::Global), (Assign::Morton, SortScope::Global), (Assign::Morton, SortScope::Ballot)] {
                        r.set_assignment(assign, scope);
                        let (img, _) = r.render(&s, |_| {}).unwrap();
                        assert_eq!(bits(&img), bits(&reference), "subgroup size {size}, {assign:?} {scope:?} changed the image");
                    }
                    size *= 2;
                }
                r.set_subgroup_size(None).unwrap();
                for bad in [c.max_size * 2, c.min_size / 2, 3] {
                    let e = r.set_subgroup_size(Some(bad));
                    assert!(matches!(e, Err(Error::Invalid(_))), "size {bad}: {e:?}");
                    assert_eq!(r.subgroup_size(), ctx.info.subgroup_size, "a refused size changed the setting");
                }
            }
            None => {
                let e = r.set_subgroup_size(Some(ctx.info.subgroup_size));
                assert!(matches!(e, Err(Error::NoDevice(_))), "{e:?}");
                assert!(!r.subgroup_size_required());
            }
        }
        r.set_assignment(Assign::Tiles, SortScope::Global);
        drop(r);
    }
    common::assert_validation_clean(&ctx);
}
