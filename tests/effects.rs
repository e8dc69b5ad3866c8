//! Effect analysis and specialised pipelines (docs/effects.md).
//!
//! - the effect set of every seed scene and every model in ../shared/models;
//! - specialised and über renders agree statistically on every seed scene;
//! - the pipeline specialised for a diffuse-only scene has no dielectric path: a probe that
//!   poisons every path reaching the dielectric code counts zero even when rays hit glass
//!   (and, where the driver reports pipeline statistics, the instruction count drops);
//! - the bounce rules cut only rays that can't add radiance, and the image stays the same;
//! - the pipeline cache round-trips through a file and ignores corrupt or foreign ones.

mod common;

use std::path::{Path, PathBuf};

use glam::{Mat4, Vec3};
use strahl::bih::BihParams;
use strahl::gpu::pipeline_cache;
use strahl::render::{Accel, NodeMemory, RenderSettings, Renderer, SceneData};
use strahl::scene::effects::{EffectMode, Effects};
use strahl::scene::{Camera, Instance, Material, MaterialKind, PunctualLight, Scene};

const SEED_SCENES: [&str; 8] = ["base", "cube", "monkey", "spheres1", "spheres2", "spheres3", "spheres4", "spheres5"];

fn seed_scene(name: &str) -> Scene {
    Scene::load(format!("{}/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR")).as_ref()).unwrap()
}

fn effects(scene: &Scene) -> Effects {
    Effects::of(&SceneData::build(scene, &BihParams::default()).unwrap())
}

fn settings(camera: Camera, width: u32, height: u32, frames: u32, bounces: u32, seed: u32) -> RenderSettings {
    RenderSettings { width, height, frames, bounces, seed, accel: Accel::Bih, nodes: NodeMemory::Storage, camera, tile: (8, 8) }
}

#[test]
fn seed_scenes_have_the_expected_effects() {
    // All eight: a closed room lit by one two-triangle ceiling panel (two lights to choose from),
    // black environment, a mirror panel; flat boxes, smooth torus knot and spheres; glass spheres.
    let expected = [
        ("base", "diffuse mirror area-lights"),
        ("cube", "diffuse mirror area-lights"),
        ("monkey", "diffuse mirror smooth-normals area-lights"),
        ("spheres1", "diffuse mirror dielectric smooth-normals area-lights"),
        ("spheres2", "diffuse mirror dielectric smooth-normals area-lights"),
        ("spheres3", "diffuse mirror dielectric smooth-normals area-lights"),
        ("spheres4", "diffuse mirror dielectric smooth-normals area-lights"),
        ("spheres5", "diffuse mirror dielectric smooth-normals area-lights"),
    ];
    assert_eq!(expected.len(), SEED_SCENES.len());
    for (name, names) in expected {
        let e = effects(&seed_scene(name));
        assert_eq!(e.names().join(" "), names, "{name}");
        assert!(e.nee() && e.specular_chain() && e.can_hit_emitter() && e.can_gain_radiance(), "{name}: {e:?}");
        assert_eq!(e.useful_bounce_rays(5), 5, "{name}: area lights can be hit on every bounce");
    }
}

fn shared_models_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/models"))
}

/// Every .gltf/.glb of `model`, in all its variants.
fn model_files(model: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for variant in ["glTF", "glTF-Binary", "glTF-Embedded"] {
        let Ok(dir) = std::fs::read_dir(model.join(variant)) else { continue };
        for f in dir {
            let f = f.unwrap().path();
            if matches!(f.extension().and_then(|e| e.to_str()), Some("gltf") | Some("glb")) {
                files.push(f);
            }
        }
    }
    files.sort();
    files
}

