//! A tiny host "engine" that embeds strahl on its own Vulkan device, headless.
//!
//! The host creates its own instance, device, queue and gpu-allocator `Allocator`, enabling what
//! `strahl::embed` says it must; hands them to strahl with `Context::from_raw` (keeping
//! ownership); records strahl's path-tracing pass into its own command buffers every frame; and
//! then runs a compute pass of its own (a per-row luminance sum, written in WGSL and compiled by
//! naga) over the traced image, plus a copy of the image into its own buffer. Halfway it moves
//! an object (only the object BIH is rebuilt) and the accumulation restarts.
//!
//! ```sh
//! cargo run --release --example embed [SCENE]
//! STRAHL_VALIDATION=1 cargo run --release --example embed   # with the Khronos validation layer
//! ```
//!
//! `tests/embed.rs` runs [`run`] under the validation layer and checks its report.

use std::error::Error;
use std::ffi::c_void;
use std::path::Path;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};

use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme, Allocator, AllocatorCreateDesc};
use gpu_allocator::MemoryLocation;
use strahl::bih::BihParams;
use strahl::embed::{required_device_extensions, DeviceFeatures, FrameRequest, Target};
use strahl::gpu::{Context, RawContext};
use strahl::render::{Image, RenderSettings, Renderer, SceneData, Variant};
use strahl::scene::Scene;

type AnyResult<T> = Result<T, Box<dyn Error>>;

/// The host's own compute pass: the luminance of every row of the traced image, summed.
const ROW_LUMINANCE_WGSL: &str = r#"
@group(0) @binding(0) var traced: texture_storage_2d<rgba32float, read>;
struct Rows { sums: array<f32> };
@group(0) @binding(1) var<storage, read_write> rows: Rows;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let size = textureDimensions(traced);
    if (id.x >= size.y) {
        return;
    }
    var total = 0.0;
    for (var x = 0u; x < size.x; x++) {
        let c = textureLoad(traced, vec2<u32>(x, id.x));
        total += dot(c.rgb, vec3<f32>(0.2126, 0.7152, 0.0722));
    }
    rows.sums[id.x] = total;
}
"#;

/// What the example host did and saw.
#[derive(Debug)]
pub struct EmbedReport {
    /// Samples per pixel accumulated before the object moved.
    pub frames: u32,
    /// Mean luminance from the host's own compute pass over the traced image.
    pub host_mean_luminance: f64,
    /// The traced image as the host copied it into its own buffer (before the move).
    pub traced: Image,
    /// The same view rendered offline by strahl (`Renderer::render`) on the host's device.
    pub offline: Image,
    /// Whether the first `record` after the move restarted the accumulation.
    pub restarted_after_move: bool,
    /// Mean luminance (host pass) after the move.
    pub moved_mean_luminance: f64,
    /// Validation errors strahl's messenger counted while strahl ran (None: no layer).
    pub strahl_validation_errors: Option<u32>,
    /// Validation errors the host's own messenger counted over the whole run, teardown included.
    pub host_validation_errors: Option<u32>,
}

/// Options of [`run`].
#[derive(Clone, Debug)]
pub struct EmbedOptions {
    pub scene: std::path::PathBuf,
    pub width: u32,
    pub height: u32,
    /// Host frames before and after the move; each adds `samples_per_frame` samples.
    pub frames: u32,
    pub samples_per_frame: u32,
    /// Enable the validation layer when it is installed.
    pub validation: bool,
}

impl Default for EmbedOptions {
    fn default() -> Self {
        EmbedOptions {
            scene: Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cube.toml"),
            width: 64,
            height: 48,
            frames: 4,
            samples_per_frame: 2,
            validation: std::env::var("STRAHL_VALIDATION").is_ok_and(|v| v != "0" && !v.is_empty()),
        }
    }
}

static HOST_ERRORS: AtomicU32 = AtomicU32::new(0);

unsafe extern "system" fn host_messenger(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    _user: *mut c_void,
) -> vk::Bool32 {
    if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
        HOST_ERRORS.fetch_add(1, Ordering::Relaxed);
        let message = unsafe { (*data).message_as_c_str() }.map(|m| m.to_string_lossy().into_owned()).unwrap_or_default();
        eprintln!("host: validation error: {message}");
    }
    vk::FALSE
}

