//! GPU traversal against the CPU reference on random rays: every seed scene, every `--accel`
//! mode, both node memories. Stated tolerance: t agrees within 1e-4 relative; the triangle id
//! agrees except where two triangles are hit at the same t (shared edges, where rounding picks
//! either); hit/miss disagrees on at most 0.1% of rays (rays grazing a silhouette edge).

mod common;

use glam::Vec3;
use strahl::bih::BihParams;
use strahl::geometry::Ray;
use strahl::layout::{limits, GpuRay};
use strahl::reference::trace_scene;
use strahl::render::{Accel, NodeMemory, Renderer, SceneData};
use strahl::scene::Scene;

const SEED_SCENES: [&str; 8] = ["base", "cube", "monkey", "spheres1", "spheres2", "spheres3", "spheres4", "spheres5"];

/// xorshift32, enough for test rays.
struct Rng(u32);
impl Rng {
    fn next(&mut self) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 17;
        self.0 ^= self.0 << 5;
        (self.0 >> 8) as f32 / 16777216.0
    }
    fn unit(&mut self) -> Vec3 {
        loop {
            let v = Vec3::new(self.next(), self.next(), self.next()) * 2.0 - 1.0;
            let l = v.length();
            if l > 0.05 && l <= 1.0 {
                return v / l;
            }
        }
    }
}

/// Rays from random points in the scene's box (and from the camera) in random directions.
pub fn random_rays(data: &SceneData, camera: Vec3, n: usize, seed: u32) -> Vec<Ray> {
    let mut rng = Rng(seed | 1);
    let (lo, hi) = (data.bounds.min, data.bounds.max);
    (0..n)
        .map(|i| {
            let origin = if i % 4 == 0 { camera } else { lo + (hi - lo) * Vec3::new(rng.next(), rng.next(), rng.next()) };
            let mut d = rng.unit();
            if i % 16 == 1 {
                d = Vec3::new(d.x, 0.0, 0.0).normalize_or(Vec3::X); // axis-aligned: exact zeros
            }
            Ray { origin, direction: d, tmin: 0.0, tmax: f32::INFINITY }
        })
        .collect()
}

/// The rays as the trace kernel reads them.
fn to_gpu(rays: &[Ray]) -> Vec<GpuRay> {
    rays.iter().map(|r| GpuRay { origin: r.origin.into(), tmin: r.tmin, direction: r.direction.into(), tmax: r.tmax }).collect()
}

fn compare(name: &str, renderer: &mut Renderer, rays: &[Ray], accel: Accel, nodes: NodeMemory) {
    let gpu_rays = to_gpu(rays);
    let hits = renderer.trace(&gpu_rays, accel, nodes, false).unwrap();
    let data = renderer.data();
    let (mut id_mismatch, mut hit_miss, mut hits_seen) = (0, 0, 0);
    for (ray, gpu) in rays.iter().zip(&hits) {
        let (cpu, _) = trace_scene(data, ray, accel, false);
        match cpu {
            None => {
                if gpu.instance != limits::NONE {
                    hit_miss += 1;
                }
            }
            Some(c) => {
                hits_seen += 1;
                if gpu.instance == limits::NONE {
                    hit_miss += 1;
                    continue;
                }
                assert!((gpu.t - c.t).abs() <= 1e-4 * c.t.max(1e-3), "{name} {accel:?}: t {} (GPU) vs {} (CPU) for {ray:?}", gpu.t, c.t);
                if gpu.triangle != c.triangle || gpu.instance != c.instance {
                    id_mismatch += 1;
                }
            }
        }
    }
    eprintln!("{name} {accel:?} {nodes:?}: {} rays, {hits_seen} hits, {id_mismatch} same-t id differences, {hit_miss} hit/miss differences", rays.len());
    assert!(hits_seen > rays.len() / 2, "{name}: most rays should hit a closed room");
    assert!(hit_miss as f64 <= 1e-3 * rays.len() as f64, "{name} {accel:?}: {hit_miss} hit/miss disagreements");
    assert!(id_mismatch as f64 <= 1e-3 * rays.len() as f64, "{name} {accel:?}: {id_mismatch} triangle id disagreements");
}

