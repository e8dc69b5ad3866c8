//! Embedding strahl in a host engine: what the host must enable, and recording into its frames.
//!
//! A host creates its own Vulkan instance and device with [`required_device_extensions`] and
//! [`required_features`] enabled, wraps them in a [`Context`] with [`Context::from_raw`]
//! (ownership stays with the host), builds a [`Renderer`] as usual and then, every frame, calls
//! [`Renderer::record`] to record strahl's path-tracing pass into one of its own command buffers.
//! The pass adds samples to a progressive accumulation and writes the running average into the
//! host's storage image, which the host then uses in its own passes.
//!
//! # The layout and synchronisation contract of [`Renderer::record`]
//!
//! - **Where:** outside a render pass, in a command buffer that is submitted to the queue the
//!   [`Context`] was given (strahl's internal buffers are synchronised with pipeline barriers,
//!   which order work on one queue only). Command buffers recorded by `record` must execute in the
//!   order they were recorded.
//! - **Before:** the target image is in [`Target::layout`], which must be `GENERAL` or
//!   `UNDEFINED` (the latter discards its contents). strahl's first access to the target is an
//!   image barrier from `ALL_COMMANDS` / `MEMORY_WRITE` to `COMPUTE_SHADER` / `SHADER_WRITE` that
//!   also moves it to `GENERAL`, so every earlier use of the image on the queue, by strahl or by
//!   the host, is complete before strahl writes it. The host need not synchronise anything else.
//! - **During:** strahl binds its own compute pipelines, descriptor sets and push constants (the
//!   host must rebind its own afterwards), updates its frame constants with `vkCmdUpdateBuffer`
//!   and dispatches compute work; all of its buffers are private to it.
//! - **The sort (every [`crate::render::Assign`] but `Tiles`):** after each sample's render
//!   dispatch strahl records its radix sort ([`crate::render::sort`], global: 3 dispatches per
//!   8-bit digit, plus a copy for an odd count; local: 1 dispatch) of that sample's per-pixel
//!   keys into the permutation the next sample runs in, whether that sample is in this call
//!   or in the next one. All of it is `COMPUTE_SHADER` work on strahl's private buffers, plus,
//!   when the accumulation restarts, a `vkCmdCopyBuffer` (`TRANSFER`) that seeds the
//!   permutation with tile order. What strahl waits on: at the start of every call a global
//!   memory barrier `COMPUTE_SHADER | TRANSFER` / `SHADER_WRITE | TRANSFER_WRITE` →
//!   `TRANSFER` / `TRANSFER_WRITE` (the earlier calls' kernels and sorts are done with the
//!   permutation and constants before they are overwritten), then one `TRANSFER |
//!   COMPUTE_SHADER` / `TRANSFER_WRITE | SHADER_WRITE` → `COMPUTE_SHADER` / `UNIFORM_READ |
//!   SHADER_READ | SHADER_WRITE` (the seed, the constants and the last call's sorted
//!   permutation are visible to the first render dispatch); after each render dispatch, each
//!   sort dispatch and each sort, `COMPUTE_SHADER` / `SHADER_WRITE` → `COMPUTE_SHADER` /
//!   `SHADER_READ | SHADER_WRITE`. What it leaves behind: the sorted keys and permutation in
//!   its own buffers, last written by `COMPUTE_SHADER` / `SHADER_WRITE` and already covered by
//!   a compute → compute barrier recorded before the resolve; the next call's leading barriers
//!   pick them up. The host adds nothing for the sort, and must only keep the order rule
//!   above, since the permutation carries from one recorded frame to the next. These are
//!   global memory barriers, so they also order the host's own compute and transfer work on
//!   the queue around strahl's; the host must not rely on that.
//! - **After:** the target is in `GENERAL`, written by the `COMPUTE_SHADER` stage with
//!   `SHADER_WRITE` access. strahl emits no trailing barrier: the host makes the write visible to
//!   its consumer (e.g. `COMPUTE_SHADER` → `COMPUTE_SHADER`, `SHADER_WRITE` → `SHADER_READ`, or
//!   `TRANSFER_READ` with a transition to `TRANSFER_SRC_OPTIMAL` for a blit).
//! - **Formats:** any color format with `STORAGE_IMAGE` support; the image needs
//!   `VK_IMAGE_USAGE_STORAGE_BIT`. `R32G32B32A32_SFLOAT` gets linear radiance; with
//!   [`FrameRequest::tone_map`] an 8-bit UNORM image gets the same tone map as strahl's PNGs.
//!
//! Calls that replace GPU resources ([`Renderer::resize`], [`Renderer::release_targets`],
//! [`Renderer::set_instance_transforms`], and the synchronous [`Renderer::render`] and
//! [`Renderer::trace`]) must only be made while no command buffer recorded by `record` is
//! pending on the GPU (e.g. after waiting for the host's frame fence). So must the first
//! `record` with a reassigning strategy on a renderer (after [`Renderer::set_assignment`]),
//! which creates the sort's pipelines and buffers and binds them into strahl's descriptor
//! set; `resize` keeps the sort big enough, and later switches of strategy or sort scope need
//! nothing but a restarted accumulation.