/// The host's Vulkan objects: what an engine has before it knows about strahl.
struct Host {
    entry: ash::Entry,
    instance: ash::Instance,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    physical_device: vk::PhysicalDevice,
    device: ash::Device,
    features: DeviceFeatures,
    queue_family: u32,
    queue: vk::Queue,
    allocator: Option<Arc<Mutex<Allocator>>>,
}

impl Host {
    fn new(validation: bool) -> AnyResult<Host> {
        let entry = unsafe { ash::Entry::load()? };
        let layer = c"VK_LAYER_KHRONOS_validation";
        let has_layer = unsafe { entry.enumerate_instance_layer_properties()? }.iter().any(|l| l.layer_name_as_c_str() == Ok(layer));
        let validation = validation && has_layer;
        let layers: Vec<*const i8> = if validation { vec![layer.as_ptr()] } else { vec![] };
        let extensions = [ash::ext::debug_utils::NAME.as_ptr()];
        let app = vk::ApplicationInfo::default().application_name(c"strahl embed example").api_version(vk::API_VERSION_1_2);
        let instance = unsafe {
            entry.create_instance(&vk::InstanceCreateInfo::default().application_info(&app).enabled_layer_names(&layers).enabled_extension_names(&extensions), None)?
        };
        let debug = if validation {
            let di = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING)
                .message_type(vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION | vk::DebugUtilsMessageTypeFlagsEXT::GENERAL)
                .pfn_user_callback(Some(host_messenger));
            let m = unsafe { di.create_debug_utils_messenger(&info, None)? };
            Some((di, m))
        } else {
            None
        };

        // The first device that can run strahl, and a compute queue family on it.
        let mut chosen = None;
        for pd in unsafe { instance.enumerate_physical_devices()? } {
            let supported = unsafe { DeviceFeatures::supported(&instance, pd) };
            if let Ok(features) = DeviceFeatures::to_enable(&supported) {
                let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
                if let Some(family) = families.iter().position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE)) {
                    chosen = Some((pd, features, family as u32));
                    break;
                }
            }
        }
        let (physical_device, features, queue_family) = chosen.ok_or("no Vulkan device can run strahl")?;

        // The host enables what strahl asks for (plus whatever it needs itself).
        let device_extensions: Vec<*const i8> = required_device_extensions().iter().map(|e| e.as_ptr()).collect();
        let core = features.core();
        let mut vulkan12 = features.vulkan12();
        let priorities = [1.0];
        let queues = [vk::DeviceQueueCreateInfo::default().queue_family_index(queue_family).queue_priorities(&priorities)];
        let info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queues)
            .enabled_extension_names(&device_extensions)
            .enabled_features(&core)
            .push_next(&mut vulkan12);
        let device = unsafe { instance.create_device(physical_device, &info, None)? };
        let queue = unsafe { device.get_device_queue(queue_family, 0) };
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: instance.clone(),
            device: device.clone(),
            physical_device,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        })?;
        Ok(Host { entry, instance, debug, physical_device, device, features, queue_family, queue, allocator: Some(Arc::new(Mutex::new(allocator))) })
    }

    fn allocator(&self) -> std::sync::MutexGuard<'_, Allocator> {
        self.allocator.as_ref().unwrap().lock().unwrap()
    }

    fn buffer(&self, name: &str, size: u64, usage: vk::BufferUsageFlags, location: MemoryLocation) -> AnyResult<(vk::Buffer, Allocation)> {
        let buffer = unsafe { self.device.create_buffer(&vk::BufferCreateInfo::default().size(size).usage(usage), None)? };
        let requirements = unsafe { self.device.get_buffer_memory_requirements(buffer) };
        let allocation = self.allocator().allocate(&AllocationCreateDesc { name, requirements, location, linear: true, allocation_scheme: AllocationScheme::GpuAllocatorManaged })?;
        unsafe { self.device.bind_buffer_memory(buffer, allocation.memory(), allocation.offset())? };
        Ok((buffer, allocation))
    }

    fn destroy(mut self) {
        unsafe {
            // The host's allocator goes before its device: strahl dropped its reference already.
            let allocator = self.allocator.take().unwrap();
            drop(Arc::try_unwrap(allocator).unwrap_or_else(|_| panic!("strahl released the host's allocator")));
            self.device.destroy_device(None);
            if let Some((di, m)) = self.debug.take() {
                di.destroy_debug_utils_messenger(m, None);
            }
            self.instance.destroy_instance(None);
        }
        drop(self.entry);
    }
}