#[test]
fn shared_models_have_the_expected_effects() {
    let dir = shared_models_dir();
    if !dir.is_dir() {
        eprintln!("skipping: {} is not present", dir.display());
        return;
    }
    // None has mirrors, glass or punctual lights. Without an emitter a model gets the white
    // default environment and nothing to sample (zero lights: "single-light", no NEE).
    let lit_by_sky = "diffuse smooth-normals environment single-light";
    let flat_lit_by_sky = "diffuse environment single-light";
    let textured_lit_by_sky = "diffuse textured smooth-normals environment single-light";
    let expected = [
        ("2CylinderEngine", lit_by_sky),
        ("Box", lit_by_sky),
        ("BoxInterleaved", lit_by_sky),
        ("BoxTextured", textured_lit_by_sky),
        // COLOR_0 is not modelled, so vertex colours are not an effect.
        ("BoxVertexColors", lit_by_sky),
        ("Cameras", flat_lit_by_sky),
        ("Duck", textured_lit_by_sky),
        // Emissive squares: area lights, so a black environment; one square is textured.
        ("EmissiveStrengthTest", "diffuse textured smooth-normals area-lights"),
        ("MeshPrimitiveModes", flat_lit_by_sky),
        ("SimpleMeshes", lit_by_sky),
        ("SimpleSparseAccessor", flat_lit_by_sky),
        ("TextureCoordinateTest", textured_lit_by_sky),
        ("Triangle", flat_lit_by_sky),
        ("TriangleWithoutIndices", flat_lit_by_sky),
    ];
    let mut models: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    models.sort();
    let listed: Vec<&str> = expected.iter().map(|e| e.0).collect();
    assert_eq!(models, listed, "every shared model has an expected effect set");
    let mut checked = 0;
    for (model, names) in expected {
        let files = model_files(&dir.join(model));
        assert!(!files.is_empty(), "{model}: no glTF file");
        for f in files {
            let e = effects(&Scene::load(&f).unwrap());
            assert_eq!(e.names().join(" "), names, "{}", f.display());
            assert!(!e.specular_chain(), "{}", f.display());
            checked += 1;
        }
    }
    assert!(checked >= 20, "checked {checked} files");
}

/// A closed box of albedo 0.5 seen from inside, lit only by `light` (or nothing), black outside.
fn lit_box(light: Option<PunctualLight>) -> Scene {
    let wall = Material { name: "wall".into(), kind: MaterialKind::Diffuse, base_color: Vec3::splat(0.5), ..Material::default() };
    Scene {
        meshes: vec![common::box_mesh(Vec3::splat(1.0), 0, true)],
        instances: vec![Instance { mesh: 0, object_to_world: Mat4::IDENTITY }],
        materials: vec![wall],
        lights: light.into_iter().collect(),
        cameras: vec![Camera::look_at(Vec3::new(0.1, 0.2, 0.5), Vec3::new(0.0, 0.0, -1.0), Vec3::Y, 1.2)],
        environment: Vec3::ZERO,
        ..Default::default()
    }
}

#[test]
fn effects_follow_what_the_scene_contains() {
    let point = PunctualLight::Point { position: Vec3::ZERO, intensity: Vec3::ONE };
    let e = effects(&lit_box(Some(point)));
    assert_eq!(e.names().join(" "), "diffuse point-lights single-light");
    assert!(e.nee() && !e.can_hit_emitter() && e.can_gain_radiance());
    assert_eq!((e.useful_bounce_rays(0), e.useful_bounce_rays(1), e.useful_bounce_rays(5)), (0, 0, 4));

    let sun = PunctualLight::Directional { direction: -Vec3::Y, irradiance: Vec3::ONE };
    let mut scene = lit_box(Some(sun));
    scene.lights.push(point);
    let e = effects(&scene);
    assert_eq!(e.names().join(" "), "diffuse point-lights directional-lights");

    // Nothing emits and the environment is black: no path can carry radiance.
    let e = effects(&lit_box(None));
    assert!(!e.can_gain_radiance());
    assert_eq!(e.useful_bounce_rays(5), 0);

    // Only materials some triangle uses count: an unused glass or textured material costs nothing.
    let mut scene = lit_box(Some(point));
    scene.materials.push(Material { name: "glass".into(), kind: MaterialKind::Dielectric, ..Material::default() });
    assert!(!effects(&scene).dielectric);
    scene.meshes[0].triangle_materials[0] = 1;
    assert!(effects(&scene).dielectric && effects(&scene).specular_chain());

    // The über-kernel is every effect; `Auto` is the scene's own set.
    assert_eq!(Effects::default(), Effects::all());
    assert_eq!(e.for_mode(EffectMode::All), Effects::all());
    assert_eq!(e.for_mode(EffectMode::Auto), e);
}