use std::ffi::CStr;

use ash::vk;
use glam::{Mat4, Vec3, Vec4};

use crate::bih::{self, BihParams};
use crate::error::{Error, Result, VkContext};
use crate::geometry::Aabb;
use crate::gpu::pipeline::{compute_pipeline, spirv, Layouts, PUSH_CONSTANT_BYTES};
use crate::gpu::{Buffer, Context};
use crate::layout::{binding, light, FrameParams, GpuInstance, RayCounters};
use crate::render::renderer::RayTotals;
use crate::render::scene_data::{check_transform, placed_instance};
use crate::render::sort::SortScope;
use crate::render::{Assign, Renderer, SceneData, Variant};
use crate::scene::Camera;

/// The Vulkan API version strahl needs (the `scalar` block layout is core in 1.2).
pub const REQUIRED_API_VERSION: u32 = vk::API_VERSION_1_2;

/// How many distinct target image views [`Renderer::record`] can write before
/// [`Renderer::release_targets`] must be called (e.g. one per swapchain image).
pub const MAX_TARGETS: u32 = 8;

/// Device extensions a host must enable for strahl: none beyond Vulkan 1.2 core.
///
/// Instance extensions are optional: with `VK_EXT_debug_utils` enabled (and
/// [`crate::gpu::context::RawContext::debug_utils`] set) strahl names its objects and labels its
/// passes.
pub fn required_device_extensions() -> &'static [&'static CStr] {
    &[]
}

/// Device features strahl reads or needs. [`required_features`] says which to enable.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DeviceFeatures {
    /// Vulkan 1.2 `scalarBlockLayout`: required (every shared buffer uses the scalar layout).
    pub scalar_block_layout: bool,
    /// `shaderStorageImageWriteWithoutFormat`: required by [`Renderer::record`], whose resolve
    /// kernel writes float and UNORM targets alike.
    pub shader_storage_image_write_without_format: bool,
    /// Vulkan 1.2 `hostQueryReset`: optional.
    pub host_query_reset: bool,
    /// `shaderFloat64`: optional (robustness variants that recompute edge functions in f64).
    pub shader_float64: bool,
    /// `pipelineStatisticsQuery`: optional (profiling).
    pub pipeline_statistics_query: bool,
    /// `subgroupSizeControl` and `computeFullSubgroups` (VK_EXT_subgroup_size_control or Vulkan 1.3), both enabled: optional (required subgroup sizes). Not set by `supported`, `core` or `vulkan12`: a host that enabled them sets it.
    pub subgroup_size_control: bool,
    /// VK_KHR_shader_clock's `shaderSubgroupClock`, enabled: optional (the divergence counters'
    /// clock ticks per ray). Not set by `supported`, `core` or `vulkan12`: a host that enabled
    /// the extension and feature sets it.
    pub shader_subgroup_clock: bool,
}

impl DeviceFeatures {
    /// The features strahl cannot run without, all other fields false.
    pub fn required() -> DeviceFeatures {
        DeviceFeatures { scalar_block_layout: true, shader_storage_image_write_without_format: true, ..DeviceFeatures::default() }
    }

