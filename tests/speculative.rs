//! The speculative while-while (`Traversal::Speculative`, glsl/bih_traverse_speculative.glsl)
//! against the while-while (glsl/bih_traverse.glsl), which visits src/bih/traverse.rs's nodes:
//! every ray gets the same hit, with at least the same work (a postponed leaf shortens the ray
//! later, so the speculative walk culls no node the while-while visits), and renders are the
//! same bit for bit. The work must also grow somewhere: were the vote never to hold a leaf back,
//! the speculative kernel would be the while-while under another name.

mod common;

use strahl::bench::{generated, trace};
use strahl::bih::{BihParams, Traversal};
use strahl::layout::{limits, GpuHit};
use strahl::render::{Accel, NodeMemory, RenderSettings, Renderer, SceneData, TraceSchedule};
use strahl::scene::Scene;

/// Rays whose hit (t, triangle, instance) differs between the two traversals, rays whose
/// speculative work is below the while-while's, and the two work totals.
fn compare(while_while: &[GpuHit], speculative: &[GpuHit]) -> (usize, usize, u64, u64) {
    assert_eq!(while_while.len(), speculative.len());
    let hit = |h: &GpuHit| (h.t.to_bits(), h.triangle, h.instance);
    let differ = while_while.iter().zip(speculative).filter(|(w, s)| hit(w) != hit(s)).count();
    let less = while_while.iter().zip(speculative).filter(|(w, s)| s.work < w.work).count();
    let total = |hits: &[GpuHit]| hits.iter().map(|h| h.work as u64).sum::<u64>();
    (differ, less, total(while_while), total(speculative))
}

#[test]
fn speculative_traversal_gives_every_ray_the_while_whiles_hit_for_at_least_its_work() {
    let ctx = common::context();
    let scene_dir = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes"));
    let room = generated::room_with_cloud(scene_dir, 3000, 1).unwrap();
    let monkey = Scene::load(common::scene_file("monkey").as_ref()).unwrap();
    let spheres = Scene::load(common::scene_file("spheres2").as_ref()).unwrap();
    // Object leaves of one instance: the object level's own walk postpones leaves too.
    let one_per_leaf = BihParams { object_leaf_size: 1, ..BihParams::default() };
    let mut grew = Vec::new();
    for (name, scene, params) in [("room+3000", &room, BihParams::default()), ("monkey", &monkey, one_per_leaf), ("spheres2", &spheres, BihParams::default())] {
        let data = SceneData::build(scene, &params).unwrap();
        let fits_uniform = data.nodes.len() <= limits::UNIFORM_NODES as usize;
        let mut r = Renderer::new(&ctx, data.clone()).unwrap();
        r.set_trace_schedule(TraceSchedule::Grid);
        let camera = scene.camera(None).unwrap();
        let camera_rays = trace::camera_rays(&data, &camera, 40, 25);
        let camera_hits = r.trace(&camera_rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
        let hits = camera_hits.iter().filter(|h| h.instance != limits::NONE).count();
        assert!(hits > camera_rays.len() / 2, "{name}: {hits} of {} camera rays hit", camera_rays.len());
        let diffuse = trace::secondary_rays(&data, &camera_rays, &camera_hits, f32::INFINITY);
        let ao = trace::secondary_rays(&data, &camera_rays, &camera_hits, 0.1 * data.bounds.extent().length());
        let memories: &[NodeMemory] = if fits_uniform { &[NodeMemory::Storage, NodeMemory::Uniform] } else { &[NodeMemory::Storage] };
        for &nodes in memories {
            for (batch, rays, any) in [("camera", &camera_rays, false), ("diffuse", &diffuse, false), ("ao", &ao, true)] {
                r.set_traversal(Traversal::WhileWhile).unwrap();
                let plain = r.trace(rays, Accel::Bih, nodes, any).unwrap();
                r.set_traversal(Traversal::Speculative).unwrap();
                let speculative = r.trace(rays, Accel::Bih, nodes, any).unwrap();
                let (differ, less, plain_work, speculative_work) = compare(&plain, &speculative);
                assert_eq!(differ, 0, "{name} {batch} ({nodes:?} nodes): {differ} of {} rays hit differently", rays.len());
                assert_eq!(less, 0, "{name} {batch} ({nodes:?} nodes): {less} rays did less work than the while-while's");
                if speculative_work > plain_work {
                    grew.push(format!("{name} {batch} {nodes:?}: {plain_work} -> {speculative_work}"));
                }
            }
        }
        r.set_traversal(Traversal::WhileWhile).unwrap();
    }
    // Lavapipe's subgroups of 8 hold leaves back on every scene here (work +0.5-2.6% on the
    // quick trace batches); on most batches the totals must show it.
    assert!(grew.len() >= 6, "the speculative walk did more work on only {} batches: {grew:?}", grew.len());
    common::assert_validation_clean(&ctx);
}

#[test]
fn speculative_traversal_renders_the_while_whiles_image_bit_for_bit() {
    let ctx = common::context();
    for name in ["spheres3", "monkey"] {
        let scene = Scene::load(common::scene_file(name).as_ref()).unwrap();
        let camera = scene.camera(None).unwrap();
        let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
        let s = RenderSettings { width: 24, height: 16, frames: 2, bounces: 5, seed: 3, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
        let bits = |i: &strahl::render::Image| i.pixels.iter().flat_map(|p| p.to_array().map(f32::to_bits)).collect::<Vec<_>>();
        let (plain, plain_stats) = r.render(&s, |_| {}).unwrap();
        r.set_traversal(Traversal::Speculative).unwrap();
        assert_eq!(r.traversal(), Traversal::Speculative);
        let (speculative, stats) = r.render(&s, |_| {}).unwrap();
        assert!(plain.pixels.iter().any(|p| p.max_element() > 0.0), "{name}: a black image proves nothing");
        assert_eq!(bits(&speculative), bits(&plain), "{name}: the speculative traversal changed the image");
        assert_eq!(stats.rays, plain_stats.rays, "{name}: the speculative traversal changed the rays cast");
    }
    // A scene's parameters choose the traversal the renderer starts with.
    let scene = Scene::load(common::scene_file("cube").as_ref()).unwrap();
    let params = BihParams { traversal: Traversal::Speculative, ..BihParams::default() };
    let r = Renderer::new(&ctx, SceneData::build(&scene, &params).unwrap()).unwrap();
    assert_eq!(r.traversal(), Traversal::Speculative);
    drop(r);
    common::assert_validation_clean(&ctx);
}