#[test]
fn gpu_hits_equal_cpu_hits_in_every_seed_scene_and_accel_mode() {
    let ctx = common::context();
    for name in SEED_SCENES {
        let path = format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        let scene = Scene::load(path.as_ref()).unwrap();
        let camera = scene.camera(None).unwrap();
        let data = SceneData::build(&scene, &BihParams::default()).unwrap();
        let rays = random_rays(&data, camera.position, 4096, 0x5eed ^ name.len() as u32);
        let fits_uniform = data.nodes.len() <= limits::UNIFORM_NODES as usize;
        let mut renderer = Renderer::new(&ctx, data).unwrap();
        for accel in Accel::ALL {
            compare(name, &mut renderer, &rays, accel, NodeMemory::Storage);
        }
        if fits_uniform {
            compare(name, &mut renderer, &rays, Accel::Bih, NodeMemory::Uniform);
        }
    }
    common::assert_validation_clean(&ctx);
}

/// Trees with empty-space cuts (`--bih-empty-cut`, 0.3 by default) and without (1): the cuts'
/// empty leaves and one-sided planes go through the shaders' traversal too, at both levels
/// (object leaves of one instance, so the object BIH has inner nodes to cut), and the GPU must
/// still find the CPU's hits. The same for leaves the SAH keeps (`--bih-sah-leaf-size`), larger
/// than the leaf size.
#[test]
fn gpu_hits_equal_cpu_hits_with_and_without_empty_space_cuts() {
    let ctx = common::context();
    for (name, empty_cut, sah_leaf_size) in [("monkey", 0.3, 0), ("spheres5", 0.3, 0), ("spheres5", 1.0, 0), ("monkey", 0.3, 8)] {
        let path = format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        let scene = Scene::load(path.as_ref()).unwrap();
        let camera = scene.camera(None).unwrap();
        let params = BihParams { empty_cut, sah_leaf_size, object_leaf_size: 1, ..BihParams::default() };
        let data = SceneData::build(&scene, &params).unwrap();
        assert_eq!(data.report.faces.empty_leaves > 0, empty_cut < 1.0, "{name}: empty cut {empty_cut}, {} empty leaves in the face BIHs", data.report.faces.empty_leaves);
        assert_eq!(data.report.faces.largest_leaf > params.leaf_size, sah_leaf_size > params.leaf_size, "{name}: largest leaf {} with SAH leaves up to {sah_leaf_size}", data.report.faces.largest_leaf);
        let rays = random_rays(&data, camera.position, 4096, 0xc07 ^ name.len() as u32);
        let mut renderer = Renderer::new(&ctx, data).unwrap();
        for accel in [Accel::Bih, Accel::Faces, Accel::Objects] {
            compare(name, &mut renderer, &rays, accel, NodeMemory::Storage);
        }
    }
    common::assert_validation_clean(&ctx);
}