    /// What `physical_device` supports of these features.
    ///
    /// # Safety
    /// `physical_device` must have been enumerated from `instance`, which must be a Vulkan 1.1
    /// or newer instance (`vkGetPhysicalDeviceFeatures2` is called).
    pub unsafe fn supported(instance: &ash::Instance, physical_device: vk::PhysicalDevice) -> DeviceFeatures {
        let mut f12 = vk::PhysicalDeviceVulkan12Features::default();
        let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut f12);
        unsafe { instance.get_physical_device_features2(physical_device, &mut f2) };
        let f = f2.features;
        let _ = f2;
        DeviceFeatures {
            scalar_block_layout: f12.scalar_block_layout == vk::TRUE,
            shader_storage_image_write_without_format: f.shader_storage_image_write_without_format == vk::TRUE,
            host_query_reset: f12.host_query_reset == vk::TRUE,
            shader_float64: f.shader_float64 == vk::TRUE,
            pipeline_statistics_query: f.pipeline_statistics_query == vk::TRUE,
            subgroup_size_control: false,
            shader_subgroup_clock: false,
        }
    }

    /// The required features plus every optional one `supported` has; an error naming the
    /// first required feature `supported` lacks.
    pub fn to_enable(supported: &DeviceFeatures) -> Result<DeviceFeatures> {
        if !supported.scalar_block_layout {
            return Err(Error::NoDevice("the device lacks scalarBlockLayout, which strahl's buffer layouts need".into()));
        }
        if !supported.shader_storage_image_write_without_format {
            return Err(Error::NoDevice("the device lacks shaderStorageImageWriteWithoutFormat, which Renderer::record needs".into()));
        }
        Ok(*supported)
    }

    /// Whether every feature set in `self` is also set in `other`.
    pub fn is_subset_of(&self, other: &DeviceFeatures) -> bool {
        let pairs = [
            (self.scalar_block_layout, other.scalar_block_layout),
            (self.shader_storage_image_write_without_format, other.shader_storage_image_write_without_format),
            (self.host_query_reset, other.host_query_reset),
            (self.shader_float64, other.shader_float64),
            (self.pipeline_statistics_query, other.pipeline_statistics_query),
            (self.subgroup_size_control, other.subgroup_size_control),
            (self.shader_subgroup_clock, other.shader_subgroup_clock),
        ];
        pairs.iter().all(|&(a, b)| !a || b)
    }

    /// The Vulkan 1.0 feature struct with these features set (chain it or pass it as
    /// `VkDeviceCreateInfo::pEnabledFeatures`); the host ORs in its own features.
    pub fn core(&self) -> vk::PhysicalDeviceFeatures {
        vk::PhysicalDeviceFeatures::default()
            .shader_storage_image_write_without_format(self.shader_storage_image_write_without_format)
            .shader_float64(self.shader_float64)
            .pipeline_statistics_query(self.pipeline_statistics_query)
    }

    /// The Vulkan 1.2 feature struct with these features set, for `VkDeviceCreateInfo::pNext`.
    pub fn vulkan12(&self) -> vk::PhysicalDeviceVulkan12Features<'static> {
        vk::PhysicalDeviceVulkan12Features::default()
            .scalar_block_layout(self.scalar_block_layout)
            .host_query_reset(self.host_query_reset)
    }
}

/// The features a host must enable on its device: [`DeviceFeatures::required`]. Optional ones
/// (see [`DeviceFeatures`]) may be added with [`DeviceFeatures::to_enable`].
pub fn required_features() -> DeviceFeatures {
    DeviceFeatures::required()
}

/// A host image that [`Renderer::record`] writes.
#[derive(Clone, Copy, Debug)]
pub struct Target {
    /// The image: 2D, with `STORAGE` usage, a format with `STORAGE_IMAGE` support.
    pub image: vk::Image,
    /// A 2D view of its first mip level and array layer, color aspect.
    pub view: vk::ImageView,
    /// Its size; the render has exactly this many pixels.
    pub extent: vk::Extent2D,
    /// Its layout when the recorded commands execute: `GENERAL`, or `UNDEFINED` to discard.
    pub layout: vk::ImageLayout,
}

/// What one [`Renderer::record`] call renders.
#[derive(Clone, Debug)]
pub struct FrameRequest {
    /// The camera. A camera different from the last call's restarts the accumulation.
    pub camera: Camera,
    /// Bounces, as `--bounces` counts them.
    pub bounces: u32,
    /// Seed of the per-pixel random streams.
    pub seed: u32,
    /// The specialised pipeline (acceleration, node memory, tile, ...).
    pub variant: Variant,
    /// Samples per pixel to add this call (one dispatch each); 0 only resolves the average.
    pub samples: u32,
    /// Exposure in stops: the average is scaled by 2^exposure (before the tone map, if any).
    pub exposure: f32,
    /// false: write linear radiance (for float targets); true: scale by 2^exposure, clamp and
    /// encode with the sRGB transfer function, as strahl's PNG output does (for UNORM targets).
    pub tone_map: bool,
}

impl FrameRequest {
    /// One sample per call with `camera`, 5 bounces, seed 0, the default variant, linear output.
    pub fn new(camera: Camera) -> FrameRequest {
        FrameRequest { camera, bounces: 5, seed: 0, variant: Variant::default(), samples: 1, exposure: 0.0, tone_map: false }
    }
}

/// What a [`Renderer::record`] call recorded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Recorded {
    /// Samples per pixel in the accumulation once the recorded commands have run.
    pub frames: u32,
    /// Whether this call restarted the accumulation (first call, or a changed camera, bounces,
    /// seed or variant, or a reset).
    pub restarted: bool,
}