/// The host's compute pipeline from WGSL, through naga.
fn host_pipeline(device: &ash::Device) -> AnyResult<(vk::DescriptorSetLayout, vk::PipelineLayout, vk::Pipeline)> {
    let module = naga::front::wgsl::parse_str(ROW_LUMINANCE_WGSL)?;
    let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all()).validate(&module)?;
    let options = naga::back::spv::Options { lang_version: (1, 3), ..Default::default() };
    let words = naga::back::spv::write_vec(&module, &info, &options, None)?;
    let shader = unsafe { device.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None)? };
    let bindings = [
        vk::DescriptorSetLayoutBinding::default().binding(0).descriptor_type(vk::DescriptorType::STORAGE_IMAGE).descriptor_count(1).stage_flags(vk::ShaderStageFlags::COMPUTE),
        vk::DescriptorSetLayoutBinding::default().binding(1).descriptor_type(vk::DescriptorType::STORAGE_BUFFER).descriptor_count(1).stage_flags(vk::ShaderStageFlags::COMPUTE),
    ];
    let set_layout = unsafe { device.create_descriptor_set_layout(&vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings), None)? };
    let set_layouts = [set_layout];
    let layout = unsafe { device.create_pipeline_layout(&vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts), None)? };
    let stage = vk::PipelineShaderStageCreateInfo::default().stage(vk::ShaderStageFlags::COMPUTE).module(shader).name(c"main");
    let pipeline = unsafe { device.create_compute_pipelines(vk::PipelineCache::null(), &[vk::ComputePipelineCreateInfo::default().stage(stage).layout(layout)], None) }
        .map_err(|(_, e)| e)?[0];
    unsafe { device.destroy_shader_module(shader, None) };
    Ok((set_layout, layout, pipeline))
}

