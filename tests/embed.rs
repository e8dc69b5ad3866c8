//! The embedding API: the example host engine renders with strahl on its own device,
//! validation-clean; `record` matches an offline render, with every ray assignment and sort
//! scope; scene updates equal a fresh build.

mod common;

#[path = "../examples/embed.rs"]
#[allow(dead_code)]
mod example;

use ash::vk;
use glam::{Mat4, Vec3};
use gpu_allocator::vulkan::{AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;
use strahl::bih::BihParams;
use strahl::embed::{FrameRequest, Target};
use strahl::gpu::{Buffer, Context};
use strahl::render::image::tone_map;
use strahl::render::sort::SortScope;
use strahl::render::{Assign, Image, RenderSettings, Renderer, SceneData, Variant};
use strahl::scene::Scene;

fn validation_installed() -> bool {
    ["/usr/share/vulkan/explicit_layer.d/VkLayer_khronos_validation.json", "/etc/vulkan/explicit_layer.d/VkLayer_khronos_validation.json"]
        .iter()
        .any(|p| std::path::Path::new(p).exists())
}

fn luminance(c: Vec3) -> f64 {
    c.dot(Vec3::new(0.2126, 0.7152, 0.0722)) as f64
}

fn scene(name: &str) -> Scene {
    Scene::load(format!("{}/scenes/{name}", env!("CARGO_MANIFEST_DIR")).as_ref()).unwrap()
}

#[test]
fn example_host_renders_with_strahl_on_its_own_device_validation_clean() {
    let options = example::EmbedOptions { validation: true, ..Default::default() };
    let r = example::run(&options).unwrap();
    assert_eq!(r.frames, options.frames * options.samples_per_frame);
    // Same seed, same per-pixel random streams: record's accumulation is render's, so the
    // images agree to float rounding of the final division.
    let mut worst = 0.0f32;
    for (a, b) in r.traced.pixels.iter().zip(&r.offline.pixels) {
        worst = worst.max(((*a - *b).abs() / (b.abs() + Vec3::splat(1e-3))).max_element());
    }
    assert!(worst < 1e-5, "recorded image differs from the offline render by {worst} (relative)");
    let mean = r.traced.pixels.iter().map(|&c| luminance(c)).sum::<f64>() / r.traced.pixels.len() as f64;
    assert!(mean > 0.01, "the traced image is black (mean luminance {mean})");
    // The host's own compute pass saw the same image.
    assert!((r.host_mean_luminance - mean).abs() <= 1e-4 * mean, "host pass mean {} vs image mean {mean}", r.host_mean_luminance);
    assert!(r.restarted_after_move, "moving an object must restart the accumulation");
    assert!(r.moved_mean_luminance > 0.01 && r.moved_mean_luminance != r.host_mean_luminance);
    if validation_installed() {
        assert_eq!(r.strahl_validation_errors, Some(0), "validation errors while strahl ran");
        assert_eq!(r.host_validation_errors, Some(0), "validation errors over the host's whole run, teardown included");
    }
}

#[test]
fn moving_instances_equals_a_fresh_build() {
    for node_layout in [strahl::bih::NodeLayout::Packed, strahl::bih::NodeLayout::Wide] {
        moving_instances_equals_a_fresh_build_with(node_layout);
    }
}

fn moving_instances_equals_a_fresh_build_with(node_layout: strahl::bih::NodeLayout) {
    let mut scene = scene("spheres2.toml");
    // Leaves of one instance, so the object BIH has inner nodes to rebuild (the default's
    // leaves hold 16 and spheres2 has 10 instances).
    let params = BihParams { object_leaf_size: 1, node_layout, ..BihParams::default() };
    let mut data = SceneData::build(&scene, &params).unwrap();
    let faces_before = data.nodes[..data.object_root as usize].to_vec();
    let wide_faces_before = data.wide_nodes[..data.object_wide_root as usize].to_vec();
    let last = scene.instances.len() - 1;
    let moves = [
        (0, Mat4::from_translation(Vec3::new(0.3, 0.1, -0.2)) * scene.instances[0].object_to_world),
        (last, Mat4::from_scale(Vec3::new(-1.2, 1.0, 1.0)) * scene.instances[last].object_to_world),
    ];
    data.set_instance_transforms(&moves, &params).unwrap();
    for &(i, m) in &moves {
        scene.instances[i].object_to_world = m;
    }
    let fresh = SceneData::build(&scene, &params).unwrap();
    assert_eq!(data.nodes[..data.object_root as usize], faces_before[..], "face BIHs must stay");
    assert_eq!(data.nodes, fresh.nodes);
    // The wide records too (none unless the layout is wide): the faces' stay, the objects' follow.
    assert_eq!(data.wide_nodes[..data.object_wide_root as usize], wide_faces_before[..]);
    assert_eq!((!data.wide_nodes.is_empty(), data.report.wide_records), (node_layout == strahl::bih::NodeLayout::Wide, fresh.report.wide_records));
    assert_eq!(data.wide_nodes, fresh.wide_nodes);
    assert_eq!(data.instances, fresh.instances);
    assert_eq!(data.instance_order, fresh.instance_order);
    assert_eq!(data.lights, fresh.lights);
    assert_eq!(data.light_weight_total, fresh.light_weight_total);
    assert_eq!((data.bounds.min, data.bounds.max), (fresh.bounds.min, fresh.bounds.max));
    let err = data.set_instance_transforms(&[(scene.instances.len(), Mat4::IDENTITY)], &params).unwrap_err();
    assert!(err.to_string().contains("not a placed instance"), "{err}");
    let err = data.set_instance_transforms(&[(0, Mat4::ZERO)], &params).unwrap_err();
    assert!(err.to_string().contains("singular"), "{err}");
}

/// A storage image of strahl's own context and a buffer to read it back.
struct TestTarget {
    image: vk::Image,
    view: vk::ImageView,
    allocation: Option<gpu_allocator::vulkan::Allocation>,
    readback: Option<Buffer>,
    extent: vk::Extent2D,
    texel_bytes: u64,
}

impl TestTarget {
    fn new(ctx: &Context, format: vk::Format, width: u32, height: u32) -> TestTarget {
        let d = &ctx.device;
        let image = unsafe {
            d.create_image(
                &vk::ImageCreateInfo::default()
                    .image_type(vk::ImageType::TYPE_2D)
                    .format(format)
                    .extent(vk::Extent3D { width, height, depth: 1 })
                    .mip_levels(1)
                    .array_layers(1)
                    .samples(vk::SampleCountFlags::TYPE_1)
                    .usage(vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC),
                None,
            )
        }
        .unwrap();
        let requirements = unsafe { d.get_image_memory_requirements(image) };
        let allocation = ctx
            .allocator()
            .allocate(&AllocationCreateDesc { name: "test target", requirements, location: MemoryLocation::GpuOnly, linear: false, allocation_scheme: AllocationScheme::GpuAllocatorManaged })
            .unwrap();
        unsafe { d.bind_image_memory(image, allocation.memory(), allocation.offset()) }.unwrap();
        let range = vk::ImageSubresourceRange { aspect_mask: vk::ImageAspectFlags::COLOR, base_mip_level: 0, level_count: 1, base_array_layer: 0, layer_count: 1 };
        let view = unsafe { d.create_image_view(&vk::ImageViewCreateInfo::default().image(image).view_type(vk::ImageViewType::TYPE_2D).format(format).subresource_range(range), None) }.unwrap();
        let texel_bytes = if format == vk::Format::R8G8B8A8_UNORM { 4 } else { 16 };
        let size = width as u64 * height as u64 * texel_bytes;
        let readback = Buffer::new(ctx, "test readback", size, vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuToCpu).unwrap();
        TestTarget { image, view, allocation: Some(allocation), readback: Some(readback), extent: vk::Extent2D { width, height }, texel_bytes }
    }

    fn target(&self, layout: vk::ImageLayout) -> Target {
        Target { image: self.image, view: self.view, extent: self.extent, layout }
    }

    /// Records strahl's frame and a copy of the target, submits and waits; returns the bytes.
    fn frame(&mut self, ctx: &Context, renderer: &mut Renderer, layout: vk::ImageLayout, request: &FrameRequest) -> (strahl::embed::Recorded, Vec<u8>) {
        let mut recorded = None;
        let readback = self.readback.as_ref().unwrap().raw;
        let target = self.target(layout);
        ctx.submit_and_wait("test frame", |cmd| unsafe {
            recorded = Some(renderer.record(cmd, &target, request));
            let barrier = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::SHADER_WRITE).dst_access_mask(vk::AccessFlags::TRANSFER_READ)];
            ctx.device.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::COMPUTE_SHADER, vk::PipelineStageFlags::TRANSFER, vk::DependencyFlags::empty(), &barrier, &[], &[]);
            let region = vk::BufferImageCopy {
                image_subresource: vk::ImageSubresourceLayers { aspect_mask: vk::ImageAspectFlags::COLOR, mip_level: 0, base_array_layer: 0, layer_count: 1 },
                image_extent: vk::Extent3D { width: self.extent.width, height: self.extent.height, depth: 1 },
                ..Default::default()
            };
            ctx.device.cmd_copy_image_to_buffer(cmd, self.image, vk::ImageLayout::GENERAL, readback, &[region]);
            let to_host = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::TRANSFER_WRITE).dst_access_mask(vk::AccessFlags::HOST_READ)];
            ctx.device.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::HOST, vk::DependencyFlags::empty(), &to_host, &[], &[]);
        })
        .unwrap();
        let size = (self.extent.width * self.extent.height) as usize * self.texel_bytes as usize;
        let bytes = self.readback.as_mut().unwrap().mapped_mut().unwrap()[..size].to_vec();
        (recorded.unwrap().unwrap(), bytes)
    }

    fn destroy(mut self, ctx: &Context) {
        unsafe {
            ctx.device.destroy_image_view(self.view, None);
            ctx.device.destroy_image(self.image, None);
        }
        ctx.allocator().free(self.allocation.take().unwrap()).unwrap();
        self.readback.take().unwrap().destroy(ctx);
    }
}