/// The embedding state a [`Renderer`] keeps once `record` is first called.
pub(crate) struct Live {
    /// Set 1 (the target image) and the resolve pipeline layout (sets 0 and 1).
    layouts: Layouts,
    resolve: vk::Pipeline,
    pool: vk::DescriptorPool,
    targets: Vec<(vk::ImageView, vk::DescriptorSet)>,
    /// The accumulation buffer this state sized (a `render` call replaces it).
    accumulation: vk::Buffer,
    extent: vk::Extent2D,
    frames: u32,
    /// The last call's constants, variant, pipeline (which also reflects effect and assignment
    /// changes) and, for a reassigning strategy, sort scope.
    last: Option<(FrameParams, Variant, vk::Pipeline, Option<SortScope>)>,
    /// Per workgroup tile, the pixels of `extent` in tile order (host-visible, so making one
    /// needs no queue submission): copied into the permutation when a reassigning
    /// accumulation restarts, so its first sample runs as `Tiles` does, as in `render`. Kept
    /// until `resize`, since recorded frames may still read them.
    orders: Vec<((u32, u32), Buffer)>,
}

impl Live {
    fn new(ctx: &Context, scene_set_layout: vk::DescriptorSetLayout) -> Result<Live> {
        let d = &ctx.device;
        let bindings = [vk::DescriptorSetLayoutBinding::default()
            .binding(binding::TARGET)
            .descriptor_type(vk::DescriptorType::STORAGE_IMAGE)
            .descriptor_count(1)
            .stage_flags(vk::ShaderStageFlags::COMPUTE)];
        let set = unsafe { d.create_descriptor_set_layout(&vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings), None) }
            .vk("vkCreateDescriptorSetLayout")?;
        ctx.name(set, "strahl target set layout");
        let sets = [scene_set_layout, set];
        let ranges = [vk::PushConstantRange { stage_flags: vk::ShaderStageFlags::COMPUTE, offset: 0, size: PUSH_CONSTANT_BYTES }];
        let pipeline = match unsafe { d.create_pipeline_layout(&vk::PipelineLayoutCreateInfo::default().set_layouts(&sets).push_constant_ranges(&ranges), None) } {
            Ok(p) => p,
            Err(e) => {
                unsafe { d.destroy_descriptor_set_layout(set, None) };
                return Err(Error::Vulkan { what: "vkCreatePipelineLayout", result: e });
            }
        };
        ctx.name(pipeline, "strahl resolve pipeline layout");
        let layouts = Layouts { set, pipeline };
        let mut live = Live {
            layouts,
            resolve: vk::Pipeline::null(),
            pool: vk::DescriptorPool::null(),
            targets: Vec::new(),
            accumulation: vk::Buffer::null(),
            extent: vk::Extent2D::default(),
            frames: 0,
            last: None,
            orders: Vec::new(),
        };
        let made = (|| {
            live.resolve = compute_pipeline(ctx, &live.layouts, "resolve", spirv::RESOLVE, &[])?;
            let sizes = [vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_IMAGE, descriptor_count: MAX_TARGETS }];
            live.pool = unsafe { d.create_descriptor_pool(&vk::DescriptorPoolCreateInfo::default().max_sets(MAX_TARGETS).pool_sizes(&sizes), None) }
                .vk("vkCreateDescriptorPool")?;
            ctx.name(live.pool, "strahl target descriptor pool");
            Ok(())
        })();
        match made {
            Ok(()) => Ok(live),
            Err(e) => {
                live.destroy(ctx);
                Err(e)
            }
        }
    }

    /// The descriptor set that points at `target`, written on first use.
    fn target_set(&mut self, ctx: &Context, target: &Target) -> Result<vk::DescriptorSet> {
        if let Some(&(_, set)) = self.targets.iter().find(|(v, _)| *v == target.view) {
            return Ok(set);
        }
        if self.targets.len() as u32 >= MAX_TARGETS {
            return Err(Error::Invalid(format!(
                "more than {MAX_TARGETS} target image views; call Renderer::release_targets (while idle) when the host's images change"
            )));
        }
        let layouts = [self.layouts.set];
        let set = unsafe { ctx.device.allocate_descriptor_sets(&vk::DescriptorSetAllocateInfo::default().descriptor_pool(self.pool).set_layouts(&layouts)) }
            .vk("vkAllocateDescriptorSets")?[0];
        ctx.name(set, "strahl target set");
        let image = [vk::DescriptorImageInfo { sampler: vk::Sampler::null(), image_view: target.view, image_layout: vk::ImageLayout::GENERAL }];
        let write = [vk::WriteDescriptorSet::default()
            .dst_set(set)
            .dst_binding(binding::TARGET)
            .descriptor_type(vk::DescriptorType::STORAGE_IMAGE)
            .image_info(&image)];
        unsafe { ctx.device.update_descriptor_sets(&write, &[]) };
        self.targets.push((target.view, set));
        Ok(set)
    }

    /// The tile-order buffer for `tile`, made on first use.
    fn order(&mut self, ctx: &Context, tile: (u32, u32)) -> Result<vk::Buffer> {
        if let Some((_, b)) = self.orders.iter().find(|(t, _)| *t == tile) {
            return Ok(b.raw);
        }
        let order = crate::render::assign::tile_order(self.extent.width, self.extent.height, tile);
        let bytes: &[u8] = bytemuck::cast_slice(&order);
        let name = format!("strahl tile order {}x{} (live)", tile.0, tile.1);
        let mut buffer = Buffer::new(ctx, &name, bytes.len() as u64, vk::BufferUsageFlags::TRANSFER_SRC, gpu_allocator::MemoryLocation::CpuToGpu)?;
        // Host-coherent memory written before the host submits: the submission makes it visible.
        match buffer.mapped_mut() {
            Ok(m) => m[..bytes.len()].copy_from_slice(bytes),
            Err(e) => {
                buffer.destroy(ctx);
                return Err(e);
            }
        }
        let raw = buffer.raw;
        self.orders.push((tile, buffer));
        Ok(raw)
    }

    pub(crate) fn destroy(self, ctx: &Context) {
        for (_, b) in self.orders {
            b.destroy(ctx);
        }
        unsafe {
            if self.resolve != vk::Pipeline::null() {
                ctx.device.destroy_pipeline(self.resolve, None);
            }
            if self.pool != vk::DescriptorPool::null() {
                ctx.device.destroy_descriptor_pool(self.pool, None);
            }
        }
        self.layouts.destroy(ctx);
    }
}