/// `--triangle-layout packed` stores the same floats in 36 bytes instead of 48, and
/// `--node-layout packed` the same nodes in 12 bytes instead of 16: each buffer is three quarters
/// the size, the hits (any-hit and closest, work counts included) and the rendered images (of
/// the megakernel and of the wavefront kernels) are bit for bit those of the padded layouts, and
/// the GPU still finds the CPU's hits, from the uniform node buffer too where the tree fits it.
/// `--node-layout wide` (two levels per record) gives the same hits and images bit for bit with
/// less work on every ray (a record visit replaces up to three node visits).
#[test]
fn packed_triangles_packed_and_wide_nodes_give_the_padded_layouts_hits_and_images_bit_for_bit() {
    use strahl::bih::NodeLayout;
    use strahl::bih::RecordLayout::{Packed, Padded};
    let ctx = common::context();
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let room = strahl::bench::generated::room_with_cloud(&dir, 5000, 1).unwrap();
    let spheres1 = Scene::load(&dir.join("spheres1.toml")).unwrap();
    let monkey = Scene::load(&dir.join("monkey.toml")).unwrap();
    for (name, scene) in [("room+5000", room), ("spheres1", spheres1), ("monkey", monkey)] {
        let camera = scene.camera(None).unwrap();
        let build = |triangle_layout, node_layout| SceneData::build(&scene, &BihParams { triangle_layout, node_layout, ..BihParams::default() }).unwrap();
        let (padded, packed, packed_nodes, wide) =
            (build(Padded, NodeLayout::Padded), build(Packed, NodeLayout::Padded), build(Padded, NodeLayout::Packed), build(Padded, NodeLayout::Wide));
        let n = padded.triangle_positions.len() as u64;
        assert_eq!((padded.corner_buffer_bytes(), packed.corner_buffer_bytes()), (48 * n, 36 * n), "{name}: corner buffer bytes");
        assert_eq!(packed.corner_bytes().len() as u64, 36 * n);
        let nodes = padded.nodes.len() as u64;
        assert_eq!((padded.node_buffer_bytes(), packed_nodes.node_buffer_bytes(), packed_nodes.node_bytes().len() as u64), (16 * nodes, 12 * nodes, 12 * nodes), "{name}: node buffer bytes");
        assert!(packed.report.to_string().contains("packed triangles") && !padded.report.to_string().contains("packed"));
        assert!(packed_nodes.report.to_string().contains("packed nodes") && !packed.report.to_string().contains("packed nodes"));
        assert!(packed_nodes.report.to_string().contains("BIH node size 12 bytes") && padded.report.to_string().contains("BIH node size 16 bytes"));
        // A record holds one inner node and its two children: at least a third of the nodes
        // (leaves hang in slots), at most every inner node.
        let records = wide.wide_nodes.len() as u64;
        assert!(records * 3 >= nodes / 2 && records <= nodes / 2 + 1, "{name}: {records} wide records for {nodes} nodes");
        assert_eq!((wide.node_buffer_bytes(), wide.node_bytes().len() as u64, wide.report.wide_records as u64), (48 * records, 48 * records, records), "{name}: wide buffer bytes");
        assert!(wide.report.to_string().contains("wide nodes") && wide.report.to_string().contains("BIH node size 48 bytes"), "{name}: {}", wide.report);
        let rays = random_rays(&padded, camera.position, 4096, 0x9ac ^ name.len() as u32);
        let gpu_rays = to_gpu(&rays);
        let settings = strahl::render::RenderSettings { width: 32, height: 24, frames: 2, bounces: 3, seed: 3, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
        let mut results = Vec::new();
        for data in [padded, packed, packed_nodes, wide] {
            // The uniform node buffer (monkey's tree fits it) stays padded whatever the layout.
            let fits_uniform = data.nodes.len() <= limits::UNIFORM_NODES as usize;
            let mut renderer = Renderer::new(&ctx, data).unwrap();
            if fits_uniform {
                compare(name, &mut renderer, &rays, Accel::Bih, NodeMemory::Uniform);
            }
            let closest = renderer.trace(&gpu_rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
            let any = renderer.trace(&gpu_rays, Accel::Bih, NodeMemory::Storage, true).unwrap();
            compare(name, &mut renderer, &rays, Accel::Bih, NodeMemory::Storage);
            let (image, _) = renderer.render(&settings, |_| {}).unwrap();
            // The wavefront kernels read the same buffers through their own pipelines.
            renderer.set_execution(strahl::render::ExecutionModel::Wavefront);
            let (wavefront, _) = renderer.render(&settings, |_| {}).unwrap();
            results.push((closest, any, image.pixels, wavefront.pixels));
        }
        let hits = results[0].0.iter().filter(|h| h.instance != limits::NONE).count();
        assert!(hits > 1000, "{name}: {hits} of 4096 rays hit");
        let bits = |p: &Vec<glam::Vec3>| p.iter().flat_map(|v| v.to_array().map(f32::to_bits)).collect::<Vec<u32>>();
        // Wide records count one visit per record, so their work is lower; everything else is equal.
        let without_work = |hits: &[strahl::layout::GpuHit]| hits.iter().map(|h| (h.t.to_bits(), h.triangle, h.instance)).collect::<Vec<_>>();
        for (k, (closest, any)) in [(&results[3].0, &results[0].0), (&results[3].1, &results[0].1)].into_iter().enumerate() {
            assert!(closest.iter().zip(any).all(|(w, b)| w.work <= b.work), "{name}: a ray did more work with wide records");
            let (w, b) = (closest.iter().map(|h| h.work as u64).sum::<u64>(), any.iter().map(|h| h.work as u64).sum::<u64>());
            assert!(w < b, "{name}: wide records did not save work ({w} against {b}, query {k})");
        }
        for (what, r) in [("packed triangles", &results[1]), ("packed nodes", &results[2]), ("wide nodes", &results[3])] {
            if what == "wide nodes" {
                assert!(without_work(&results[0].0) == without_work(&r.0), "{name}: closest hits differ with {what}");
                assert!(without_work(&results[0].1) == without_work(&r.1), "{name}: any-hit results differ with {what}");
            } else {
                assert!(results[0].0 == r.0, "{name}: closest hits differ with {what}");
                assert!(results[0].1 == r.1, "{name}: any-hit results differ with {what}");
            }
            assert_eq!(bits(&results[0].2), bits(&r.2), "{name}: images differ with {what}");
            assert_eq!(bits(&results[0].3), bits(&r.3), "{name}: wavefront images differ with {what}");
        }
        assert!(results[0].2.iter().any(|p| p.max_element() > 0.0), "{name}: a black image proves nothing");
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn every_accel_mode_finds_the_same_closest_hits_on_the_cpu() {
    // BIH equals brute force at the scene level: the `linear` mode is the brute force.
    for name in ["monkey", "spheres3"] {
        let path = format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        let scene = Scene::load(path.as_ref()).unwrap();
        let sah = BihParams { split: strahl::bih::Split::Sah, ..BihParams::default() };
        for params in [BihParams::default(), BihParams { max_depth: 3, leaf_size: 1, object_leaf_size: 1, ..sah }, BihParams { instances: strahl::bih::Instances::Flatten, ..BihParams::default() }, BihParams { max_depth: 12, leaf_size: 16, ..BihParams::default() }, sah, BihParams { empty_cut: 0.3, object_leaf_size: 1, ..sah }] {
            let data = SceneData::build(&scene, &params).unwrap();
            let rays = random_rays(&data, scene.camera(None).unwrap().position, 2000, 99);
            for ray in &rays {
                let (brute, _) = trace_scene(&data, ray, Accel::Linear, false);
                for accel in [Accel::Bih, Accel::Faces, Accel::Objects] {
                    let (h, _) = trace_scene(&data, ray, accel, false);
                    assert_eq!(h.map(|h| h.t), brute.map(|h| h.t), "{name} {accel:?} {params:?}");
                }
                // Any-hit agrees with closest-hit on whether something is there.
                let (any, _) = trace_scene(&data, ray, Accel::Bih, true);
                assert_eq!(any.is_some(), brute.is_some());
            }
        }
    }
}

/// The clock lead's recording path — untimed dispatches, each followed by a barrier, then the
/// timed one, in one command buffer (`Renderer::trace_timed` on a GPU) — keeps the hits and is
/// validation-clean. lavapipe has no lead of its own (a CPU device has no clock governor), so
/// the test gives it one.
#[test]
fn timed_traces_after_a_clock_lead_keep_their_hits_and_stay_validation_clean() {
    let mut ctx = common::context();
    assert_eq!(ctx.info.clock_lead_seconds, 0.0, "a CPU device gets no lead");
    let scene = Scene::load(std::path::Path::new(&common::scene_file("cube"))).unwrap();
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    let camera = scene.camera(None).unwrap().position;
    let rays = to_gpu(&random_rays(&data, camera, 2048, 7));
    let plain = Renderer::new(&ctx, data.clone()).unwrap().trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
    ctx.info.clock_lead_seconds = 0.002;
    let mut renderer = Renderer::new(&ctx, data).unwrap();
    let (hits, times) = renderer.trace_timed(&rays, Accel::Bih, NodeMemory::Storage, false, 3).unwrap();
    assert_eq!(hits, plain, "the lead changes no hit");
    assert_eq!(times.len(), 3);
    assert!(times.iter().all(|t| t.is_finite() && *t > 0.0), "{times:?}");
    drop(renderer);
    common::assert_validation_clean(&ctx);
}

/// A scene of one mesh placed four times: as it is, rotated and scaled, mirrored (negative
/// determinant) and translated — the transforms flattening has to carry into world space.
fn placed_four_times() -> Scene {
    use glam::{Mat4, Quat};
    let path = format!("{}/scenes/monkey.toml", env!("CARGO_MANIFEST_DIR"));
    let mut scene = Scene::load(path.as_ref()).unwrap();
    let k = scene.instances.iter().position(|i| scene.meshes[i.mesh as usize].triangles.len() > 500).expect("monkey's mesh");
    let inst = scene.instances[k].clone();
    let m = inst.object_to_world;
    for xf in [
        Mat4::from_scale_rotation_translation(Vec3::splat(0.6), Quat::from_rotation_y(0.7), Vec3::new(0.9, 0.2, 0.3)) * m,
        Mat4::from_translation(Vec3::new(-0.8, 0.1, 0.2)) * Mat4::from_scale(Vec3::new(-0.7, 0.7, 0.7)) * m,
        Mat4::from_translation(Vec3::new(0.0, 0.9, -0.4)) * m,
    ] {
        scene.instances.push(strahl::scene::Instance { mesh: inst.mesh, object_to_world: xf });
    }
    scene
}

#[test]
fn a_flattened_scene_is_hit_where_its_instances_are() {
    use strahl::bih::Instances;
    let scene = placed_four_times();
    let keep = SceneData::build(&scene, &BihParams::default()).unwrap();
    let flat = SceneData::build(&scene, &BihParams { instances: Instances::Flatten, ..BihParams::default() }).unwrap();
    assert_eq!(flat.report.flattened, Some(scene.instances.len() as u32));
    assert_eq!(keep.report.flattened, None);
    assert_eq!((flat.instances.len(), flat.meshes.len()), (1, 1));
    assert_eq!(flat.triangles.len() as u64, scene.stats().triangles, "every instance's triangles, once each");
    assert_eq!(flat.lights.len(), keep.lights.len());
    let rays = random_rays(&keep, scene.camera(None).unwrap().position, 3000, 7);
    let (mut hits, mut differ) = (0, 0);
    for ray in &rays {
        let (a, _) = trace_scene(&keep, ray, Accel::Bih, false);
        let (b, _) = trace_scene(&flat, ray, Accel::Bih, false);
        match (a, b) {
            (Some(a), Some(b)) => {
                hits += 1;
                // World positions rounded once (flattened) or the ray transformed (two levels):
                // the same surface within f32 rounding of the transform.
                assert!((a.t - b.t).abs() <= 1e-4 * a.t.max(1e-2), "t {} (two levels) vs {} (flattened) for {ray:?}", a.t, b.t);
                let material = |d: &SceneData, t: u32| d.triangles[t as usize].material;
                assert_eq!(material(&keep, a.triangle), material(&flat, b.triangle), "{ray:?}");
            }
            (None, None) => {}
            _ => differ += 1,
        }
    }
    assert!(hits > rays.len() / 2, "{hits} hits");
    assert!(differ as f64 <= 1e-3 * rays.len() as f64, "{differ} hit/miss differences (silhouette grazes only)");

    // On the GPU too, and with the mirrored instance's front faces still front faces: shading
    // reads the winding, so both renders must agree.
    let ctx = common::context();
    let gpu_rays = to_gpu(&rays);
    let mut flat_renderer = Renderer::new(&ctx, flat.clone()).unwrap();
    let gpu = flat_renderer.trace(&gpu_rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
    for (ray, h) in rays.iter().zip(&gpu) {
        if let (Some(c), true) = (trace_scene(&flat, ray, Accel::Bih, false).0, h.instance != limits::NONE) {
            assert!((h.t - c.t).abs() <= 1e-4 * c.t.max(1e-3), "GPU {} vs CPU {} on the flattened scene", h.t, c.t);
        }
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn front_faces_stay_front_faces_when_a_mirrored_instance_is_flattened() {
    use strahl::bih::Instances;
    let scene = placed_four_times();
    let keep = SceneData::build(&scene, &BihParams::default()).unwrap();
    let flat = SceneData::build(&scene, &BihParams { instances: Instances::Flatten, ..BihParams::default() }).unwrap();
    // The mirrored copy: the one whose transform has det < 0.
    let mirrored = scene.instances.iter().position(|i| i.object_to_world.determinant() < 0.0).unwrap();
    let m = scene.instances[mirrored].object_to_world;
    let mesh = &scene.meshes[scene.instances[mirrored].mesh as usize];
    // Its first triangle's world normal by the two-level rule (the object normal through the
    // inverse transpose) against the flattened triangle's own cross product.
    let [a, b, c] = mesh.triangles[0].map(|i| mesh.positions[i as usize]);
    let n_object = (b - a).cross(c - a);
    let n_world = m.inverse().transpose().transform_vector3(n_object).normalize();
    let centre = m.transform_point3((a + b + c) / 3.0);
    let found = flat.triangle_positions.iter().find(|t| {
        let [p0, p1, p2] = t.corners();
        ((p0 + p1 + p2) / 3.0 - centre).length() < 1e-4
    });
    let t = found.expect("the mirrored triangle in the flattened mesh");
    let [p0, p1, p2] = t.corners();
    let n_flat = (p1 - p0).cross(p2 - p0).normalize();
    assert!(n_flat.dot(n_world) > 0.999, "flattened normal {n_flat} vs two-level {n_world}");
    assert_eq!(keep.instances.len(), scene.instances.len());
}

#[test]
fn the_object_leaf_size_sets_how_many_instances_a_leaf_scans() {
    let path = format!("{}/scenes/spheres5.toml", env!("CARGO_MANIFEST_DIR"));
    let scene = Scene::load(path.as_ref()).unwrap();
    let n = scene.instances.len() as u32;
    assert!(n > 8 && n <= BihParams::default().object_leaf_size, "spheres5 has {n} instances");
    let one_leaf = SceneData::build(&scene, &BihParams::default()).unwrap();
    assert_eq!((one_leaf.report.objects.nodes, one_leaf.report.objects.leaves), (1, 1));
    let tree = SceneData::build(&scene, &BihParams { object_leaf_size: 2, ..BihParams::default() }).unwrap();
    assert!(tree.report.objects.leaves >= n / 2, "{:?}", tree.report.objects);
    assert_eq!(tree.report.faces.nodes, one_leaf.report.faces.nodes, "the face BIHs don't depend on it");
    let err = SceneData::build(&scene, &BihParams { object_leaf_size: 0, ..BihParams::default() }).unwrap_err();
    assert!(err.to_string().contains("leaf sizes must be at least 1"), "{err}");
    for bad in [0.0, -0.5, 1.5, f32::NAN] {
        let err = SceneData::build(&scene, &BihParams { empty_cut: bad, ..BihParams::default() }).unwrap_err();
        assert!(err.to_string().contains("empty cut"), "{err}");
    }
    for bad in [-1.0, f32::NAN, f32::INFINITY] {
        let err = SceneData::build(&scene, &BihParams { empty_cut_price: strahl::bih::CutPrice::Fixed(bad), ..BihParams::default() }).unwrap_err();
        assert!(err.to_string().contains("empty cut price"), "{err}");
    }
}

/// Wide records on shallow trees, whose leaves exceed a slot's `MAX_LEAF` primitives and are
/// split over chains of records: the GPU still finds the binary layout's hits bit for bit.
#[test]
fn wide_records_keep_the_hits_of_shallow_trees_with_chained_leaves() {
    use strahl::bih::NodeLayout;
    let ctx = common::context();
    let monkey = Scene::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/monkey.toml")).unwrap();
    let camera = monkey.camera(None).unwrap();
    let build = |node_layout| SceneData::build(&monkey, &BihParams { max_depth: 1, node_layout, ..BihParams::default() }).unwrap();
    let (binary, wide) = (build(NodeLayout::Packed), build(NodeLayout::Wide));
    assert!(binary.report.faces.largest_leaf > strahl::layout::wide::MAX_LEAF, "largest leaf {}", binary.report.faces.largest_leaf);
    let rays = random_rays(&binary, camera.position, 2048, 0x51ab);
    let gpu_rays = to_gpu(&rays);
    let mut results = Vec::new();
    for data in [binary, wide] {
        let mut renderer = Renderer::new(&ctx, data).unwrap();
        let closest = renderer.trace(&gpu_rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
        let any = renderer.trace(&gpu_rays, Accel::Bih, NodeMemory::Storage, true).unwrap();
        results.push((closest, any));
    }
    let key = |hits: &[strahl::layout::GpuHit]| hits.iter().map(|h| (h.t.to_bits(), h.triangle, h.instance)).collect::<Vec<_>>();
    assert!(key(&results[0].0) == key(&results[1].0), "closest hits differ with chained wide records");
    assert!(key(&results[0].1) == key(&results[1].1), "any-hit results differ with chained wide records");
    let hits = results[0].0.iter().filter(|h| h.instance != limits::NONE).count();
    assert!(hits > 200, "{hits} of 2048 rays hit");
    common::assert_validation_clean(&ctx);
}

/// `strahl bench --trace --robustness fast` traces with every robustness knob off (and `f32` with
/// all but the f64 decision): the files name it, the batches hold the robust run's rays with
/// nearly its hits, and the kernel really changed (no slab margins: the work per ray differs on
/// some batch). Without the flag the run is robust.
#[test]
fn the_trace_bench_names_and_applies_its_robustness() {
    let _gpu = common::gpu_lock();
    let scene = common::scene_file("spheres5");
    let base = ["--quick", "--trace-schedule", "grid", "--scenes", scene.as_str()];
    let (robust, robust_md) = common::bench_trace("robustness-robust", &base);
    let (fast, fast_md) = common::bench_trace("robustness-fast", &[&base[..], &["--robustness", "fast"]].concat());
    assert_eq!(robust["robustness"], "robust");
    assert_eq!(fast["robustness"], "fast");
    assert!(robust_md.contains("strahl's robustness: robust") && fast_md.contains("strahl's robustness: fast"), "trace.md names the robustness");
    let rows = |j: &serde_json::Value| j["rows"].as_array().unwrap().clone();
    let (r, f) = (rows(&robust), rows(&fast));
    assert_eq!(r.len(), 3);
    assert_eq!(f.len(), r.len());
    let mut differ = 0;
    for (a, b) in r.iter().zip(&f) {
        assert_eq!(a["batch"], b["batch"]);
        assert_eq!(a["rays"], b["rays"]);
        let (ha, hb) = (a["hits"].as_f64().unwrap(), b["hits"].as_f64().unwrap());
        assert!((ha - hb).abs() <= 0.01 * a["rays"].as_f64().unwrap(), "{}: {ha} robust hits against {hb} fast", a["batch"]);
        if a["work_per_ray"] != b["work_per_ray"] {
            differ += 1;
        }
    }
    assert!(differ > 0, "the fast knobs changed no batch's work: they did not reach the kernel");
    // `f32`: every knob but the f64 decision, named by its knobs.
    let (f32_run, _) = common::bench_trace("robustness-f32", &[&base[..], &["--robustness", "f32"]].concat());
    assert_eq!(f32_run["robustness"], "watertight+f32/margin/offset-error-bound");
    assert_eq!(rows(&f32_run).len(), r.len());
}

#[test]
fn a_ray_with_a_negative_or_nan_tmin_is_refused_before_anything_is_traced() {
    let ctx = common::context();
    let scene = Scene::load(std::path::Path::new(&common::scene_file("cube"))).unwrap();
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    let camera = scene.camera(None).unwrap().position;
    let mut rays = to_gpu(&random_rays(&data, camera, 64, 3));
    let mut renderer = Renderer::new(&ctx, data).unwrap();
    let hits = renderer.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
    assert!(hits.iter().any(|h| h.t.is_finite()), "the valid batch hits the cube");
    for bad in [-1e-6f32, f32::NAN] {
        rays[17].tmin = bad;
        let err = renderer.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap_err().to_string();
        assert!(err.contains("ray 17") && err.contains("tmin"), "{err}");
    }
    drop(renderer);
    common::assert_validation_clean(&ctx);
}