#[test]
fn specialised_and_uber_renders_agree_on_every_seed_scene() {
    // Statistical bound as in tests/reference.rs: per 4x4-pixel block and channel, the mean of
    // RUNS independent über renders (seeds 0..) and RUNS independent specialised ones (seeds
    // 1000..) agree to |z| < 6 under Welch's test; so do the whole-image means. Both estimators
    // are unbiased for the same integral, so only a difference in what they compute shows up.
    const RUNS: u32 = 12;
    let (w, h, frames, bounces) = (16, 12, 4, 5);
    let ctx = common::context();
    for name in SEED_SCENES {
        let scene = seed_scene(name);
        let camera = scene.camera(None).unwrap();
        let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
        assert_ne!(r.effects(), Effects::all(), "{name}: the default is specialised");
        let mut runs = [Vec::new(), Vec::new()];
        let mut same_seed = Vec::new();
        for (i, mode) in [EffectMode::All, EffectMode::Auto].into_iter().enumerate() {
            r.set_effect_mode(mode);
            for run in 0..RUNS {
                let seed = if mode == EffectMode::All { run } else { 1000 + run };
                let (img, stats) = r.render(&settings(camera, w, h, frames, bounces, seed), |_| {}).unwrap();
                assert_eq!(stats.non_finite_samples, 0, "{name} {mode:?}");
                runs[i].push(common::block_means(&img));
            }
            same_seed.push(r.render(&settings(camera, w, h, frames, bounces, 7), |_| {}).unwrap().0);
        }
        let (um, uv) = common::mean_and_var(&runs[0]);
        let (sm, sv) = common::mean_and_var(&runs[1]);
        let n = RUNS as f32;
        let mut worst = 0.0f32;
        for b in 0..um.len() {
            for c in 0..3 {
                let se = ((uv[b][c] + sv[b][c]) / n).sqrt().max(1e-6);
                let z = (sm[b][c] - um[b][c]) / se;
                worst = worst.max(z.abs());
                assert!(z.abs() < 6.0, "{name}: block {b} channel {c}: specialised {} vs über {} (z = {z})", sm[b][c], um[b][c]);
            }
        }
        let whole = |runs: &[Vec<Vec3>]| runs.iter().map(|r| vec![r.iter().sum::<Vec3>() / r.len() as f32]).collect::<Vec<_>>();
        let (u, uv1) = common::mean_and_var(&whole(&runs[0]));
        let (s, sv1) = common::mean_and_var(&whole(&runs[1]));
        let z = (s[0] - u[0]) / ((uv1[0] + sv1[0]) / n).max(Vec3::splat(1e-12)).powf(0.5);
        assert!(z.abs().max_element() < 6.0, "{name}: image means {} vs {} (z = {z})", s[0], u[0]);
        // Same seed: the specialised kernel draws the same random numbers, so the images differ
        // only by how the compiler rounds (reported, not asserted: that is the driver's business).
        let diff = same_seed[0].pixels.iter().zip(&same_seed[1].pixels).map(|(a, b)| (*a - *b).abs().max_element()).fold(0.0f32, f32::max);
        eprintln!("{name}: über {} specialised {} worst block |z| {worst:.2}, image z {z}; same seed max |diff| {diff}", u[0], s[0]);
    }
    common::assert_validation_clean(&ctx);
}

