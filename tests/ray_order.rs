//! `strahl bench --trace --ray-order`: the batches in the renderer's 8×8 pixel tiles are the
//! rows order's rays, reordered, so that only which rays share a subgroup changes.

mod common;

use strahl::bench::trace::RayOrder;

#[test]
fn ray_orders_are_permutations_and_tiles_put_8x4_blocks_in_a_subgroup_of_32() {
    for (w, h) in [(19, 13), (24, 16), (8, 8), (1, 5)] {
        for order in [RayOrder::Rows, RayOrder::Tiles] {
            let mut ranks = order.ranks(w, h);
            if order == RayOrder::Rows {
                assert!(ranks.iter().enumerate().all(|(i, &r)| r == i as u32), "rows: the identity");
            }
            ranks.sort_unstable();
            assert!(ranks.iter().enumerate().all(|(i, &r)| r == i as u32), "{order:?} {w}×{h}: a permutation");
        }
    }
    // 24×16: the first 32 rays are the 8×4 block at the origin, the next 32 the block below it,
    // and the next tile starts at x = 8.
    let ranks = RayOrder::Tiles.ranks(24, 16);
    let pixel_at = |rank: u32| {
        let i = ranks.iter().position(|&r| r == rank).unwrap() as u32;
        (i % 24, i / 24)
    };
    assert!((0..32).map(pixel_at).all(|(x, y)| x < 8 && y < 4));
    assert!((32..64).map(pixel_at).all(|(x, y)| x < 8 && (4..8).contains(&y)));
    assert_eq!(pixel_at(64), (8, 0));
    // A partial tile at the right edge (19 = 2·8 + 3) holds its 3×8 pixels before the next row of tiles.
    let ranks = RayOrder::Tiles.ranks(19, 13);
    assert_eq!(ranks[16], 128, "pixel (16, 0) opens the third tile");
    assert_eq!(ranks[19 * 8], 152, "pixel (0, 8) opens the second row of tiles");
}

#[test]
fn bench_trace_in_tiles_traces_the_rows_rays_reordered() {
    let _gpu = common::gpu_lock();
    let scene = common::scene_file("spheres2");
    let run = |order: &str| common::bench_trace("ray-order", &["--quick", "--width", "24", "--height", "16", "--repeats", "1", "--trace-schedule", "grid", "--ray-order", order, "--scenes", scene.as_str()]);
    let (rows, md) = run("rows");
    assert_eq!(rows["ray_order"], "rows");
    assert!(md.contains("camera rays in rows"), "{md}");
    let (tiles, md) = run("tiles");
    assert_eq!(tiles["ray_order"], "tiles");
    assert!(md.contains("camera rays in 8×8 pixel tiles"), "{md}");
    let (a, b) = (rows["rows"].as_array().unwrap(), tiles["rows"].as_array().unwrap());
    assert_eq!(a.len(), 3);
    assert_eq!(a.len(), b.len());
    for (r, t) in a.iter().zip(b) {
        assert_eq!(r["batch"], t["batch"]);
        assert_eq!(r["rays"], t["rays"], "{}: as many rays", r["batch"]);
        assert_eq!(r["hits"], t["hits"], "{}: as many hits", r["batch"]);
        // The same rays: the same exact work, in whatever order (sums of integers in f64).
        assert_eq!(r["work_per_ray"], t["work_per_ray"], "{}: the same work per ray", r["batch"]);
        assert!(r["rays"].as_u64().unwrap() > 0);
    }
    assert_eq!(a[0]["rays"], 24 * 16, "one camera ray per pixel");

    let out = common::strahl(&["bench", "--quick", "--ray-order", "tiles", "--scenes", scene.as_str()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("--trace") && !stderr.contains("panicked"), "--ray-order without --trace: {stderr}");
}

/// `trace::batches` in tiles: the k-th camera ray is the rows order's ray of the pixel of rank
/// k, and the secondary rays follow the lit pixels in tile order, each the rows order's ray of
/// its pixel.
#[test]
fn tile_batches_follow_the_pixels_in_tile_order() {
    use strahl::bench::trace;
    use strahl::bih::BihParams;
    use strahl::render::{Accel, NodeMemory, Renderer, SceneData};
    let ctx = common::context();
    let scene = strahl::scene::Scene::load(common::scene_file("cube").as_ref()).unwrap();
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    let (w, h) = (24, 16);
    // From outside the room, which fills part of the view: some rays miss.
    let centre = data.bounds.center();
    let position = centre + glam::Vec3::Z * 1.5 * data.bounds.extent().length();
    let camera = strahl::scene::Camera { position, forward: -glam::Vec3::Z, up: glam::Vec3::Y, yfov: 0.6 };
    let cam = trace::camera_rays(&data, &camera, w, h);
    let mut renderer = Renderer::new(&ctx, data.clone()).unwrap();
    let hits = renderer.trace(&cam, Accel::Bih, NodeMemory::Storage, false).unwrap();
    drop(renderer);
    let rows = trace::batches(&data, cam.clone(), &hits, w, h, RayOrder::Rows, 0.5);
    let tiles = trace::batches(&data, cam.clone(), &hits, w, h, RayOrder::Tiles, 0.5);
    let ranks = RayOrder::Tiles.ranks(w, h);
    let mut by_rank = vec![0usize; ranks.len()];
    for (pixel, &r) in ranks.iter().enumerate() {
        by_rank[r as usize] = pixel;
    }
    let same = |a: &strahl::layout::GpuRay, b: &strahl::layout::GpuRay| bytemuck::bytes_of(a) == bytemuck::bytes_of(b);
    assert!(tiles[0].1.iter().zip(&by_rank).all(|(ray, &pixel)| same(ray, &cam[pixel])), "camera rays by rank");
    // Which rows-order secondary ray each lit pixel has.
    let lit: Vec<usize> = (0..hits.len()).filter(|&i| hits[i].instance != strahl::layout::limits::NONE).collect();
    assert!(lit.len() > 50 && lit.len() < hits.len(), "cube at 24×16: some pixels hit, some miss ({} of {})", lit.len(), hits.len());
    for b in 1..3 {
        assert_eq!((rows[b].0, rows[b].2), (tiles[b].0, tiles[b].2));
        assert_eq!(tiles[b].1.len(), lit.len());
        let expected: Vec<_> = by_rank.iter().filter_map(|pixel| lit.iter().position(|l| l == pixel)).map(|j| rows[b].1[j]).collect();
        assert!(tiles[b].1.iter().zip(&expected).all(|(a, e)| same(a, e)), "{}: the lit pixels in tile order", tiles[b].0);
    }
    common::assert_validation_clean(&ctx);
}