fn memory_barrier(ctx: &Context, cmd: vk::CommandBuffer, src: vk::PipelineStageFlags, src_access: vk::AccessFlags, dst: vk::PipelineStageFlags, dst_access: vk::AccessFlags) {
    let barrier = [vk::MemoryBarrier::default().src_access_mask(src_access).dst_access_mask(dst_access)];
    unsafe { ctx.device.cmd_pipeline_barrier(cmd, src, dst, vk::DependencyFlags::empty(), &barrier, &[], &[]) };
}

impl Renderer<'_> {
    /// Records one progressive frame into the host's command buffer `cmd`: `request.samples`
    /// samples per pixel are added to the accumulation, then its average is written to `target`.
    ///
    /// Every ray assignment works ([`Renderer::set_assignment`]): with a reassigning strategy
    /// each sample is the render dispatch followed by the radix sort (global or per-workgroup
    /// scope) of the keys it wrote into the permutation the next sample runs in, in this call or
    /// the next one, exactly as [`Renderer::render`] records its frames. Each pixel keeps its own
    /// random stream, so the image does not depend on the strategy.
    ///
    /// The accumulation restarts when the camera, bounces, seed, variant, effects, assignment or
    /// (for a reassigning strategy) sort scope differ from the last call's, after
    /// [`Renderer::resize`] and [`Renderer::restart`]. The first call sizes the accumulation to
    /// `target.extent`; later calls need targets of that size until `resize`. The image-layout
    /// and synchronisation contract, the sort's part included, is in the
    /// [module documentation](self).
    ///
    /// # Errors
    /// [`Error::Invalid`] for an empty target, a target of another size than the accumulation,
    /// a non-finite exposure or more than [`MAX_TARGETS`] target views; [`Error::TooBig`] for a reassigning strategy
    /// on a target with more workgroups than one dispatch takes; the sort's errors
    /// ([`crate::render::sort::RadixSort::new`]: a device without the subgroup operations it
    /// needs); Vulkan errors of pipeline creation (done once per variant, outside `cmd`).
    ///
    /// # Safety
    /// - `cmd` must be a primary command buffer of this renderer's device in the recording state,
    ///   outside a render pass, from a pool of a queue family with compute support, and it must
    ///   be submitted to the context's queue, after every command buffer an earlier `record`
    ///   call recorded into (and none of them may be re-recorded or submitted again).
    /// - `target` must describe a valid image and view of this device as [`Target`] requires,
    ///   in `target.layout` when the commands execute, and alive until they complete.
    /// - The first call with a reassigning strategy on this renderer (unless a `resize` or
    ///   `render` since `set_assignment` already made the sort) creates the sort and binds its
    ///   buffers into strahl's descriptor set, so it must be made while no command buffer
    ///   recorded by `record` is pending, like [`Renderer::resize`].
    pub unsafe fn record(&mut self, cmd: vk::CommandBuffer, target: &Target, request: &FrameRequest) -> Result<Recorded> {
        let extent = target.extent;
        if extent.width == 0 || extent.height == 0 {
            return Err(Error::Invalid("the target image is empty".into()));
        }
        if !matches!(target.layout, vk::ImageLayout::GENERAL | vk::ImageLayout::UNDEFINED) {
            return Err(Error::Invalid(format!("the target must be in GENERAL or UNDEFINED layout, not {:?}", target.layout)));
        }
        crate::render::image::check_exposure(request.exposure)?;
        let ctx = self.context();
        if self.live.is_none() {
            self.live = Some(Live::new(ctx, self.layouts().set)?);
        }
        let sized = self.live.as_ref().is_some_and(|l| l.extent.width != 0);
        let current = self.buffer(binding::ACCUMULATION).raw;
        let live = self.live.as_ref().expect("created above");
        if sized && live.extent != extent {
            return Err(Error::Invalid(format!(
                "the target is {}x{} but the accumulation is {}x{}; call Renderer::resize first (while idle)",
                extent.width, extent.height, live.extent.width, live.extent.height
            )));
        }
        if !sized || live.accumulation != current {
            self.resize(extent)?;
        }
        let tile = request.variant.tile;
        let reassign = self.assignment() != Assign::Tiles;
        let pixels = extent.width * extent.height;
        if reassign {
            // The reassigning kernel runs its workgroups in a row (render.comp), one tile each.
            let groups = pixels.div_ceil(tile.0 * tile.1);
            // SAFETY: a property query on the context's own physical device.
            let limit = unsafe { ctx.instance.get_physical_device_properties(ctx.physical_device) }.limits.max_compute_work_group_count[0];
            if groups > limit {
                return Err(Error::TooBig(format!(
                    "{}x{} with {} needs {groups} workgroups in one dispatch, the device takes {limit}; use Assign::Tiles or a smaller target",
                    extent.width, extent.height, self.assignment().name()
                )));
            }
            // A no-op once the sort exists and is big enough (see the safety rules above).
            self.ensure_sorter(pixels)?;
        }
        let render = self.render_pipeline(request.variant)?;
        let mut params = self.data().frame_params(&request.camera, extent.width, extent.height, request.bounces, request.seed);
        params.frame = 0;
        let scope = reassign.then(|| self.sort_scope());
        let live = self.live.as_mut().expect("created above");
        let key = Some((params, request.variant, render, scope));
        let restarted = live.last != key || live.frames == 0;
        if restarted {
            live.frames = 0;
            live.last = key;
        }
        let first = live.frames;
        let target_set = live.target_set(ctx, target)?;
        // A restarted reassigning accumulation starts from tile order, as `render` does.
        let seed = if reassign && first == 0 && request.samples > 0 { Some(live.order(ctx, tile)?) } else { None };
        let (resolve, resolve_layout) = (live.resolve, live.layouts.pipeline);
        live.frames += request.samples;
        let frames = live.frames;

        let d = &ctx.device;
        let compute = vk::PipelineStageFlags::COMPUTE_SHADER;
        let transfer = vk::PipelineStageFlags::TRANSFER;
        ctx.begin_label(cmd, "strahl record");
        // Earlier frames' kernels and sorts are done with the frame constants and the
        // permutation, and their writes (sort, seed copy) are ordered before these overwrites.
        memory_barrier(ctx, cmd, compute | transfer, vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE, transfer, vk::AccessFlags::TRANSFER_WRITE);
        let params_buffer = self.buffer(binding::PARAMS).raw;
        unsafe { d.cmd_update_buffer(cmd, params_buffer, 0, bytemuck::bytes_of(&params)) };
        if let (Some(order), Some(sorter)) = (seed, self.sorter()) {
            let region = [vk::BufferCopy { src_offset: 0, dst_offset: 0, size: 4 * pixels as u64 }];
            unsafe { d.cmd_copy_buffer(cmd, order, sorter.values().raw, &region) };
        }
        // The new constants and seed, and earlier frames' accumulation, counters and sorted
        // permutation, are visible to the kernels.
        memory_barrier(ctx, cmd, transfer | compute, vk::AccessFlags::TRANSFER_WRITE | vk::AccessFlags::SHADER_WRITE,
            compute, vk::AccessFlags::UNIFORM_READ | vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE);
        // The render dispatch and (reassigning) the sort of each sample, each followed by a
        // compute -> compute barrier: the code `render` records its frames with.
        for f in first..frames {
            self.record_frame(cmd, render, f, extent, tile, None);
        }
        // Every earlier use of the target, strahl's or the host's, completes before it is written.
        let range = vk::ImageSubresourceRange { aspect_mask: vk::ImageAspectFlags::COLOR, base_mip_level: 0, level_count: 1, base_array_layer: 0, layer_count: 1 };
        let to_general = [vk::ImageMemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::MEMORY_WRITE)
            .dst_access_mask(vk::AccessFlags::SHADER_WRITE)
            .old_layout(target.layout)
            .new_layout(vk::ImageLayout::GENERAL)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(target.image)
            .subresource_range(range)];
        unsafe {
            d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::ALL_COMMANDS, compute, vk::DependencyFlags::empty(), &[], &[], &to_general);
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, resolve);
            d.cmd_bind_descriptor_sets(cmd, vk::PipelineBindPoint::COMPUTE, resolve_layout, 0, &[self.scene_set(), target_set], &[]);
            let scale = request.exposure.exp2();
            let words = [frames, scale.to_bits(), request.tone_map as u32, 0];
            d.cmd_push_constants(cmd, resolve_layout, vk::ShaderStageFlags::COMPUTE, 0, bytemuck::cast_slice(&words));
            d.cmd_dispatch(cmd, extent.width.div_ceil(8), extent.height.div_ceil(8), 1);
        }
        ctx.end_label(cmd);
        Ok(Recorded { frames, restarted })
    }

    /// Rays the render kernel cast (camera, bounce and shadow rays) since the last call or the
    /// last `render`, and zeroes the counters; the viewer's Mrays/s. The GPU counters are 32-bit,
    /// so call it at least every 2^32 rays. On a device with a loop limiter (lavapipe), frames
    /// whose loops it ended by force since the last call are an error (`Error::TooBig`).
    ///
    /// Must be called while no command buffer recorded by [`Renderer::record`] is pending.
    pub fn take_ray_counts(&mut self) -> Result<RayTotals> {
        let c = self.read_counters()?;
        self.buffer(binding::COUNTERS).upload(self.context(), bytemuck::bytes_of(&RayCounters::default()))?;
        if c.loops_cut > 0 {
            let accel = self.live.as_ref().and_then(|l| l.last.as_ref()).map_or(crate::render::Accel::Bih, |l| l.1.accel);
            return Err(self.loops_cut_error(c.loops_cut, accel, None));
        }
        Ok(RayTotals { camera: c.camera as u64, bounce: c.bounce as u64, shadow: c.shadow as u64 })
    }

    /// Samples per pixel in the accumulation once the last recorded commands have run.
    pub fn accumulated_frames(&self) -> u32 {
        self.live.as_ref().map_or(0, |l| l.frames)
    }

    /// Makes the next [`Renderer::record`] start a new accumulation.
    pub fn restart(&mut self) {
        if let Some(l) = &mut self.live {
            l.frames = 0;
        }
    }

    /// Reallocates the accumulation for targets of `extent` and restarts it (a window resize).
    ///
    /// Must be called while no command buffer recorded by [`Renderer::record`] is pending.
    pub fn resize(&mut self, extent: vk::Extent2D) -> Result<()> {
        let pixels = extent.width as u64 * extent.height as u64;
        if pixels == 0 {
            return Err(Error::Invalid("cannot resize to an empty image".into()));
        }
        if pixels * 16 > self.context().info.max_storage_range as u64 {
            return Err(Error::TooBig(format!("{}x{} needs an accumulation buffer beyond maxStorageBufferRange", extent.width, extent.height)));
        }
        if self.live.is_none() {
            self.live = Some(Live::new(self.context(), self.layouts().set)?);
        }
        self.replace_buffer(binding::ACCUMULATION, "accumulation (live)", pixels * 16, None)?;
        // While idle: grow the sort to the new size (or make it for a reassigning strategy), so
        // that `record` need not replace its buffers between pending frames.
        if self.assignment() != Assign::Tiles || self.sorter().is_some() {
            self.ensure_sorter(pixels as u32)?;
        }
        let raw = self.buffer(binding::ACCUMULATION).raw;
        let ctx = self.context();
        let live = self.live.as_mut().expect("created above");
        live.accumulation = raw;
        live.extent = extent;
        live.frames = 0;
        // Tile orders are per extent; no recorded frame is pending, so they can go.
        for (_, b) in live.orders.drain(..) {
            b.destroy(ctx);
        }
        Ok(())
    }

    /// Forgets every target image view `record` has seen (their descriptor sets are freed).
    ///
    /// Call it when the host's images go away (swapchain recreation), while no command buffer
    /// recorded by [`Renderer::record`] is pending.
    pub fn release_targets(&mut self) -> Result<()> {
        let ctx = self.context();
        if let Some(l) = &mut self.live {
            unsafe { ctx.device.reset_descriptor_pool(l.pool, vk::DescriptorPoolResetFlags::empty()) }.vk("vkResetDescriptorPool")?;
            l.targets.clear();
        }
        Ok(())
    }

    /// Moves instances without rebuilding the scene: `changes` are (scene instance index, new
    /// object-to-world transform). Only the object-level BIH is rebuilt (with `params`, which
    /// should be what the scene was built with), and only the nodes, instances and lights are
    /// uploaded again; the face BIHs and every other buffer stay. The accumulation restarts.
    ///
    /// Must be called while no command buffer recorded by [`Renderer::record`] is pending.
    ///
    /// # Errors
    /// [`Error::Invalid`] for an index that is no placed instance (out of range, or an instance
    /// of an empty mesh, which the scene drops), or a singular transform.
    pub fn set_instance_transforms(&mut self, changes: &[(usize, Mat4)], params: &BihParams) -> Result<()> {
        self.data_mut().set_instance_transforms(changes, params)?;
        let d = self.data();
        let nodes = d.node_bytes();
        let uniform = d.uniform_node_bytes();
        let instances = bytemuck::cast_slice(&d.instances).to_vec();
        let lights = bytemuck::cast_slice(&d.lights).to_vec();
        self.replace_buffer(binding::NODES, "BIH nodes", 0, Some(&nodes))?;
        self.replace_buffer(binding::NODES_UNIFORM, "BIH nodes (uniform)", 0, Some(&uniform))?;
        self.replace_buffer(binding::INSTANCES, "instances", 0, Some(&instances))?;
        self.replace_buffer(binding::LIGHTS, "lights", 0, Some(&lights))?;
        self.restart();
        Ok(())
    }
}