#[test]
fn the_diffuse_only_pipeline_lacks_the_dielectric_path() {
    let ctx = common::context();
    let glass = seed_scene("spheres1");
    // The same room with every material diffuse: a diffuse-only scene, and its effect set.
    let mut diffuse = glass.clone();
    for m in &mut diffuse.materials {
        m.kind = MaterialKind::Diffuse;
    }
    let diffuse_only = effects(&diffuse);
    assert!(diffuse_only.diffuse && !diffuse_only.mirror && !diffuse_only.dielectric, "{diffuse_only:?}");

    // Render the glass scene through three pipelines with the probe on. The probe turns every
    // path that reaches the dielectric code into a NaN sample, which the kernel counts.
    let camera = glass.camera(None).unwrap();
    let mut r = Renderer::new(&ctx, SceneData::build(&glass, &BihParams::default()).unwrap()).unwrap();
    let mut probe_hits = |effects: Effects| {
        r.set_effects(Effects { probe_dielectric: true, ..effects });
        r.render(&settings(camera, 32, 24, 2, 5, 3), |_| {}).unwrap().1.non_finite_samples
    };
    let uber = probe_hits(Effects::all());
    let own = probe_hits(effects(&glass));
    let without_glass = probe_hits(diffuse_only);
    eprintln!("paths reaching the dielectric code: über {uber}, specialised {own}, diffuse-only pipeline {without_glass}");
    assert!(uber > 0 && own > 0, "rays do reach the glass sphere");
    // Rays hit the glass just as often, yet no path ran the dielectric code: it is not there.
    assert_eq!(without_glass, 0);
    drop(r);
    common::assert_validation_clean(&ctx);
}

