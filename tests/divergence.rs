//! Divergence counters (issue 3): they count what the kernel does, exactly, and cost nothing
//! when compiled out (the image does not change).

mod common;

use glam::Vec3;
use strahl::bih::{BihParams, NodeLayout};
use strahl::layout::GpuRay;
use strahl::render::{Accel, Divergence, NodeMemory, RenderSettings, Renderer, SceneData};
use strahl::scene::Scene;

fn seed_data(name: &str) -> (Scene, SceneData) {
    let scene = Scene::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(format!("{name}.toml"))).unwrap();
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    (scene, data)
}

/// xorshift32 rays from random points in the scene's box towards random directions.
fn incoherent_rays(data: &SceneData, n: usize) -> Vec<GpuRay> {
    let mut s = 0x9e37_79b9u32;
    let mut next = || {
        s ^= s << 13;
        s ^= s >> 17;
        s ^= s << 5;
        (s >> 8) as f32 / 16_777_216.0
    };
    let (lo, hi) = (data.bounds.min, data.bounds.max);
    (0..n)
        .map(|_| {
            let o = lo + (hi - lo) * Vec3::new(next(), next(), next());
            let d = (Vec3::new(next(), next(), next()) * 2.0 - 1.0).normalize_or(Vec3::Y);
            GpuRay { origin: o.into(), tmin: 0.0, direction: d.into(), tmax: f32::INFINITY }
        })
        .collect()
}

#[test]
fn trace_counters_account_for_every_ray_node_and_triangle() {
    let ctx = common::context();
    let (scene, _) = seed_data("spheres2");
    // Both node layouts: the binary tree's nodes and the wide records, each against the CPU
    // reference's traversal of the same layout.
    let mut counts = Vec::new();
    for layout in [NodeLayout::Packed, NodeLayout::Wide] {
        counts.push(check_trace_counters(&ctx, &scene, layout));
    }
    // The same triangles are tested; the wide records fetch fewer nodes (a third fewer or more:
    // a record replaces its node and up to two children).
    for (any, (&(binary_nodes, binary_triangles), &(wide_nodes, wide_triangles))) in counts[0].iter().zip(&counts[1]).enumerate() {
        assert_eq!(binary_triangles, wide_triangles, "any-hit {any}: the same triangle tests");
        eprintln!("any-hit {any}: {binary_nodes} node visits (binary), {wide_nodes} record visits (wide), {binary_triangles} triangle tests");
        assert!(wide_nodes * 3 < binary_nodes * 2, "any-hit {any}: {wide_nodes} record visits against {binary_nodes} node visits");
    }
    common::assert_validation_clean(&ctx);
}

/// (nodes, triangles) the kernel counted for closest-hit and any-hit queries of 1000 incoherent
/// rays in `scene` built with `layout`, after checking them against the CPU reference.
fn check_trace_counters(ctx: &strahl::gpu::Context, scene: &Scene, layout: NodeLayout) -> [(u64, u64); 2] {
    let data = SceneData::build(scene, &BihParams { node_layout: layout, ..BihParams::default() }).unwrap();
    let triangles = data.instanced_triangles();
    let mut r = Renderer::new(ctx, data).unwrap();
    let rays = incoherent_rays(r.data(), 1000);
    let mut counted = [(0, 0); 2];

    // Off by default: nothing is counted.
    r.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
    assert!(r.last_trace_divergence().is_none());

    r.set_divergence_counters(true).unwrap();
    for any in [false, true] {
        let hits = r.trace(&rays, Accel::Bih, NodeMemory::Storage, any).unwrap();
        let d = r.last_trace_divergence().unwrap();
        let slot = if any { Divergence::SHADOW } else { 0 };
        let c = d.slots[slot];
        // Every other slot is empty: a trace batch is one query per ray.
        assert_eq!(d.total(), c, "any-hit {any}");
        assert_eq!(c.rays, rays.len() as u64);
        // The kernel's own per-ray work (nodes + triangles) is the same count, ray by ray.
        let work: u64 = hits.iter().map(|h| h.work as u64).sum();
        assert_eq!(c.nodes + c.triangles, work, "any-hit {any}");
        assert!(c.nodes > 0 && c.triangles > 0);
        // The CPU reference walks the same nodes and tests the same triangles: its split of the
        // work (`strahl info`'s) is the kernel's, kind by kind.
        let cpu = rays.iter().fold((0u64, 0u64), |(n, t), g| {
            let ray = strahl::geometry::Ray::from(g);
            let (_, w) = strahl::reference::trace_scene_work(r.data(), &ray, Accel::Bih, any, &strahl::robust::Robustness::default());
            (n + (w.inner_nodes + w.leaves) as u64, t + w.triangles as u64)
        });
        assert_eq!(cpu, (c.nodes, c.triangles), "{layout:?} any-hit {any}: CPU (nodes, triangles) against the GPU's");
        counted[any as usize] = (c.nodes, c.triangles);
        assert_eq!(d.subgroup_size, ctx.info.subgroup_size);
        let u = d.simd_utilisation(&c).unwrap();
        // Closest-hit: incoherent rays leave lanes idle. Any-hit may not: from inside the closed
        // room every ray ends at the first wall it tests, and with all instances in one object
        // leaf every lane tests the room first, after the same few nodes.
        assert!(u > 0.0 && (u < 1.0 || any) && u <= 1.0, "any-hit {any}: utilisation {u}");
        eprintln!("any-hit {any}: {d}");
    }

    // A linear scan tests every triangle once per ray and enters no node: exact counts.
    let hits = r.trace(&rays, Accel::Linear, NodeMemory::Storage, false).unwrap();
    let c = r.last_trace_divergence().unwrap().slots[0];
    assert_eq!((c.rays, c.nodes, c.triangles), (1000, 0, 1000 * triangles));
    assert_eq!(hits.iter().map(|h| h.work as u64).sum::<u64>(), 1000 * triangles);
    counted
}