#[test]
fn record_tone_maps_restarts_on_camera_motion_and_resizes() {
    let ctx = common::context();
    let scene = scene("cube.toml");
    let camera = scene.camera(None).unwrap();
    let mut renderer = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    let (w, h) = (40, 30);
    let settings = RenderSettings { width: w, height: h, frames: 3, bounces: 2, seed: 3, accel: Default::default(), nodes: Default::default(), camera, tile: (8, 8) };
    let (offline, _) = renderer.render(&settings, |_| {}).unwrap();

    // An 8-bit target with the PNG tone map, three single-sample frames.
    let mut unorm = TestTarget::new(&ctx, vk::Format::R8G8B8A8_UNORM, w, h);
    let request = FrameRequest { bounces: 2, seed: 3, variant: Variant::of(&settings), samples: 1, exposure: 0.5, tone_map: true, ..FrameRequest::new(camera) };
    let (first, _) = unorm.frame(&ctx, &mut renderer, vk::ImageLayout::UNDEFINED, &request);
    assert_eq!(first, strahl::embed::Recorded { frames: 1, restarted: true });
    unorm.frame(&ctx, &mut renderer, vk::ImageLayout::GENERAL, &request);
    let (third, bytes) = unorm.frame(&ctx, &mut renderer, vk::ImageLayout::GENERAL, &request);
    assert_eq!(third, strahl::embed::Recorded { frames: 3, restarted: false });
    let mut worst = 0;
    for (i, &c) in offline.pixels.iter().enumerate() {
        let expected = tone_map(c, 0.5);
        for k in 0..3 {
            worst = worst.max((bytes[i * 4 + k] as i32 - expected[k] as i32).abs());
        }
    }
    assert!(worst <= 1, "tone-mapped target differs from the PNG tone map by {worst} levels");

    // A moved camera restarts the accumulation; zero samples only resolve.
    let moved = FrameRequest { camera: strahl::scene::Camera { position: camera.position + Vec3::new(0.01, 0.0, 0.0), ..camera }, ..request.clone() };
    let (after_move, _) = unorm.frame(&ctx, &mut renderer, vk::ImageLayout::GENERAL, &moved);
    assert_eq!(after_move, strahl::embed::Recorded { frames: 1, restarted: true });
    let (resolved, _) = unorm.frame(&ctx, &mut renderer, vk::ImageLayout::GENERAL, &FrameRequest { samples: 0, ..moved.clone() });
    assert_eq!(resolved, strahl::embed::Recorded { frames: 1, restarted: false });

    // A target of another size is refused until resize; then a float target works at that size.
    let mut float = TestTarget::new(&ctx, vk::Format::R32G32B32A32_SFLOAT, 24, 16);
    let err = unsafe { renderer.record(vk::CommandBuffer::null(), &float.target(vk::ImageLayout::UNDEFINED), &moved) }.unwrap_err();
    assert!(err.to_string().contains("resize"), "{err}");
    // A non-finite exposure is refused before anything is recorded (the null command buffer).
    let err = unsafe { renderer.record(vk::CommandBuffer::null(), &unorm.target(vk::ImageLayout::GENERAL), &FrameRequest { exposure: f32::NAN, ..moved.clone() }) }.unwrap_err();
    assert!(err.to_string().contains("exposure"), "{err}");
    renderer.resize(float.extent).unwrap();
    let (r, bytes) = float.frame(&ctx, &mut renderer, vk::ImageLayout::UNDEFINED, &FrameRequest { tone_map: false, ..moved.clone() });
    assert_eq!(r, strahl::embed::Recorded { frames: 1, restarted: true });
    let texels: &[[f32; 4]] = bytemuck::cast_slice(&bytes);
    let small = Image { width: 24, height: 16, pixels: texels.iter().map(|t| Vec3::new(t[0], t[1], t[2])).collect() };
    assert!(small.mean().max_element() > 0.01, "the float target is black");
    assert!(texels.iter().all(|t| t[3] == 1.0 && t[..3].iter().all(|v| v.is_finite())));

    unorm.destroy(&ctx);
    float.destroy(&ctx);
    renderer.release_targets().unwrap();
    drop(renderer);
    common::assert_validation_clean(&ctx);
}