#[test]
fn pipeline_statistics_show_the_dielectric_code_gone_where_the_driver_reports_them() {
    use ash::vk;
    let ctx = common::context();
    let name = ash::khr::pipeline_executable_properties::NAME;
    let supported = unsafe { ctx.instance.enumerate_device_extension_properties(ctx.physical_device) }
        .unwrap()
        .iter()
        .any(|e| e.extension_name_as_c_str() == Ok(name));
    if !supported {
        eprintln!("skipping: {} does not offer {name:?} (lavapipe doesn't; NVIDIA does)", ctx.info.name);
        return;
    }
    // strahl's context doesn't enable the extension, so make a second device on the same GPU
    // with it, and every feature the GPU has (the kernel may need scalar layout, float64, ...).
    let mut f11 = vk::PhysicalDeviceVulkan11Features::default();
    let mut f12 = vk::PhysicalDeviceVulkan12Features::default();
    let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut f11).push_next(&mut f12);
    unsafe { ctx.instance.get_physical_device_features2(ctx.physical_device, &mut f2) };
    let mut exec = vk::PhysicalDevicePipelineExecutablePropertiesFeaturesKHR::default().pipeline_executable_info(true);
    let priorities = [1.0f32];
    let queues = [vk::DeviceQueueCreateInfo::default().queue_family_index(ctx.queue_family).queue_priorities(&priorities)];
    let extensions = [name.as_ptr()];
    let info = vk::DeviceCreateInfo::default().queue_create_infos(&queues).enabled_extension_names(&extensions).push_next(&mut f2).push_next(&mut exec);
    let device = unsafe { ctx.instance.create_device(ctx.physical_device, &info, None) }.unwrap();
    let pe = ash::khr::pipeline_executable_properties::Device::new(&ctx.instance, &device);

    use strahl::gpu::pipeline::{descriptor_type, spirv, BINDING_COUNT, PUSH_CONSTANT_BYTES};
    let bindings: Vec<_> = (0..BINDING_COUNT)
        .map(|b| vk::DescriptorSetLayoutBinding::default().binding(b).descriptor_type(descriptor_type(b)).descriptor_count(1).stage_flags(vk::ShaderStageFlags::COMPUTE))
        .collect();
    let set = unsafe { device.create_descriptor_set_layout(&vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings), None) }.unwrap();
    let ranges = [vk::PushConstantRange { stage_flags: vk::ShaderStageFlags::COMPUTE, offset: 0, size: PUSH_CONSTANT_BYTES }];
    let sets = [set];
    let layout = unsafe { device.create_pipeline_layout(&vk::PipelineLayoutCreateInfo::default().set_layouts(&sets).push_constant_ranges(&ranges), None) }.unwrap();
    let code = ash::util::read_spv(&mut std::io::Cursor::new(spirv::RENDER)).unwrap();
    let module = unsafe { device.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&code), None) }.unwrap();

    // Instruction-like statistics of the render kernel specialised for `effects`, by name.
    let statistics = |effects: Effects| -> Vec<(String, u64)> {
        let variant = strahl::render::Variant { effects, ..Default::default() };
        let spec = variant.specialization(32, false, strahl::bih::NodeLayout::Padded);
        let entries: Vec<vk::SpecializationMapEntry> =
            spec.iter().enumerate().map(|(i, &(id, _))| vk::SpecializationMapEntry { constant_id: id, offset: 4 * i as u32, size: 4 }).collect();
        let data: Vec<u8> = spec.iter().flat_map(|&(_, v)| v.to_ne_bytes()).collect();
        let spec_info = vk::SpecializationInfo::default().map_entries(&entries).data(&data);
        let stage = vk::PipelineShaderStageCreateInfo::default().stage(vk::ShaderStageFlags::COMPUTE).module(module).name(c"main").specialization_info(&spec_info);
        let info = [vk::ComputePipelineCreateInfo::default().flags(vk::PipelineCreateFlags::CAPTURE_STATISTICS_KHR).stage(stage).layout(layout)];
        let pipeline = unsafe { device.create_compute_pipelines(vk::PipelineCache::null(), &info, None) }.map_err(|e| e.1).unwrap()[0];
        let mut out = Vec::new();
        let executables = unsafe { pe.get_pipeline_executable_properties(&vk::PipelineInfoKHR::default().pipeline(pipeline)) }.unwrap();
        for index in 0..executables.len() as u32 {
            let stats = unsafe { pe.get_pipeline_executable_statistics(&vk::PipelineExecutableInfoKHR::default().pipeline(pipeline).executable_index(index)) }.unwrap();
            for s in stats {
                let value = match s.format {
                    vk::PipelineExecutableStatisticFormatKHR::UINT64 => unsafe { s.value.u64 },
                    vk::PipelineExecutableStatisticFormatKHR::INT64 => unsafe { s.value.i64 }.max(0) as u64,
                    _ => continue,
                };
                out.push((s.name_as_c_str().map(|c| c.to_string_lossy().into_owned()).unwrap_or_default(), value));
            }
        }
        unsafe { device.destroy_pipeline(pipeline, None) };
        out
    };
    let mut diffuse_room = seed_scene("spheres1");
    for m in &mut diffuse_room.materials {
        m.kind = MaterialKind::Diffuse;
    }
    let diffuse_only = effects(&diffuse_room);
    let uber = statistics(Effects::all());
    let without_glass = statistics(Effects { dielectric: false, ..Effects::all() });
    let specialised = statistics(diffuse_only);
    for ((name, u), ((_, g), (_, s))) in uber.iter().zip(without_glass.iter().zip(&specialised)) {
        eprintln!("{name:<40} über {u:>8}  über minus dielectric {g:>8}  diffuse-only scene {s:>8}");
    }
    unsafe {
        device.destroy_shader_module(module, None);
        device.destroy_pipeline_layout(layout, None);
        device.destroy_descriptor_set_layout(set, None);
        device.destroy_device(None);
    }
    // Drivers name it differently: "Instructions" (RADV), "Instruction Count", "Binary Size" or
    // "Code size" (NVIDIA, Intel report sizes); any of them measures the code that is left.
    let instructions = |stats: &[(String, u64)]| -> Option<u64> {
        let is_code = |n: &str| ["instruction", "binary size", "code size"].iter().any(|k| n.to_lowercase().contains(k));
        let found: Vec<u64> = stats.iter().filter(|(n, _)| is_code(n)).map(|s| s.1).collect();
        (!found.is_empty()).then(|| found.iter().sum())
    };
    match (instructions(&uber), instructions(&without_glass), instructions(&specialised)) {
        (Some(u), Some(g), Some(s)) => {
            assert!(g < u, "removing the dielectric path removes instructions ({g} vs {u})");
            assert!(s < u, "the diffuse-only scene's kernel is smaller than the über-kernel ({s} vs {u})");
        }
        _ => eprintln!("the driver reports no instruction count or code size; statistics printed above"),
    }
}