/// The affine object-to-world matrix of an instance, from the rows `SceneData` stores.
fn object_to_world(inst: &GpuInstance) -> Mat4 {
    let rows = [inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2];
    Mat4::from_cols(Vec4::from(rows[0]), Vec4::from(rows[1]), Vec4::from(rows[2]), Vec4::W).transpose()
}

impl SceneData {
    /// Moves instances and rebuilds only the object-level BIH, the instance table and the light
    /// table (whose emissive triangles follow their instances). The result equals what
    /// [`SceneData::build`] gives for the scene with the new transforms, without rebuilding any
    /// face BIH. See [`Renderer::set_instance_transforms`], which also uploads it.
    pub fn set_instance_transforms(&mut self, changes: &[(usize, Mat4)], params: &BihParams) -> Result<()> {
        if let Some(n) = self.report.flattened {
            return Err(Error::Invalid(format!(
                "the scene's {n} instances were flattened into one mesh, so none can move: build it with `Instances::Keep` (--bih-instances keep)"
            )));
        }
        // Every placed instance, by scene index, with its (possibly new) transform.
        let mut placed: Vec<(u32, GpuInstance, Mat4)> =
            self.instance_order.iter().zip(&self.instances).map(|(&index, inst)| (index, *inst, object_to_world(inst))).collect();
        placed.sort_by_key(|p| p.0);
        for &(index, m) in changes {
            let slot = placed.binary_search_by_key(&(index as u32), |p| p.0).map_err(|_| {
                Error::Invalid(format!("instance {index} is not a placed instance (out of range, or its mesh is empty)"))
            })?;
            check_transform(index, &m)?;
            placed[slot].2 = m;
        }
        let boxes: Vec<Aabb> = placed
            .iter()
            .map(|(_, inst, m)| {
                let mesh = &self.meshes[inst.mesh as usize];
                Aabb { min: mesh.bounds_min.into(), max: mesh.bounds_max.into() }.transformed(m)
            })
            .collect();
        let objects = bih::build(&boxes, &params.for_objects());
        self.nodes.truncate(self.object_root as usize);
        self.nodes.extend(objects.relocated_nodes(self.object_root));
        self.collapse_objects();
        self.report.wide_records = self.wide_nodes.len() as u32;
        self.bounds = if objects.bounds.is_empty() { Aabb { min: Vec3::ZERO, max: Vec3::ZERO } } else { objects.bounds };

        // Lights refer to instances by position in BIH order, so they follow the new order.
        let old_order: Vec<u32> = self.instance_order.clone();
        let punctual: Vec<_> = self.lights.iter().filter(|l| l.kind != light::TRIANGLE).copied().collect();
        let triangle_lights: Vec<_> = self.lights.iter().filter(|l| l.kind == light::TRIANGLE).copied().collect();
        self.instances.clear();
        self.instance_order.clear();
        for &k in &objects.order {
            let (index, inst, m) = &placed[k as usize];
            self.instances.push(placed_instance(m, inst.mesh, &boxes[k as usize]));
            self.instance_order.push(*index);
        }

        // Emissive triangles in the order `SceneData::build` emits them: by instance (new BIH
        // order), then by triangle; each keeps its triangle, its area follows the transform.
        let mut lights = Vec::with_capacity(self.lights.len());
        for (i, inst) in self.instances.iter().enumerate() {
            let scene_index = self.instance_order[i];
            let old = old_order.iter().position(|&o| o == scene_index).expect("same instances") as u32;
            let m = object_to_world(inst);
            for l in triangle_lights.iter().filter(|l| l.instance == old) {
                lights.extend(self.with_world_area(crate::layout::GpuLight { instance: i as u32, ..*l }, &m));
            }
        }
        lights.extend(punctual);
        self.set_lights(lights);
        self.report.objects = objects.stats.clone();
        Ok(())
    }
}