#[test]
fn identical_rays_keep_every_lane_busy() {
    let ctx = common::context();
    let (_, data) = seed_data("spheres1");
    let mut r = Renderer::new(&ctx, data).unwrap();
    r.set_divergence_counters(true).unwrap();
    // 256 copies of one ray: every lane takes the same path, so utilisation is exactly 1
    // (256 is a whole number of workgroups, so no lane idles at the end of the dispatch).
    let ray = incoherent_rays(r.data(), 1)[0];
    let rays = vec![ray; 256];
    let hits = r.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
    let d = r.last_trace_divergence().unwrap();
    let c = d.slots[0];
    assert!(c.nodes > 0);
    assert_eq!(c.nodes + c.triangles, 256 * hits[0].work as u64);
    assert_eq!(c.iterations * d.subgroup_size as u64, c.active_lanes);
    assert_eq!(d.simd_utilisation(&c), Some(1.0));
    assert_eq!(c.iterations, c.nodes / d.subgroup_size as u64, "one iteration per node per subgroup");
    drop(r);
    common::assert_validation_clean(&ctx);
}

#[test]
fn render_counters_match_the_ray_counts_and_leave_the_image_alone() {
    let ctx = common::context();
    let (scene, data) = seed_data("spheres5");
    let camera = scene.camera(None).unwrap();
    let mut r = Renderer::new(&ctx, data).unwrap();
    let bounces = 5;
    let settings = RenderSettings { width: 24, height: 16, frames: 3, bounces, seed: 11, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) };
    let (plain, stats) = r.render(&settings, |_| {}).unwrap();
    assert!(stats.divergence.is_none());
    r.set_divergence_counters(true).unwrap();
    let (counted, cstats) = r.render(&settings, |_| {}).unwrap();
    // Counting changes no arithmetic of the path, so the image is bit-identical.
    assert_eq!(plain.pixels, counted.pixels);
    assert_eq!(stats.rays, cstats.rays);
    let d = cstats.divergence.unwrap();
    eprintln!("{d}");
    let rays = cstats.rays;
    assert_eq!(d.slots[0].rays, rays.camera, "camera rays are the bounce-0 queries");
    assert_eq!(d.slots[1..Divergence::SHADOW].iter().map(|s| s.rays).sum::<u64>(), rays.bounce);
    assert_eq!(d.slots[Divergence::SHADOW].rays, rays.shadow);
    // A path of B bounces casts at most B + 1 closest-hit queries.
    assert!(d.slots[bounces as usize + 1..Divergence::SHADOW].iter().all(|s| s.rays == 0));
    assert!(d.slots[1].rays > 0 && d.slots[1].rays <= d.slots[0].rays);
    assert_eq!(d.clock, ctx.info.shader_subgroup_clock);
    for s in d.slots.iter().filter(|s| s.rays > 0) {
        let u = d.simd_utilisation(s).unwrap();
        assert!(u > 0.0 && u <= 1.0, "utilisation {u}");
        // The render kernel's clock build books ticks for every kind of query it traces.
        assert_eq!(s.cycles > 0, d.clock, "{s:?}");
    }
    drop(r);
    common::assert_validation_clean(&ctx);
}

#[test]
fn clock_ticks_per_ray_follow_the_work_and_vanish_without_the_clock() {
    let ctx = common::context();
    let (_, data) = seed_data("spheres2");
    let mut r = Renderer::new(&ctx, data).unwrap();
    let rays = incoherent_rays(r.data(), 512);
    r.set_divergence_counters(true).unwrap();
    r.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
    let bih = r.last_trace_divergence().unwrap();
    r.trace(&rays, Accel::Linear, NodeMemory::Storage, false).unwrap();
    let linear = r.last_trace_divergence().unwrap();
    assert_eq!(bih.clock, ctx.info.shader_subgroup_clock, "the clock is read wherever the device has it");
    if bih.clock {
        let (b, l) = (bih.slots[0], linear.slots[0]);
        eprintln!("clock ticks per ray: BIH {:.0} ({:.1} nodes + triangles), linear {:.0} ({:.1})",
            b.cycles_per_ray(), (b.nodes + b.triangles) as f64 / b.rays as f64, l.cycles_per_ray(), l.triangles_per_ray());
        assert!(b.cycles > 0, "every query takes some ticks");
        // The linear scan tests all 8022 triangles per ray, the BIH a few dozen nodes and
        // triangles: two orders of magnitude more work must take many times the ticks.
        assert!((l.triangles as f64) > 20.0 * (b.nodes + b.triangles) as f64);
        assert!(l.cycles_per_ray() > 5.0 * b.cycles_per_ray(), "linear {} vs BIH {} ticks per ray", l.cycles_per_ray(), b.cycles_per_ray());
    }
    // The f64-free modules have no clock build: then nothing reads it and no tick is booked.
    r.force_float64_free(true);
    r.trace(&rays, Accel::Bih, NodeMemory::Storage, false).unwrap();
    let d = r.last_trace_divergence().unwrap();
    assert!(!d.clock);
    assert_eq!(d.total().cycles, 0);
    assert_eq!(d.total().nodes, bih.total().nodes, "the same traversal, clock or not");
    drop(r);
    common::assert_validation_clean(&ctx);
}