#[test]
fn bounce_rules_cut_only_rays_that_cannot_add_radiance() {
    let ctx = common::context();
    let n = 16 * 12 * 2u64; // pixels x frames
    // A point light inside a closed box, black outside: no surface emits, so the last continuation
    // ray of a path can only land somewhere NEE would need another bounce for (rule 2).
    let scene = lit_box(Some(PunctualLight::Point { position: Vec3::ZERO, intensity: Vec3::ONE }));
    let camera = scene.cameras[0];
    let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    for bounces in [1u32, 3] {
        let s = settings(camera, 16, 12, 2, bounces, 5);
        r.set_effect_mode(EffectMode::All);
        let (uber, us) = r.render(&s, |_| {}).unwrap();
        r.set_effect_mode(EffectMode::Auto);
        let (spec, ss) = r.render(&s, |_| {}).unwrap();
        // Every wall faces the light and never absorbs a path, so the counts are exact.
        assert_eq!((us.rays.camera, us.rays.bounce, us.rays.shadow), (n, bounces as u64 * n, bounces as u64 * n), "über, bounces {bounces}");
        assert_eq!((ss.rays.camera, ss.rays.bounce, ss.rays.shadow), (n, (bounces as u64 - 1) * n, bounces as u64 * n), "specialised, bounces {bounces}");
        // The same random numbers are drawn for what is kept, so the images agree to rounding.
        let (a, b) = (uber.mean(), spec.mean());
        eprintln!("bounces {bounces}: über {a} specialised {b}");
        assert!(((a - b).abs() / a.max(Vec3::splat(1e-6))).max_element() < 1e-3, "bounces {bounces}: {a} vs {b}");
    }
    drop(r);
    // Nothing emits and the outside is black (rule 1): the image is black without casting a ray.
    let scene = lit_box(None);
    let mut r = Renderer::new(&ctx, SceneData::build(&scene, &BihParams::default()).unwrap()).unwrap();
    let s = settings(camera, 16, 12, 2, 5, 5);
    let (img, stats) = r.render(&s, |_| {}).unwrap();
    assert_eq!(stats.rays.total(), 0);
    assert!(img.pixels.iter().all(|p| *p == Vec3::ZERO));
    r.set_effect_mode(EffectMode::All);
    let (img, stats) = r.render(&s, |_| {}).unwrap();
    assert!(stats.rays.total() > 0);
    assert!(img.pixels.iter().all(|p| *p == Vec3::ZERO), "the über-kernel agrees: black");
    drop(r);
    common::assert_validation_clean(&ctx);
}