/// Runs the example host: see the file's documentation.
pub fn run(options: &EmbedOptions) -> AnyResult<EmbedReport> {
    HOST_ERRORS.store(0, Ordering::Relaxed);
    let host = Host::new(options.validation)?;
    let validation = host.debug.is_some();
    let (w, h) = (options.width, options.height);

    // strahl on the host's objects; the host keeps them (and its allocator).
    let raw = RawContext {
        entry: host.entry.clone(),
        instance: host.instance.clone(),
        physical_device: host.physical_device,
        device: host.device.clone(),
        features: host.features,
        queue_family: host.queue_family,
        queue: host.queue,
        allocator: host.allocator.clone(),
        debug_utils: true,
        validation,
    };
    // SAFETY: the handles are the host's live objects, created with `features` enabled; the host
    // submits to `queue` from this thread only and destroys its objects after the context.
    let ctx = unsafe { Context::from_raw(raw)? };

    let scene = Scene::load(&options.scene)?;
    let camera = scene.camera(None)?;
    let bih = BihParams::default();
    let mut renderer = Renderer::new(&ctx, SceneData::build(&scene, &bih)?)?;
    let settings = RenderSettings {
        width: w,
        height: h,
        frames: options.frames * options.samples_per_frame,
        bounces: 3,
        seed: 7,
        accel: Default::default(),
        nodes: Default::default(),
        camera,
        tile: (8, 8),
    };
    let request = FrameRequest { bounces: settings.bounces, seed: settings.seed, variant: Variant::of(&settings), samples: options.samples_per_frame, ..FrameRequest::new(camera) };

    // The host's resources: the traced image, its own pass, a readback of both.
    let d = &host.device;
    let image = unsafe {
        d.create_image(
            &vk::ImageCreateInfo::default()
                .image_type(vk::ImageType::TYPE_2D)
                .format(vk::Format::R32G32B32A32_SFLOAT)
                .extent(vk::Extent3D { width: w, height: h, depth: 1 })
                .mip_levels(1)
                .array_layers(1)
                .samples(vk::SampleCountFlags::TYPE_1)
                .tiling(vk::ImageTiling::OPTIMAL)
                .usage(vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC),
            None,
        )?
    };
    let requirements = unsafe { d.get_image_memory_requirements(image) };
    let image_memory = host.allocator().allocate(&AllocationCreateDesc {
        name: "host traced image",
        requirements,
        location: MemoryLocation::GpuOnly,
        linear: false,
        allocation_scheme: AllocationScheme::GpuAllocatorManaged,
    })?;
    unsafe { d.bind_image_memory(image, image_memory.memory(), image_memory.offset())? };
    let range = vk::ImageSubresourceRange { aspect_mask: vk::ImageAspectFlags::COLOR, base_mip_level: 0, level_count: 1, base_array_layer: 0, layer_count: 1 };
    let view = unsafe {
        d.create_image_view(&vk::ImageViewCreateInfo::default().image(image).view_type(vk::ImageViewType::TYPE_2D).format(vk::Format::R32G32B32A32_SFLOAT).subresource_range(range), None)?
    };
    let (rows, mut rows_memory) = host.buffer("host row sums", h as u64 * 4, vk::BufferUsageFlags::STORAGE_BUFFER, MemoryLocation::GpuToCpu)?;
    let (readback, mut readback_memory) = host.buffer("host readback", w as u64 * h as u64 * 16, vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuToCpu)?;
    let (set_layout, pipeline_layout, pipeline) = host_pipeline(d)?;
    let pool_sizes = [
        vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_IMAGE, descriptor_count: 1 },
        vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_BUFFER, descriptor_count: 1 },
    ];
    let descriptor_pool = unsafe { d.create_descriptor_pool(&vk::DescriptorPoolCreateInfo::default().max_sets(1).pool_sizes(&pool_sizes), None)? };
    let set_layouts = [set_layout];
    let set = unsafe { d.allocate_descriptor_sets(&vk::DescriptorSetAllocateInfo::default().descriptor_pool(descriptor_pool).set_layouts(&set_layouts))?[0] };
    let image_info = [vk::DescriptorImageInfo { sampler: vk::Sampler::null(), image_view: view, image_layout: vk::ImageLayout::GENERAL }];
    let buffer_info = [vk::DescriptorBufferInfo { buffer: rows, offset: 0, range: vk::WHOLE_SIZE }];
    let writes = [
        vk::WriteDescriptorSet::default().dst_set(set).dst_binding(0).descriptor_type(vk::DescriptorType::STORAGE_IMAGE).image_info(&image_info),
        vk::WriteDescriptorSet::default().dst_set(set).dst_binding(1).descriptor_type(vk::DescriptorType::STORAGE_BUFFER).buffer_info(&buffer_info),
    ];
    unsafe { d.update_descriptor_sets(&writes, &[]) };
    let command_pool = unsafe { d.create_command_pool(&vk::CommandPoolCreateInfo::default().queue_family_index(host.queue_family).flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER), None)? };
    let cmd = unsafe { d.allocate_command_buffers(&vk::CommandBufferAllocateInfo::default().command_pool(command_pool).command_buffer_count(1))?[0] };
    let fence = unsafe { d.create_fence(&vk::FenceCreateInfo::default(), None)? };

    // One host frame: strahl's pass, then the host's compute pass and copy, then wait.
    let mut first_frame = true;
    let mut frame = |renderer: &mut Renderer, request: &FrameRequest| -> AnyResult<(bool, f64)> {
        unsafe {
            d.reset_command_buffer(cmd, vk::CommandBufferResetFlags::empty())?;
            d.begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT))?;
            let target = Target { image, view, extent: vk::Extent2D { width: w, height: h }, layout: if first_frame { vk::ImageLayout::UNDEFINED } else { vk::ImageLayout::GENERAL } };
            // SAFETY: `cmd` is recording, outside a render pass, and goes to the context's queue
            // in recording order; the image lives until the fence below signals.
            let recorded = renderer.record(cmd, &target, request)?;
            first_frame = false;
            // The contract: strahl leaves the image in GENERAL, written by COMPUTE_SHADER.
            let after_strahl = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::SHADER_WRITE).dst_access_mask(vk::AccessFlags::SHADER_READ | vk::AccessFlags::TRANSFER_READ)];
            d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::COMPUTE_SHADER, vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                vk::DependencyFlags::empty(), &after_strahl, &[], &[]);
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, pipeline);
            d.cmd_bind_descriptor_sets(cmd, vk::PipelineBindPoint::COMPUTE, pipeline_layout, 0, &[set], &[]);
            d.cmd_dispatch(cmd, h.div_ceil(64), 1, 1);
            let region = vk::BufferImageCopy {
                buffer_offset: 0,
                buffer_row_length: 0,
                buffer_image_height: 0,
                image_subresource: vk::ImageSubresourceLayers { aspect_mask: vk::ImageAspectFlags::COLOR, mip_level: 0, base_array_layer: 0, layer_count: 1 },
                image_offset: vk::Offset3D::default(),
                image_extent: vk::Extent3D { width: w, height: h, depth: 1 },
            };
            d.cmd_copy_image_to_buffer(cmd, image, vk::ImageLayout::GENERAL, readback, &[region]);
            let to_host = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE).dst_access_mask(vk::AccessFlags::HOST_READ)];
            d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::HOST,
                vk::DependencyFlags::empty(), &to_host, &[], &[]);
            d.end_command_buffer(cmd)?;
            d.queue_submit(host.queue, &[vk::SubmitInfo::default().command_buffers(&[cmd])], fence)?;
            d.wait_for_fences(&[fence], true, u64::MAX)?;
            d.reset_fences(&[fence])?;
            let sums: &[f32] = bytemuck::cast_slice(&rows_memory.mapped_slice_mut().ok_or("row sums not mapped")?[..h as usize * 4]);
            let mean = sums.iter().map(|&s| s as f64).sum::<f64>() / (w as f64 * h as f64);
            Ok((recorded.restarted, mean))
        }
    };

    let mut host_mean = 0.0;
    for _ in 0..options.frames {
        host_mean = frame(&mut renderer, &request)?.1;
    }
    let frames = renderer.accumulated_frames();
    let bytes = readback_memory.mapped_slice_mut().ok_or("readback not mapped")?;
    let texels: &[[f32; 4]] = bytemuck::cast_slice(&bytes[..w as usize * h as usize * 16]);
    let traced = Image { width: w, height: h, pixels: texels.iter().map(|t| glam::Vec3::new(t[0], t[1], t[2])).collect() };

    // The same view offline, on the host's device (the fence above made strahl idle).
    let (offline, _) = renderer.render(&settings, |_| {})?;

    // Move the first object up a little: the object BIH is rebuilt, the rest stays.
    let moved = glam::Mat4::from_translation(glam::Vec3::new(0.0, 0.05 * renderer.data().bounds.extent().length(), 0.0)) * scene.instances[0].object_to_world;
    renderer.set_instance_transforms(&[(0, moved)], &bih)?;
    let (restarted_after_move, _) = frame(&mut renderer, &request)?;
    let mut moved_mean = 0.0;
    for _ in 1..options.frames {
        moved_mean = frame(&mut renderer, &request)?.1;
    }

    let strahl_validation_errors = ctx.validation_messages().map(|(errors, _)| errors);
    drop(renderer);
    drop(ctx);
    unsafe {
        d.destroy_fence(fence, None);
        d.destroy_command_pool(command_pool, None);
        d.destroy_descriptor_pool(descriptor_pool, None);
        d.destroy_pipeline(pipeline, None);
        d.destroy_pipeline_layout(pipeline_layout, None);
        d.destroy_descriptor_set_layout(set_layout, None);
        d.destroy_image_view(view, None);
        d.destroy_image(image, None);
        d.destroy_buffer(rows, None);
        d.destroy_buffer(readback, None);
    }
    {
        let mut a = host.allocator();
        a.free(image_memory)?;
        a.free(rows_memory)?;
        a.free(readback_memory)?;
    }
    host.destroy();
    let host_validation_errors = validation.then(|| HOST_ERRORS.load(Ordering::Relaxed));
    Ok(EmbedReport {
        frames,
        host_mean_luminance: host_mean,
        traced,
        offline,
        restarted_after_move,
        moved_mean_luminance: moved_mean,
        strahl_validation_errors,
        host_validation_errors,
    })
}

#[allow(dead_code)]
fn main() {
    let mut options = EmbedOptions::default();
    if let Some(scene) = std::env::args().nth(1) {
        options.scene = scene.into();
    }
    match run(&options) {
        Ok(r) => {
            let luminance = |c: glam::Vec3| c.dot(glam::Vec3::new(0.2126, 0.7152, 0.0722)) as f64;
            let offline_mean = r.offline.pixels.iter().map(|&c| luminance(c)).sum::<f64>() / r.offline.pixels.len() as f64;
            println!("embedded strahl: {} samples/pixel; mean luminance {:.5} (host pass), {:.5} (strahl offline)", r.frames, r.host_mean_luminance, offline_mean);
            println!("after moving an object: restarted {}, mean luminance {:.5}", r.restarted_after_move, r.moved_mean_luminance);
            println!("validation errors: strahl {:?}, host {:?}", r.strahl_validation_errors, r.host_validation_errors);
        }
        Err(e) => {
            eprintln!("embed example: {e}");
            std::process::exit(1);
        }
    }
}