/// The float target's texels as radiance.
fn texels(bytes: &[u8]) -> Vec<[f32; 4]> {
    bytemuck::pod_collect_to_vec(bytes)
}

#[test]
fn record_reassigns_rays_like_render_with_either_sort_scope() {
    let ctx = common::context();
    let scene = scene("spheres1.toml");
    let camera = scene.camera(None).unwrap();
    let mut renderer = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    // 1200 pixels: more than one local-sort block on lavapipe (1024), so the local scope sorts
    // a full block and a partial one. 4 samples: the resolve's 1/4 and render's are exact, so
    // equal accumulations give bit-identical images.
    let (w, h, samples) = (40, 30, 4);
    let pixels = (w * h) as usize;
    let settings = RenderSettings { width: w, height: h, frames: samples, bounces: 3, seed: 11, accel: Default::default(), nodes: Default::default(), camera, tile: (8, 8) };
    let request = FrameRequest { bounces: 3, seed: 11, variant: Variant::of(&settings), samples: 1, ..FrameRequest::new(camera) };
    let mut float = TestTarget::new(&ctx, vk::Format::R32G32B32A32_SFLOAT, w, h);

    // A tiles frame first, so the first reassigning `record` is the one that makes the sort.
    let (r, _) = float.frame(&ctx, &mut renderer, vk::ImageLayout::UNDEFINED, &request);
    assert_eq!(r, strahl::embed::Recorded { frames: 1, restarted: true });

    let cases = [(Assign::Morton, SortScope::Global), (Assign::Morton, SortScope::Local), (Assign::Bounce, SortScope::Global), (Assign::Bounce, SortScope::Local)];
    for (assign, scope) in cases {
        renderer.set_assignment(assign, scope);
        // 1 + 1 + 2 samples: the permutation carries between calls and between dispatches of one call.
        let (first, _) = float.frame(&ctx, &mut renderer, vk::ImageLayout::GENERAL, &request);
        // Restarted: a new assignment or scope (and, after the first case, render's accumulation).
        assert_eq!(first, strahl::embed::Recorded { frames: 1, restarted: true }, "{assign:?} {scope:?}");
        float.frame(&ctx, &mut renderer, vk::ImageLayout::GENERAL, &request);
        let (last, bytes) = float.frame(&ctx, &mut renderer, vk::ImageLayout::GENERAL, &FrameRequest { samples: 2, ..request.clone() });
        assert_eq!(last, strahl::embed::Recorded { frames: samples, restarted: false });
        let recorded = texels(&bytes);
        let (keys, permutation) = renderer.assignment_state().unwrap();
        let (keys, permutation) = (keys[..pixels].to_vec(), permutation[..pixels].to_vec());

        // The sort really ran in the recorded frames: the permutation holds every pixel once, in
        // key order (over the whole image, or within each block, whose size is a multiple of 64).
        let mut seen = permutation.clone();
        seen.sort_unstable();
        assert!(seen.iter().enumerate().all(|(i, &p)| p == i as u32), "{assign:?} {scope:?}: the permutation is not one of the pixels");
        let sorted = |k: &[u32]| k.windows(2).all(|p| p[0] <= p[1]);
        match scope {
            SortScope::Global => assert!(sorted(&keys), "{assign:?}: keys not sorted"),
            SortScope::Local => assert!(keys.chunks(64).all(sorted), "{assign:?} local: keys not sorted within blocks"),
            SortScope::Ballot => {} // not among the cases; tests/assign.rs and tests/sort.rs check ballot binning
        }
        // Morton keys differ between pixels; where keys differ, a stable sort moves pixels.
        let varied = keys.iter().any(|&k| k != keys[0]);
        assert!(varied || assign != Assign::Morton, "morton keys are all {}", keys[0]);
        if varied {
            let tiles = strahl::render::assign::tile_order(w, h, (8, 8));
            assert_ne!(permutation, tiles, "{assign:?} {scope:?}: the next frame would still run in tile order");
        }

        // The headless render of the same settings: same image, bit for bit (each pixel owns its
        // random stream), and the same sort state (same seed order, same stable sorts).
        let (offline, _) = renderer.render(&settings, |_| {}).unwrap();
        let (render_keys, render_permutation) = renderer.assignment_state().unwrap();
        assert_eq!(render_keys[..pixels], keys[..], "{assign:?} {scope:?}: sorted keys differ from render's");
        assert_eq!(render_permutation[..pixels], permutation[..], "{assign:?} {scope:?}: permutation differs from render's");
        let mut differing = 0;
        for (t, c) in recorded.iter().zip(&offline.pixels) {
            if t[0].to_bits() != c.x.to_bits() || t[1].to_bits() != c.y.to_bits() || t[2].to_bits() != c.z.to_bits() {
                differing += 1;
            }
        }
        assert_eq!(differing, 0, "{assign:?} {scope:?}: {differing} of {pixels} pixels differ from render");
        assert!(offline.mean().max_element() > 0.01, "the render is black");
    }

    // Back to tiles on the same renderer: still the render's image.
    renderer.set_assignment(Assign::Tiles, SortScope::Global);
    let (first, _) = float.frame(&ctx, &mut renderer, vk::ImageLayout::GENERAL, &FrameRequest { samples, ..request.clone() });
    assert!(first.restarted);
    let (_, bytes) = float.frame(&ctx, &mut renderer, vk::ImageLayout::GENERAL, &FrameRequest { samples: 0, ..request.clone() });
    let (offline, _) = renderer.render(&settings, |_| {}).unwrap();
    assert!(texels(&bytes).iter().zip(&offline.pixels).all(|(t, c)| t[0] == c.x && t[1] == c.y && t[2] == c.z), "tiles after reassignment differs from render");

    float.destroy(&ctx);
    renderer.release_targets().unwrap();
    drop(renderer);
    if validation_installed() {
        assert!(ctx.validation_messages().is_some(), "the validation layer is installed but was not enabled");
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn frames_whose_loops_the_driver_cut_are_an_error_from_take_ray_counts() {
    let ctx = common::context();
    if ctx.info.loop_iteration_limit.is_none() {
        eprintln!("{} ends no loops by force: nothing to check", ctx.info.name);
        return;
    }
    // The box with a stack of more triangles than the limit behind it (tests/render.rs): seen
    // from behind, each camera ray's leaf loop is cut; from inside, no loop comes near it.
    let (scene, camera, behind) = common::box_with_stack_behind(ctx.info.loop_iteration_limit.unwrap() as u32 + 1000);
    let mut renderer = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    let mut target = TestTarget::new(&ctx, vk::Format::R8G8B8A8_UNORM, 16, 12);
    let settings = RenderSettings { width: 16, height: 12, frames: 1, bounces: 5, seed: 3, accel: strahl::render::Accel::Bih, nodes: Default::default(), camera, tile: (8, 8) };
    let request = FrameRequest { bounces: 5, seed: 3, variant: Variant::of(&settings), samples: 1, ..FrameRequest::new(camera) };
    target.frame(&ctx, &mut renderer, vk::ImageLayout::UNDEFINED, &request);
    let rays = renderer.take_ray_counts().expect("the loops from inside are not cut");
    assert_eq!((rays.camera, rays.bounce), (16 * 12, 5 * 16 * 12));
    let seen = FrameRequest { camera: behind, ..request.clone() };
    target.frame(&ctx, &mut renderer, vk::ImageLayout::GENERAL, &seen);
    match renderer.take_ray_counts() {
        Err(strahl::Error::TooBig(why)) => assert!(why.contains("loop limiter") && why.contains("--accel bih"), "{why}"),
        other => panic!("expected the loop limiter's error, got {other:?}"),
    }
    // The counters were zeroed with the error: the next BIH frame counts alone.
    target.frame(&ctx, &mut renderer, vk::ImageLayout::GENERAL, &request);
    assert_eq!(renderer.take_ray_counts().unwrap().camera, 16 * 12);
    target.destroy(&ctx);
    renderer.release_targets().unwrap();
    drop(renderer);
    common::assert_validation_clean(&ctx);
}

#[test]
fn a_flattened_scene_refuses_to_move_instances() {
    let scene = scene("spheres2.toml");
    let params = BihParams { instances: strahl::bih::Instances::Flatten, ..BihParams::default() };
    let mut data = SceneData::build(&scene, &params).unwrap();
    let before = data.nodes.clone();
    let err = data.set_instance_transforms(&[(0, Mat4::IDENTITY)], &params).unwrap_err();
    assert!(err.to_string().contains("flattened") && err.to_string().contains("--bih-instances keep"), "{err}");
    assert_eq!(data.nodes, before, "nothing changed");
}