#[test]
fn pipeline_cache_persists_and_ignores_corrupt_or_foreign_files() {
    let ctx = common::context();
    let dir = common::temp_dir("cache");
    let scene = seed_scene("cube");
    let camera = scene.camera(None).unwrap();
    let data = SceneData::build(&scene, &BihParams::default()).unwrap();
    let key = pipeline_cache::CacheKey::of(&ctx);
    let file = dir.join(key.file_name());
    let render_once = |expect_loaded: Option<usize>| -> usize {
        let mut r = Renderer::new(&ctx, data.clone()).unwrap();
        let loaded = r.use_disk_cache(&dir).unwrap();
        if let Some(e) = expect_loaded {
            assert_eq!(loaded, e);
        }
        let (img, _) = r.render(&settings(camera, 8, 8, 1, 2, 0), |_| {}).unwrap();
        assert!(img.mean().max_element() > 0.0);
        loaded
        // The renderer saves the cache as it drops.
    };
    // First run: no file yet; the drop writes one that parses as this device's.
    render_once(Some(0));
    let bytes = std::fs::read(&file).expect("the cache file is written");
    let blob = pipeline_cache::parse_file(&bytes, &key).expect("a valid cache file").to_vec();
    // Second run loads it whole.
    assert_eq!(render_once(None), blob.len());
    // A flipped byte, a truncation, or another device's header: ignored, and the run still works.
    let mut corrupt = bytes.clone();
    *corrupt.last_mut().unwrap() ^= 0x5a;
    std::fs::write(&file, &corrupt).unwrap();
    render_once(Some(0));
    std::fs::write(&file, &bytes[..bytes.len() - 1]).unwrap();
    render_once(Some(0));
    let mut foreign = blob.clone();
    foreign[8] ^= 0xff; // the vendor id in Vulkan's own header
    std::fs::write(&file, pipeline_cache::file_bytes(&foreign)).unwrap();
    assert!(pipeline_cache::parse_file(&std::fs::read(&file).unwrap(), &key).unwrap_err().contains("another device"));
    render_once(Some(0));
    std::fs::write(&file, b"not a cache").unwrap();
    render_once(Some(0));
    // Each of those runs rewrote a valid file atomically, with no temporary left behind.
    assert!(pipeline_cache::parse_file(&std::fs::read(&file).unwrap(), &key).is_ok());
    let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names.len(), 1, "{names:?}");
    let _ = std::fs::remove_dir_all(&dir);
    common::assert_validation_clean(&ctx);
}

#[test]
fn bench_effects_measures_both_kernels_of_every_scene() {
    use strahl::bench::effects::{self, EffectsScene};
    use strahl::bench::Measurement;
    let ctx = common::context();
    let scenes = vec![
        EffectsScene { name: "cube".into(), scene: seed_scene("cube") },
        EffectsScene { name: "point-lit box".into(), scene: lit_box(Some(PunctualLight::Point { position: Vec3::ZERO, intensity: Vec3::ONE })) },
    ];
    let options = Measurement { width: 16, height: 12, frames: 2, bounces: 3, repeats: 2, warmup_frames: 1 };
    let mut calls = Vec::new();
    let report = effects::run(&ctx, &options, &scenes, |done, total, name| calls.push((done, total, name.to_string()))).unwrap();
    assert_eq!(calls.first(), Some(&(0, 2, "cube".to_string())));
    assert_eq!(calls.last().map(|c| (c.0, c.1)), Some((2, 2)));
    assert_eq!(report.rows.len(), 2);
    for r in &report.rows {
        assert_eq!((r.uber_repeats_ms.len(), r.specialised_repeats_ms.len()), (2, 2));
        assert!(r.uber_ms_per_frame > 0.0 && r.specialised_ms_per_frame > 0.0 && r.gain.is_finite(), "{r:?}");
        assert!(((r.uber_ms_per_frame - r.specialised_ms_per_frame) / r.uber_ms_per_frame - r.gain).abs() < 1e-12);
    }
    let (cube, lit) = (&report.rows[0], &report.rows[1]);
    assert!(cube.effects.iter().any(|e| e == "area-lights") && lit.effects.iter().any(|e| e == "point-lights"));
    // Emitters can be hit in the cube: both kernels cast the same rays. In the point-lit box
    // (black outside, nothing emits) rule 2 drops the last continuation ray of every path.
    assert_eq!(cube.uber_rays, cube.specialised_rays);
    let pixels = 16 * 12 * 2;
    assert_eq!(lit.uber_rays - lit.specialised_rays, pixels, "one continuation ray fewer per path");
    let md = report.markdown("strahl bench --effects");
    assert_eq!(md.lines().filter(|l| l.starts_with("| cube |") || l.starts_with("| point-lit box |")).count(), 2);
    common::assert_validation_clean(&ctx);
}
