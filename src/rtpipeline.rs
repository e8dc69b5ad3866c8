//! The driver's own ray tracing as a same-GPU peer of strahl's BIH traversal (tracker issue 7,
//! part 4): the same world-space ray batches, traced through the acceleration structure the
//! driver builds (VK_KHR_acceleration_structure) with a ray tracing pipeline
//! (VK_KHR_ray_tracing_pipeline), into [`GpuHit`]s with the meaning of strahl's trace kernel, so
//! `strahl bench --trace --backend both` can time both and cross-check their hits.
//!
//! **Structure.** Two levels, as strahl's: one bottom-level structure (BLAS) per non-empty mesh,
//! whose primitives are the mesh's triangles exactly as [`SceneData::triangle_positions`] holds
//! them (object space, face-BIH order, three `vec3` per triangle, not indexed), and one
//! top-level structure (TLAS) with one instance per [`SceneData::instances`] entry, in the same
//! (object-BIH) order, with the instance's object-to-world rows as its transform. Triangles are
//! opaque (`VK_GEOMETRY_OPAQUE_BIT_KHR`, and `FORCE_OPAQUE` on every instance) and face culling
//! is off (`TRIANGLE_FACING_CULL_DISABLE`, no cull ray flags), so every triangle is two-sided
//! as strahl's are. Both are built `PREFER_FAST_TRACE`, not compacted.
//!
//! **Hits.** An instance's custom index is its strahl instance index; the closest-hit shader
//! reads `first_triangles[custom index]` (the first global triangle of the instance's mesh,
//! [`first_triangles`]) and adds `gl_PrimitiveID`, which gives strahl's global triangle index
//! ([`global_triangle`]). `t` is along the world-space ray (the driver, like strahl, moves the
//! ray into object space without normalising it). A miss has `t = tmax` and `NONE` triangle and
//! instance, as strahl's. `work` is 0: the driver's traversal cost is not visible. An any-hit
//! query is traced as shadow rays are (`gl_RayFlagsTerminateOnFirstHitEXT |
//! gl_RayFlagsSkipClosestHitShaderEXT`), so for its hits only *that* a triangle was hit is
//! known: `t = -1` and triangle and instance [`UNKNOWN`].
//!
//! **Timing.** As `Renderer::trace_timed`: the batch is traced once untimed (hits read back),
//! then `repeats` times with a timestamp before (`TOP_OF_PIPE`) and after (`BOTTOM_OF_PIPE`)
//! `vkCmdTraceRaysKHR` alone, masked by `timestampValidBits`, scaled by `timestampPeriod`. The
//! structures' build is timed the same way ([`RtPipeline::build_seconds`]).
//!
//! A device without the extensions (lavapipe) gets one clear error from [`RtPipeline::new`] and
//! [`unsupported`]; the context must have been created with
//! [`ContextFeatures::ray_tracing`](crate::gpu::context::ContextFeatures).

use std::io::Cursor;

use ash::vk;
use gpu_allocator::MemoryLocation;

use crate::error::{Error, Result, VkContext};
use crate::gpu::context::{time_at_sustained_clock, RayTracing};
use crate::gpu::pipeline::spirv;
use crate::gpu::{Buffer, Context};
use crate::layout::{limits, GpuHit, GpuRay, TrianglePositions};
use crate::reference::ExactHit;
use crate::render::SceneData;

/// Triangle and instance of an any-hit query's hit (`RT_UNKNOWN` in layout.glsl): the
/// closest-hit shader is skipped, so which triangle was found is not known.
pub const UNKNOWN: u32 = crate::layout::rt::UNKNOWN;

/// Descriptor bindings of the pipeline's set 0 (`RT_BINDING_*` in layout.glsl).
pub use crate::layout::rt_binding as binding;

/// Bytes of one `VkAccelerationStructureInstanceKHR`.
pub const INSTANCE_BYTES: usize = 64;
/// Bytes per triangle of a BLAS's vertex data: three `R32G32B32_SFLOAT` vertices, each padded to
/// `VERTEX_STRIDE` bytes as strahl's own triangle records are (the same buffer serves both).
const TRIANGLE_BYTES: u64 = std::mem::size_of::<TrianglePositions>() as u64;
pub const VERTEX_STRIDE: u64 = TRIANGLE_BYTES / 3;
const _: () = assert!(TRIANGLE_BYTES == 48 && std::mem::size_of::<vk::AccelerationStructureInstanceKHR>() == INSTANCE_BYTES);

/// `x` rounded up to a multiple of `alignment` (0 or 1: unchanged).
pub fn align_up(x: u64, alignment: u64) -> u64 {
    if alignment <= 1 { x } else { x.div_ceil(alignment) * alignment }
}

/// Why `ctx` cannot run the peer, as one line naming what the device lacks; `None` when it can.
pub fn unsupported(ctx: &Context) -> Option<String> {
    match ctx.ray_tracing() {
        RayTracing::Enabled => None,
        RayTracing::Missing(missing) => Some(format!(
            "{} lacks {}, which the driver's ray tracing pipeline needs",
            ctx.info.name,
            missing.join(", ")
        )),
        RayTracing::NotRequested => Some(format!(
            "the context on {} was created without the driver's ray tracing (ContextFeatures::ray_tracing)",
            ctx.info.name
        )),
    }
}

/// Where each shader group's handle goes in the shader binding table: one ray generation
/// record, one miss record, one hit group record, no callables, each region starting at a
/// multiple of `shaderGroupBaseAlignment` and records `shaderGroupHandleAlignment` apart.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SbtLayout {
    /// `shaderGroupHandleSize`: bytes of one handle.
    pub handle_size: u64,
    /// The record stride: the handle size rounded up to `shaderGroupHandleAlignment`.
    pub stride: u64,
    /// `shaderGroupBaseAlignment`: every region's address is a multiple of it.
    pub base_alignment: u64,
    /// Offsets of the ray generation, miss and hit regions from the table's (aligned) base.
    pub raygen: u64,
    pub miss: u64,
    pub hit: u64,
    /// Bytes from the base to the end of the last record.
    pub size: u64,
}

impl SbtLayout {
    /// The layout for a device's `shaderGroupHandleSize`, `shaderGroupHandleAlignment` and
    /// `shaderGroupBaseAlignment`.
    pub fn new(handle_size: u32, handle_alignment: u32, base_alignment: u32) -> SbtLayout {
        let handle_size = handle_size as u64;
        let base_alignment = (base_alignment as u64).max(1);
        let stride = align_up(handle_size, handle_alignment as u64);
        let raygen = 0;
        let miss = align_up(raygen + stride, base_alignment);
        let hit = align_up(miss + stride, base_alignment);
        SbtLayout { handle_size, stride, base_alignment, raygen, miss, hit, size: hit + stride }
    }

    /// The table's bytes from `handles` (`vkGetRayTracingShaderGroupHandlesKHR` of groups 0
    /// (ray generation), 1 (miss) and 2 (hit group), `handle_size` bytes each).
    pub fn fill(&self, handles: &[u8]) -> Vec<u8> {
        let h = self.handle_size as usize;
        assert_eq!(handles.len(), 3 * h, "three shader group handles");
        let mut table = vec![0u8; self.size as usize];
        for (group, offset) in [self.raygen, self.miss, self.hit].into_iter().enumerate() {
            table[offset as usize..offset as usize + h].copy_from_slice(&handles[group * h..(group + 1) * h]);
        }
        table
    }

    /// The ray generation, miss, hit and (empty) callable regions of a table at `base`, a
    /// multiple of `base_alignment`. The ray generation region's size equals its stride, as
    /// `vkCmdTraceRaysKHR` requires.
    pub fn regions(&self, base: u64) -> [vk::StridedDeviceAddressRegionKHR; 4] {
        assert_eq!(base % self.base_alignment, 0, "the table's base must be aligned to shaderGroupBaseAlignment");
        let region = |offset: u64| vk::StridedDeviceAddressRegionKHR { device_address: base + offset, stride: self.stride, size: self.stride };
        [region(self.raygen), region(self.miss), region(self.hit), vk::StridedDeviceAddressRegionKHR::default()]
    }
}

/// Per strahl instance (the TLAS instance's custom index), the global index of its mesh's first
/// triangle: what the closest-hit shader adds `gl_PrimitiveID` to.
pub fn first_triangles(data: &SceneData) -> Vec<u32> {
    data.instances.iter().map(|i| data.meshes[i.mesh as usize].first_triangle).collect()
}

/// strahl's global triangle index of a hit on primitive `primitive` of the TLAS instance with
/// custom index `instance` (the closest-hit shader's arithmetic).
pub fn global_triangle(first_triangles: &[u32], instance: u32, primitive: u32) -> u32 {
    first_triangles[instance as usize] + primitive
}

/// One BLAS: a mesh's triangles `[first_triangle, first_triangle + triangle_count)` of
/// [`SceneData::triangle_positions`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlasInput {
    pub mesh: u32,
    pub first_triangle: u32,
    pub triangle_count: u32,
}

/// The BLASes to build: every mesh with at least one triangle, in mesh order.
pub fn blas_inputs(data: &SceneData) -> Vec<BlasInput> {
    data.meshes
        .iter()
        .enumerate()
        .filter(|(_, m)| m.triangle_count > 0)
        .map(|(i, m)| BlasInput { mesh: i as u32, first_triangle: m.first_triangle, triangle_count: m.triangle_count })
        .collect()
}

/// The TLAS's `VkAccelerationStructureInstanceKHR` array, [`INSTANCE_BYTES`] per instance, in
/// strahl's instance order: the object-to-world rows (3×4, row-major), custom index = instance
/// index, mask 0xff, hit group record offset 0, `TRIANGLE_FACING_CULL_DISABLE | FORCE_OPAQUE`,
/// and the device address of the BLAS of its mesh (`blas_address(mesh)`; 0, an inactive
/// instance, for a mesh without triangles).
pub fn instance_records(data: &SceneData, blas_address: impl Fn(u32) -> Option<u64>) -> Result<Vec<u8>> {
    if data.instances.len() >= 1 << 24 {
        return Err(Error::TooBig(format!("{} instances: the driver's instance custom index has 24 bits", data.instances.len())));
    }
    let flags = (vk::GeometryInstanceFlagsKHR::TRIANGLE_FACING_CULL_DISABLE | vk::GeometryInstanceFlagsKHR::FORCE_OPAQUE).as_raw();
    let mut bytes = Vec::with_capacity(data.instances.len() * INSTANCE_BYTES);
    for (i, inst) in data.instances.iter().enumerate() {
        for row in [inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2] {
            for v in row {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        bytes.extend_from_slice(&((i as u32 & 0x00ff_ffff) | (0xff << 24)).to_le_bytes());
        bytes.extend_from_slice(&(flags << 24).to_le_bytes());
        bytes.extend_from_slice(&blas_address(inst.mesh).unwrap_or(0).to_le_bytes());
    }
    Ok(bytes)
}

/// The limits of the two extensions that the peer needs.
#[derive(Clone, Copy, Debug)]
pub struct RtProperties {
    pub shader_group_handle_size: u32,
    pub shader_group_handle_alignment: u32,
    pub shader_group_base_alignment: u32,
    pub max_shader_group_stride: u32,
    pub max_ray_recursion_depth: u32,
    pub max_ray_dispatch_invocation_count: u32,
    pub min_scratch_offset_alignment: u32,
    pub max_primitive_count: u64,
    pub max_instance_count: u64,
    /// The largest launch width (`maxComputeWorkGroupCount[0] × maxComputeWorkGroupSize[0]`).
    pub max_launch_width: u64,
    pub max_launch_height: u64,
}

impl RtProperties {
    fn query(ctx: &Context) -> RtProperties {
        let mut rt = vk::PhysicalDeviceRayTracingPipelinePropertiesKHR::default();
        let mut accel = vk::PhysicalDeviceAccelerationStructurePropertiesKHR::default();
        let mut props2 = vk::PhysicalDeviceProperties2::default().push_next(&mut rt).push_next(&mut accel);
        // SAFETY: both extensions are enabled on this device (checked by the caller).
        unsafe { ctx.instance.get_physical_device_properties2(ctx.physical_device, &mut props2) };
        let l = props2.properties.limits;
        RtProperties {
            shader_group_handle_size: rt.shader_group_handle_size,
            shader_group_handle_alignment: rt.shader_group_handle_alignment,
            shader_group_base_alignment: rt.shader_group_base_alignment,
            max_shader_group_stride: rt.max_shader_group_stride,
            max_ray_recursion_depth: rt.max_ray_recursion_depth,
            max_ray_dispatch_invocation_count: rt.max_ray_dispatch_invocation_count,
            min_scratch_offset_alignment: accel.min_acceleration_structure_scratch_offset_alignment,
            max_primitive_count: accel.max_primitive_count,
            max_instance_count: accel.max_instance_count,
            max_launch_width: l.max_compute_work_group_count[0] as u64 * l.max_compute_work_group_size[0] as u64,
            max_launch_height: l.max_compute_work_group_count[1] as u64 * l.max_compute_work_group_size[1] as u64,
        }
    }
}

/// The launch size (width, height) for `rays` rays: one row while the device allows, else rows
/// of `max_width` (the ray generation shader reads ray `x + y * width` and skips the rest).
pub fn launch_size(rays: u64, max_width: u64, max_height: u64, max_invocations: u64) -> Result<(u32, u32)> {
    let width = rays.min(max_width).min(u32::MAX as u64).max(1);
    let height = rays.div_ceil(width).max(1);
    if height > max_height || width * height > max_invocations {
        return Err(Error::TooBig(format!("{rays} rays in one launch: the device allows {max_invocations} ray generation invocations ({max_width} × {max_height})")));
    }
    Ok((width as u32, height as u32))
}

/// The buffers of the batch last traced.
struct Batch {
    rays: Buffer,
    hits: Buffer,
    readback: Buffer,
    count: u32,
    launch: (u32, u32),
}

/// The driver's acceleration structures over a [`SceneData`], its ray tracing pipeline and
/// shader binding table, ready to trace batches of [`GpuRay`]s. Everything is named and is
/// destroyed by `Drop` in reverse creation order.
pub struct RtPipeline<'a> {
    ctx: &'a Context,
    accel: ash::khr::acceleration_structure::Device,
    rt: ash::khr::ray_tracing_pipeline::Device,
    pub properties: RtProperties,
    /// Every buffer but the batch's, in creation order (destroyed in reverse).
    buffers: Vec<Buffer>,
    /// The BLASes, in [`blas_inputs`] order, then the TLAS last.
    structures: Vec<vk::AccelerationStructureKHR>,
    tlas: vk::AccelerationStructureKHR,
    timestamps: vk::QueryPool,
    set_layout: vk::DescriptorSetLayout,
    pipeline_layout: vk::PipelineLayout,
    descriptor_pool: vk::DescriptorPool,
    set: vk::DescriptorSet,
    pipeline: vk::Pipeline,
    regions: [vk::StridedDeviceAddressRegionKHR; 4],
    /// The `first_triangles` buffer (binding `FIRST_TRIANGLES`).
    first_triangles: vk::DescriptorBufferInfo,
    batch: Option<Batch>,
    blas_count: u32,
    structure_bytes: u64,
    build_seconds: Option<f64>,
}

impl<'a> RtPipeline<'a> {
    /// Builds the structures for `data` and the pipeline. [`Error::NoDevice`] (one line, naming
    /// what is missing) where the context lacks the driver's ray tracing.
    pub fn new(ctx: &'a Context, data: &SceneData) -> Result<RtPipeline<'a>> {
        if let Some(why) = unsupported(ctx) {
            return Err(Error::NoDevice(why));
        }
        let properties = RtProperties::query(ctx);
        if properties.max_ray_recursion_depth < 1 {
            return Err(Error::NoDevice(format!("{} reports maxRayRecursionDepth 0", ctx.info.name)));
        }
        let mut p = RtPipeline {
            ctx,
            accel: ash::khr::acceleration_structure::Device::new(&ctx.instance, &ctx.device),
            rt: ash::khr::ray_tracing_pipeline::Device::new(&ctx.instance, &ctx.device),
            properties,
            buffers: Vec::new(),
            structures: Vec::new(),
            tlas: vk::AccelerationStructureKHR::null(),
            timestamps: vk::QueryPool::null(),
            set_layout: vk::DescriptorSetLayout::null(),
            pipeline_layout: vk::PipelineLayout::null(),
            descriptor_pool: vk::DescriptorPool::null(),
            set: vk::DescriptorSet::null(),
            pipeline: vk::Pipeline::null(),
            regions: Default::default(),
            first_triangles: vk::DescriptorBufferInfo::default(),
            batch: None,
            blas_count: 0,
            structure_bytes: 0,
            build_seconds: None,
        };
        // On any error below, dropping `p` destroys what was created so far.
        if ctx.info.timestamp_valid_bits > 0 {
            let info = vk::QueryPoolCreateInfo::default().query_type(vk::QueryType::TIMESTAMP).query_count(2);
            p.timestamps = unsafe { ctx.device.create_query_pool(&info, None) }.vk("vkCreateQueryPool")?;
            ctx.name(p.timestamps, "rtpipeline timestamps");
        }
        p.build_structures(data)?;
        p.create_pipeline()?;
        Ok(p)
    }

    /// GPU seconds of the BLAS and TLAS builds (`None` without timestamps).
    pub fn build_seconds(&self) -> Option<f64> {
        self.build_seconds
    }

    /// Number of BLASes (meshes with triangles).
    pub fn blas_count(&self) -> u32 {
        self.blas_count
    }

    /// Bytes of all acceleration structures (BLASes and the TLAS), as the driver sized them.
    pub fn structure_bytes(&self) -> u64 {
        self.structure_bytes
    }

    fn address(&self, buffer: vk::Buffer) -> u64 {
        // SAFETY: `buffer` was created with SHADER_DEVICE_ADDRESS on this device, whose
        // bufferDeviceAddress feature is enabled.
        unsafe { self.ctx.device.get_buffer_device_address(&vk::BufferDeviceAddressInfo::default().buffer(buffer)) }
    }

    /// A device-local buffer of `size` usable bytes whose device address, rounded up to
    /// `alignment`, starts them; filled with `data` there when given. Returns (buffer, aligned
    /// address); the buffer is kept in `self.buffers`.
    fn aligned_buffer(&mut self, name: &str, size: u64, usage: vk::BufferUsageFlags, alignment: u64, data: Option<&[u8]>) -> Result<(vk::Buffer, u64)> {
        let usage = usage | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS | if data.is_some() { vk::BufferUsageFlags::TRANSFER_DST } else { vk::BufferUsageFlags::empty() };
        let buffer = Buffer::new(self.ctx, name, size + alignment.saturating_sub(1), usage, MemoryLocation::GpuOnly)?;
        let raw = buffer.raw;
        self.buffers.push(buffer);
        let address = self.address(raw);
        let aligned = align_up(address, alignment);
        if let Some(bytes) = data {
            let mut padded = vec![0u8; (aligned - address) as usize];
            padded.extend_from_slice(bytes);
            self.buffers.last().expect("just pushed").upload(self.ctx, &padded)?;
        }
        Ok((raw, aligned))
    }

    /// An acceleration structure of `size` bytes in a buffer of its own (offset 0, a multiple
    /// of 256 as Vulkan requires).
    fn create_structure(&mut self, name: &str, ty: vk::AccelerationStructureTypeKHR, size: u64) -> Result<vk::AccelerationStructureKHR> {
        let usage = vk::BufferUsageFlags::ACCELERATION_STRUCTURE_STORAGE_KHR | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS;
        let buffer = Buffer::new(self.ctx, &format!("{name} storage"), size, usage, MemoryLocation::GpuOnly)?;
        let raw = buffer.raw;
        self.buffers.push(buffer);
        let info = vk::AccelerationStructureCreateInfoKHR::default().buffer(raw).offset(0).size(size).ty(ty);
        // SAFETY: the buffer has ACCELERATION_STRUCTURE_STORAGE usage and at least `size` bytes.
        let structure = unsafe { self.accel.create_acceleration_structure(&info, None) }.vk("vkCreateAccelerationStructureKHR")?;
        self.structures.push(structure);
        self.ctx.name(structure, name);
        self.structure_bytes += size;
        Ok(structure)
    }

    fn structure_address(&self, structure: vk::AccelerationStructureKHR) -> u64 {
        let info = vk::AccelerationStructureDeviceAddressInfoKHR::default().acceleration_structure(structure);
        // SAFETY: `structure` is a live acceleration structure of this device.
        unsafe { self.accel.get_acceleration_structure_device_address(&info) }
    }

    fn build_structures(&mut self, data: &SceneData) -> Result<()> {
        let ctx = self.ctx;
        let props = self.properties;
        let inputs = blas_inputs(data);
        for b in &inputs {
            if b.triangle_count as u64 > props.max_primitive_count {
                return Err(Error::TooBig(format!("mesh {} has {} triangles; the driver's BLAS holds at most {}", b.mesh, b.triangle_count, props.max_primitive_count)));
            }
        }
        if data.instances.len() as u64 > props.max_instance_count {
            return Err(Error::TooBig(format!("{} instances; the driver's TLAS holds at most {}", data.instances.len(), props.max_instance_count)));
        }
        let input_usage = vk::BufferUsageFlags::ACCELERATION_STRUCTURE_BUILD_INPUT_READ_ONLY_KHR;
        // Vertex data: 4-byte aligned (the size of R32G32B32_SFLOAT's components).
        let (_, positions) = self.aligned_buffer("rtpipeline triangle positions", TRIANGLE_BYTES * data.triangle_positions.len() as u64, input_usage, 4,
            Some(bytemuck::cast_slice(&data.triangle_positions)))?;
        let firsts = first_triangles(data);
        let first_buffer = Buffer::with_data(ctx, "rtpipeline first triangles", bytemuck::cast_slice(&firsts), vk::BufferUsageFlags::STORAGE_BUFFER)?;
        self.first_triangles = first_buffer.descriptor();
        self.buffers.push(first_buffer);

        // Bottom level: one geometry of non-indexed triangles per mesh.
        let geometries: Vec<vk::AccelerationStructureGeometryKHR> = inputs
            .iter()
            .map(|b| {
                let triangles = vk::AccelerationStructureGeometryTrianglesDataKHR::default()
                    .vertex_format(vk::Format::R32G32B32_SFLOAT)
                    .vertex_data(vk::DeviceOrHostAddressConstKHR { device_address: positions + b.first_triangle as u64 * TRIANGLE_BYTES })
                    .vertex_stride(VERTEX_STRIDE)
                    .max_vertex(3 * b.triangle_count - 1)
                    .index_type(vk::IndexType::NONE_KHR);
                vk::AccelerationStructureGeometryKHR::default()
                    .geometry_type(vk::GeometryTypeKHR::TRIANGLES)
                    .geometry(vk::AccelerationStructureGeometryDataKHR { triangles })
                    .flags(vk::GeometryFlagsKHR::OPAQUE)
            })
            .collect();
        let build_flags = vk::BuildAccelerationStructureFlagsKHR::PREFER_FAST_TRACE;
        let scratch_alignment = props.min_scratch_offset_alignment.max(1) as u64;
        let mut scratch_offsets = Vec::new();
        let mut scratch_size = 0u64;
        let mut blas = Vec::new();
        for (b, g) in inputs.iter().zip(&geometries) {
            let info = vk::AccelerationStructureBuildGeometryInfoKHR::default()
                .ty(vk::AccelerationStructureTypeKHR::BOTTOM_LEVEL)
                .flags(build_flags)
                .mode(vk::BuildAccelerationStructureModeKHR::BUILD)
                .geometries(std::slice::from_ref(g));
            let mut sizes = vk::AccelerationStructureBuildSizesInfoKHR::default();
            unsafe { self.accel.get_acceleration_structure_build_sizes(vk::AccelerationStructureBuildTypeKHR::DEVICE, &info, &[b.triangle_count], &mut sizes) };
            blas.push(self.create_structure(&format!("rtpipeline BLAS (mesh {})", b.mesh), vk::AccelerationStructureTypeKHR::BOTTOM_LEVEL, sizes.acceleration_structure_size)?);
            scratch_offsets.push(scratch_size);
            scratch_size = align_up(scratch_size + sizes.build_scratch_size, scratch_alignment);
        }
        self.blas_count = blas.len() as u32;

        // Top level: one instance per strahl instance, in strahl's order.
        let mesh_blas: std::collections::HashMap<u32, u64> = inputs.iter().zip(&blas).map(|(b, &s)| (b.mesh, self.structure_address(s))).collect();
        let records = instance_records(data, |mesh| mesh_blas.get(&mesh).copied())?;
        // Instance data: 16-byte aligned.
        let (_, instances) = self.aligned_buffer("rtpipeline instances", records.len() as u64, input_usage, 16, Some(&records))?;
        let instance_data = vk::AccelerationStructureGeometryInstancesDataKHR::default()
            .array_of_pointers(false)
            .data(vk::DeviceOrHostAddressConstKHR { device_address: instances });
        let tlas_geometry = [vk::AccelerationStructureGeometryKHR::default()
            .geometry_type(vk::GeometryTypeKHR::INSTANCES)
            .geometry(vk::AccelerationStructureGeometryDataKHR { instances: instance_data })];
        let instance_count = data.instances.len() as u32;
        let tlas_size_info = vk::AccelerationStructureBuildGeometryInfoKHR::default()
            .ty(vk::AccelerationStructureTypeKHR::TOP_LEVEL)
            .flags(build_flags)
            .mode(vk::BuildAccelerationStructureModeKHR::BUILD)
            .geometries(&tlas_geometry);
        let mut tlas_sizes = vk::AccelerationStructureBuildSizesInfoKHR::default();
        unsafe { self.accel.get_acceleration_structure_build_sizes(vk::AccelerationStructureBuildTypeKHR::DEVICE, &tlas_size_info, &[instance_count], &mut tlas_sizes) };
        self.tlas = self.create_structure("rtpipeline TLAS", vk::AccelerationStructureTypeKHR::TOP_LEVEL, tlas_sizes.acceleration_structure_size)?;
        let tlas_scratch_offset = scratch_size;
        scratch_size += tlas_sizes.build_scratch_size;

        // One scratch buffer: a region per BLAS, then the TLAS's, each at an address that is a
        // multiple of minAccelerationStructureScratchOffsetAlignment.
        let (_, scratch) = self.aligned_buffer("rtpipeline build scratch", scratch_size, vk::BufferUsageFlags::STORAGE_BUFFER, scratch_alignment, None)?;
        let blas_infos: Vec<vk::AccelerationStructureBuildGeometryInfoKHR> = geometries
            .iter()
            .zip(&blas)
            .zip(&scratch_offsets)
            .map(|((g, &dst), &offset)| {
                vk::AccelerationStructureBuildGeometryInfoKHR::default()
                    .ty(vk::AccelerationStructureTypeKHR::BOTTOM_LEVEL)
                    .flags(build_flags)
                    .mode(vk::BuildAccelerationStructureModeKHR::BUILD)
                    .dst_acceleration_structure(dst)
                    .geometries(std::slice::from_ref(g))
                    .scratch_data(vk::DeviceOrHostAddressKHR { device_address: scratch + offset })
            })
            .collect();
        let blas_ranges: Vec<[vk::AccelerationStructureBuildRangeInfoKHR; 1]> = inputs
            .iter()
            .map(|b| [vk::AccelerationStructureBuildRangeInfoKHR { primitive_count: b.triangle_count, primitive_offset: 0, first_vertex: 0, transform_offset: 0 }])
            .collect();
        let blas_range_refs: Vec<&[vk::AccelerationStructureBuildRangeInfoKHR]> = blas_ranges.iter().map(|r| &r[..]).collect();
        let tlas_info = [vk::AccelerationStructureBuildGeometryInfoKHR::default()
            .ty(vk::AccelerationStructureTypeKHR::TOP_LEVEL)
            .flags(build_flags)
            .mode(vk::BuildAccelerationStructureModeKHR::BUILD)
            .dst_acceleration_structure(self.tlas)
            .geometries(&tlas_geometry)
            .scratch_data(vk::DeviceOrHostAddressKHR { device_address: scratch + tlas_scratch_offset })];
        let tlas_range = [vk::AccelerationStructureBuildRangeInfoKHR { primitive_count: instance_count, primitive_offset: 0, first_vertex: 0, transform_offset: 0 }];

        let ts = self.timestamps;
        let accel = &self.accel;
        let d = &ctx.device;
        ctx.submit_and_wait("rtpipeline build acceleration structures", |cmd| unsafe {
            // The uploads (earlier submissions' transfers) before the builds read them.
            let uploads = [vk::MemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
                .dst_access_mask(vk::AccessFlags::SHADER_READ | vk::AccessFlags::ACCELERATION_STRUCTURE_READ_KHR)];
            d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::ACCELERATION_STRUCTURE_BUILD_KHR, vk::DependencyFlags::empty(), &uploads, &[], &[]);
            if ts != vk::QueryPool::null() {
                d.cmd_reset_query_pool(cmd, ts, 0, 2);
                d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::TOP_OF_PIPE, ts, 0);
            }
            if !blas_infos.is_empty() {
                accel.cmd_build_acceleration_structures(cmd, &blas_infos, &blas_range_refs);
            }
            // Every BLAS is built before the TLAS build reads it.
            let built = [vk::MemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::ACCELERATION_STRUCTURE_WRITE_KHR)
                .dst_access_mask(vk::AccessFlags::ACCELERATION_STRUCTURE_READ_KHR | vk::AccessFlags::ACCELERATION_STRUCTURE_WRITE_KHR)];
            d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::ACCELERATION_STRUCTURE_BUILD_KHR, vk::PipelineStageFlags::ACCELERATION_STRUCTURE_BUILD_KHR,
                vk::DependencyFlags::empty(), &built, &[], &[]);
            accel.cmd_build_acceleration_structures(cmd, &tlas_info, &[&tlas_range[..]]);
            if ts != vk::QueryPool::null() {
                d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, ts, 1);
            }
            // The TLAS is built before any later submission's ray tracing shaders read it.
            let ready = [vk::MemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::ACCELERATION_STRUCTURE_WRITE_KHR)
                .dst_access_mask(vk::AccessFlags::ACCELERATION_STRUCTURE_READ_KHR)];
            d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::ACCELERATION_STRUCTURE_BUILD_KHR, vk::PipelineStageFlags::RAY_TRACING_SHADER_KHR,
                vk::DependencyFlags::empty(), &ready, &[], &[]);
        })?;
        if ts != vk::QueryPool::null() {
            self.build_seconds = Some(self.elapsed_seconds()?);
        }
        Ok(())
    }

    fn create_pipeline(&mut self) -> Result<()> {
        let ctx = self.ctx;
        let d = &ctx.device;
        let storage = |b: u32, stage: vk::ShaderStageFlags| {
            vk::DescriptorSetLayoutBinding::default().binding(b).descriptor_type(vk::DescriptorType::STORAGE_BUFFER).descriptor_count(1).stage_flags(stage)
        };
        let bindings = [
            vk::DescriptorSetLayoutBinding::default()
                .binding(binding::TLAS)
                .descriptor_type(vk::DescriptorType::ACCELERATION_STRUCTURE_KHR)
                .descriptor_count(1)
                .stage_flags(vk::ShaderStageFlags::RAYGEN_KHR),
            storage(binding::RAYS, vk::ShaderStageFlags::RAYGEN_KHR),
            storage(binding::HITS, vk::ShaderStageFlags::RAYGEN_KHR),
            storage(binding::FIRST_TRIANGLES, vk::ShaderStageFlags::CLOSEST_HIT_KHR),
        ];
        self.set_layout = unsafe { d.create_descriptor_set_layout(&vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings), None) }.vk("vkCreateDescriptorSetLayout")?;
        ctx.name(self.set_layout, "rtpipeline set layout");
        let sets = [self.set_layout];
        let push = [vk::PushConstantRange { stage_flags: vk::ShaderStageFlags::RAYGEN_KHR, offset: 0, size: 8 }];
        self.pipeline_layout = unsafe { d.create_pipeline_layout(&vk::PipelineLayoutCreateInfo::default().set_layouts(&sets).push_constant_ranges(&push), None) }
            .vk("vkCreatePipelineLayout")?;
        ctx.name(self.pipeline_layout, "rtpipeline pipeline layout");
        let sizes = [
            vk::DescriptorPoolSize { ty: vk::DescriptorType::ACCELERATION_STRUCTURE_KHR, descriptor_count: 1 },
            vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_BUFFER, descriptor_count: 3 },
        ];
        self.descriptor_pool = unsafe { d.create_descriptor_pool(&vk::DescriptorPoolCreateInfo::default().max_sets(1).pool_sizes(&sizes), None) }.vk("vkCreateDescriptorPool")?;
        ctx.name(self.descriptor_pool, "rtpipeline descriptor pool");
        self.set = unsafe { d.allocate_descriptor_sets(&vk::DescriptorSetAllocateInfo::default().descriptor_pool(self.descriptor_pool).set_layouts(&sets)) }
            .vk("vkAllocateDescriptorSets")?[0];
        ctx.name(self.set, "rtpipeline descriptor set");
        let tlas = [self.tlas];
        let mut tlas_write = vk::WriteDescriptorSetAccelerationStructureKHR::default().acceleration_structures(&tlas);
        let first = [self.first_triangles];
        let writes = [
            vk::WriteDescriptorSet::default()
                .dst_set(self.set)
                .dst_binding(binding::TLAS)
                .descriptor_type(vk::DescriptorType::ACCELERATION_STRUCTURE_KHR)
                .descriptor_count(1)
                .push_next(&mut tlas_write),
            vk::WriteDescriptorSet::default().dst_set(self.set).dst_binding(binding::FIRST_TRIANGLES).descriptor_type(vk::DescriptorType::STORAGE_BUFFER).buffer_info(&first),
        ];
        unsafe { d.update_descriptor_sets(&writes, &[]) };

        // Stages 0 ray generation, 1 miss, 2 closest hit; groups likewise.
        let stages_spirv = [
            ("rtpipeline ray generation", spirv::RT_TRACE_RGEN, vk::ShaderStageFlags::RAYGEN_KHR),
            ("rtpipeline miss", spirv::RT_TRACE_RMISS, vk::ShaderStageFlags::MISS_KHR),
            ("rtpipeline closest hit", spirv::RT_TRACE_RCHIT, vk::ShaderStageFlags::CLOSEST_HIT_KHR),
        ];
        let mut modules = Vec::new();
        let result = (|| {
            for (name, code, _) in &stages_spirv {
                let words = ash::util::read_spv(&mut Cursor::new(code)).map_err(|e| Error::Invalid(format!("embedded SPIR-V of {name}: {e}")))?;
                let module = unsafe { d.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None) }.vk("vkCreateShaderModule")?;
                ctx.name(module, name);
                modules.push(module);
            }
            let stages: Vec<vk::PipelineShaderStageCreateInfo> = stages_spirv
                .iter()
                .zip(&modules)
                .map(|((_, _, stage), &module)| vk::PipelineShaderStageCreateInfo::default().stage(*stage).module(module).name(c"main"))
                .collect();
            let general = |shader: u32| {
                vk::RayTracingShaderGroupCreateInfoKHR::default()
                    .ty(vk::RayTracingShaderGroupTypeKHR::GENERAL)
                    .general_shader(shader)
                    .closest_hit_shader(vk::SHADER_UNUSED_KHR)
                    .any_hit_shader(vk::SHADER_UNUSED_KHR)
                    .intersection_shader(vk::SHADER_UNUSED_KHR)
            };
            let groups = [
                general(0),
                general(1),
                vk::RayTracingShaderGroupCreateInfoKHR::default()
                    .ty(vk::RayTracingShaderGroupTypeKHR::TRIANGLES_HIT_GROUP)
                    .general_shader(vk::SHADER_UNUSED_KHR)
                    .closest_hit_shader(2)
                    .any_hit_shader(vk::SHADER_UNUSED_KHR)
                    .intersection_shader(vk::SHADER_UNUSED_KHR),
            ];
            let info = [vk::RayTracingPipelineCreateInfoKHR::default()
                .stages(&stages)
                .groups(&groups)
                .max_pipeline_ray_recursion_depth(1)
                .layout(self.pipeline_layout)];
            let pipelines = unsafe { self.rt.create_ray_tracing_pipelines(vk::DeferredOperationKHR::null(), vk::PipelineCache::null(), &info, None) };
            match pipelines {
                Ok(p) => Ok(p[0]),
                Err((p, e)) => {
                    for pipeline in p.into_iter().filter(|&p| p != vk::Pipeline::null()) {
                        unsafe { d.destroy_pipeline(pipeline, None) };
                    }
                    Err(Error::Vulkan { what: "vkCreateRayTracingPipelinesKHR", result: e })
                }
            }
        })();
        for module in modules {
            unsafe { d.destroy_shader_module(module, None) };
        }
        self.pipeline = result?;
        ctx.name(self.pipeline, "rtpipeline ray tracing pipeline");

        // The shader binding table: one record per group, regions aligned as the device says.
        let props = self.properties;
        let layout = SbtLayout::new(props.shader_group_handle_size, props.shader_group_handle_alignment, props.shader_group_base_alignment);
        if layout.stride > props.max_shader_group_stride as u64 {
            return Err(Error::NoDevice(format!("{}: a shader binding table stride of {} exceeds maxShaderGroupStride {}", ctx.info.name, layout.stride, props.max_shader_group_stride)));
        }
        let handles = unsafe { self.rt.get_ray_tracing_shader_group_handles(self.pipeline, 0, 3, 3 * layout.handle_size as usize) }
            .vk("vkGetRayTracingShaderGroupHandlesKHR")?;
        let table = layout.fill(&handles);
        let (_, base) = self.aligned_buffer("rtpipeline shader binding table", layout.size, vk::BufferUsageFlags::SHADER_BINDING_TABLE_KHR, layout.base_alignment, Some(&table))?;
        self.regions = layout.regions(base);
        Ok(())
    }

    /// GPU seconds between the two timestamps of the last submission.
    fn elapsed_seconds(&self) -> Result<f64> {
        let mut ticks = [0u64; 2];
        unsafe { self.ctx.device.get_query_pool_results(self.timestamps, 0, &mut ticks, vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT) }
            .vk("vkGetQueryPoolResults")?;
        Ok(self.ctx.info.timestamp_seconds(ticks[0], ticks[1]))
    }

    fn destroy_batch(&mut self) {
        if let Some(b) = self.batch.take() {
            b.rays.destroy(self.ctx);
            b.hits.destroy(self.ctx);
            b.readback.destroy(self.ctx);
        }
    }

    /// Records one `vkCmdTraceRaysKHR` of the current batch (pipeline, set and push constants).
    fn record_trace(&self, cmd: vk::CommandBuffer, any_hit: bool) {
        let batch = self.batch.as_ref().expect("a batch");
        let d = &self.ctx.device;
        let push: Vec<u8> = [batch.count, any_hit as u32].iter().flat_map(|v| v.to_ne_bytes()).collect();
        unsafe {
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::RAY_TRACING_KHR, self.pipeline);
            d.cmd_bind_descriptor_sets(cmd, vk::PipelineBindPoint::RAY_TRACING_KHR, self.pipeline_layout, 0, &[self.set], &[]);
            d.cmd_push_constants(cmd, self.pipeline_layout, vk::ShaderStageFlags::RAYGEN_KHR, 0, &push);
            let [raygen, miss, hit, callable] = &self.regions;
            self.rt.cmd_trace_rays(cmd, raygen, miss, hit, callable, batch.launch.0, batch.launch.1, 1);
        }
    }

    /// Closest (or, with `any_hit`, any) hits of a batch of world-space rays, with the meaning
    /// of `Renderer::trace` (see the module's documentation for `work` and any-hit hits).
    pub fn trace(&mut self, rays: &[GpuRay], any_hit: bool) -> Result<Vec<GpuHit>> {
        if rays.is_empty() {
            return Ok(Vec::new());
        }
        crate::render::renderer::check_ray_tmin(rays)?;
        let ctx = self.ctx;
        let p = self.properties;
        let launch = launch_size(rays.len() as u64, p.max_launch_width, p.max_launch_height, p.max_ray_dispatch_invocation_count as u64)?;
        self.destroy_batch();
        let hit_bytes = (rays.len() * std::mem::size_of::<GpuHit>()) as u64;
        let rays_buffer = Buffer::with_data(ctx, "rtpipeline rays", bytemuck::cast_slice(rays), vk::BufferUsageFlags::STORAGE_BUFFER)?;
        let hits = match Buffer::new(ctx, "rtpipeline hits", hit_bytes, vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC, MemoryLocation::GpuOnly) {
            Ok(b) => b,
            Err(e) => {
                rays_buffer.destroy(ctx);
                return Err(e);
            }
        };
        let readback = match Buffer::new(ctx, "rtpipeline hits (readback)", hit_bytes, vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuToCpu) {
            Ok(b) => b,
            Err(e) => {
                rays_buffer.destroy(ctx);
                hits.destroy(ctx);
                return Err(e);
            }
        };
        let infos = [[rays_buffer.descriptor()], [hits.descriptor()]];
        let writes = [
            vk::WriteDescriptorSet::default().dst_set(self.set).dst_binding(binding::RAYS).descriptor_type(vk::DescriptorType::STORAGE_BUFFER).buffer_info(&infos[0]),
            vk::WriteDescriptorSet::default().dst_set(self.set).dst_binding(binding::HITS).descriptor_type(vk::DescriptorType::STORAGE_BUFFER).buffer_info(&infos[1]),
        ];
        // SAFETY: no submission that uses the set is in flight (every one is waited for).
        unsafe { ctx.device.update_descriptor_sets(&writes, &[]) };
        let (hits_raw, readback_raw) = (hits.raw, readback.raw);
        self.batch = Some(Batch { rays: rays_buffer, hits, readback, count: rays.len() as u32, launch });
        let d = &ctx.device;
        ctx.submit_and_wait("rtpipeline trace rays", |cmd| unsafe {
            // The rays and the shader binding table (uploaded by earlier submissions) before
            // the shaders read them.
            let uploads = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::TRANSFER_WRITE).dst_access_mask(vk::AccessFlags::SHADER_READ)];
            d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::RAY_TRACING_SHADER_KHR, vk::DependencyFlags::empty(), &uploads, &[], &[]);
            self.record_trace(cmd, any_hit);
            let written = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::SHADER_WRITE).dst_access_mask(vk::AccessFlags::TRANSFER_READ)];
            d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::RAY_TRACING_SHADER_KHR, vk::PipelineStageFlags::TRANSFER, vk::DependencyFlags::empty(), &written, &[], &[]);
            d.cmd_copy_buffer(cmd, hits_raw, readback_raw, &[vk::BufferCopy { src_offset: 0, dst_offset: 0, size: hit_bytes }]);
            let copied = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::TRANSFER_WRITE).dst_access_mask(vk::AccessFlags::HOST_READ)];
            d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::HOST, vk::DependencyFlags::empty(), &copied, &[], &[]);
        })?;
        let batch = self.batch.as_mut().expect("just set");
        let bytes = batch.readback.mapped_mut()?;
        Ok(bytemuck::cast_slice(&bytes[..hit_bytes as usize]).to_vec())
    }

    /// GPU seconds of one `vkCmdTraceRaysKHR` over the uploaded batch, recorded after `lead`
    /// untimed ones in the same command buffer (they keep the clocks up:
    /// `time_at_sustained_clock`).
    fn time_trace(&self, any_hit: bool, lead: u32) -> Result<f64> {
        let ts = self.timestamps;
        let d = &self.ctx.device;
        // The previous trace's writes (and, by the execution dependency, its copy's reads) of
        // the hits before the next one's writes.
        let order = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::SHADER_WRITE).dst_access_mask(vk::AccessFlags::SHADER_WRITE)];
        let stages = vk::PipelineStageFlags::RAY_TRACING_SHADER_KHR;
        self.ctx.submit_and_wait("rtpipeline trace rays (timed)", |cmd| unsafe {
            d.cmd_pipeline_barrier(cmd, stages | vk::PipelineStageFlags::TRANSFER, stages, vk::DependencyFlags::empty(), &order, &[], &[]);
            d.cmd_reset_query_pool(cmd, ts, 0, 2);
            for _ in 0..lead {
                self.record_trace(cmd, any_hit);
                d.cmd_pipeline_barrier(cmd, stages, stages, vk::DependencyFlags::empty(), &order, &[], &[]);
            }
            // Written once the lead traces have finished their ray tracing stages.
            d.cmd_write_timestamp(cmd, stages, ts, 0);
            self.record_trace(cmd, any_hit);
            d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, ts, 1);
        })?;
        self.elapsed_seconds()
    }

    /// Traces the same batch `repeats` times after [`RtPipeline::trace`] and returns its hits
    /// and the GPU seconds of each repeat's `vkCmdTraceRaysKHR` alone (as `Renderer::trace_timed`).
    pub fn trace_timed(&mut self, rays: &[GpuRay], any_hit: bool, repeats: u32) -> Result<(Vec<GpuHit>, Vec<f64>)> {
        if self.timestamps == vk::QueryPool::null() {
            return Err(Error::NoDevice(format!("{} has no timestamp queries on its compute queue", self.ctx.info.name)));
        }
        let hits = self.trace(rays, any_hit)?;
        if rays.is_empty() {
            return Ok((hits, Vec::new()));
        }
        let times = time_at_sustained_clock(self.ctx.info.clock_lead_seconds, repeats, |lead| self.time_trace(any_hit, lead))?;
        Ok((hits, times))
    }
}

impl Drop for RtPipeline<'_> {
    fn drop(&mut self) {
        let ctx = self.ctx;
        unsafe {
            let _ = ctx.device.device_wait_idle();
        }
        self.destroy_batch();
        unsafe {
            // Null handles (a failed `new`) are no-ops.
            ctx.device.destroy_pipeline(self.pipeline, None);
            // Destroying the pool frees its set.
            ctx.device.destroy_descriptor_pool(self.descriptor_pool, None);
            ctx.device.destroy_pipeline_layout(self.pipeline_layout, None);
            ctx.device.destroy_descriptor_set_layout(self.set_layout, None);
            for s in self.structures.drain(..).rev() {
                self.accel.destroy_acceleration_structure(s, None);
            }
            ctx.device.destroy_query_pool(self.timestamps, None);
        }
        // Buffers after the structures that live in them, newest first.
        while let Some(b) = self.buffers.pop() {
            b.destroy(ctx);
        }
    }
}

/// How a batch's hits from strahl's traversal and the driver's agree.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct CrossCheck {
    pub rays: u64,
    /// Rays both call a hit, or both a miss.
    pub hit_miss_agree: u64,
    /// Rays both call a hit.
    pub both_hit: u64,
    /// Of those (closest-hit queries), the same global triangle.
    pub same_triangle: u64,
    /// Of those, the same triangle or t within 1e-4 relative.
    pub hits_agree: u64,
    /// Rays that agree: hit/miss, and for closest-hit queries where both hit, triangle or t.
    pub agree: u64,
    /// `agree / rays` (1 for an empty batch).
    pub agreement: f64,
    /// The first [`CrossCheck::MAX_LISTED`] rays that disagree.
    pub mismatches: Vec<Mismatch>,
}

/// Who of the two agrees with the exact answer on a mismatch ([`CrossCheck::judge`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    Strahl,
    Driver,
    Both,
    Neither,
}

impl Verdict {
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Strahl => "strahl",
            Verdict::Driver => "driver",
            Verdict::Both => "both",
            Verdict::Neither => "neither",
        }
    }
}

/// One ray on which the two disagree.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Mismatch {
    pub ray: u64,
    pub strahl: (f32, u32, u32),
    pub driver: (f32, u32, u32),
    /// The exact (f64 brute-force) closest hit, once judged; `None` also for a true miss.
    pub exact: Option<ExactHit>,
    /// Who agrees with the exact answer; `None` until judged.
    pub right: Option<Verdict>,
    /// Each side's hit triangle in f64 ([`crate::reference::exact_triangle`]): its smallest
    /// barycentric where the ray crosses it, negative for a hit outside it (`None`: a miss, or
    /// the driver's any-hit answer, which names no triangle).
    pub strahl_margin: Option<f64>,
    pub driver_margin: Option<f64>,
}

impl CrossCheck {
    /// Mismatches listed per batch (all are counted).
    pub const MAX_LISTED: usize = 100;
    /// Relative tolerance on t.
    pub const T_TOLERANCE: f32 = 1e-4;

    /// Compares strahl's hits with the driver's, ray by ray. For any-hit queries (`any`) only
    /// hit or miss can be compared (each reports whichever hit it found first; the driver
    /// reports no triangle at all).
    pub fn new(strahl: &[GpuHit], driver: &[GpuHit], any: bool) -> CrossCheck {
        assert_eq!(strahl.len(), driver.len(), "one hit per ray from each");
        let mut c = CrossCheck { rays: strahl.len() as u64, ..Default::default() };
        for (i, (s, d)) in strahl.iter().zip(driver).enumerate() {
            let (sh, dh) = (s.instance != limits::NONE, d.instance != limits::NONE);
            let mut ok = sh == dh;
            if ok {
                c.hit_miss_agree += 1;
            }
            if sh && dh {
                c.both_hit += 1;
                if !any {
                    let same = s.triangle == d.triangle;
                    let close = (s.t - d.t).abs() <= Self::T_TOLERANCE * s.t.abs().max(d.t.abs());
                    c.same_triangle += same as u64;
                    c.hits_agree += (same || close) as u64;
                    ok = same || close;
                }
            }
            if ok {
                c.agree += 1;
            } else if c.mismatches.len() < Self::MAX_LISTED {
                c.mismatches.push(Mismatch { ray: i as u64, strahl: (s.t, s.triangle, s.instance), driver: (d.t, d.triangle, d.instance), exact: None, right: None, strahl_margin: None, driver_margin: None });
            }
        }
        c.agreement = if c.rays == 0 { 1.0 } else { c.agree as f64 / c.rays as f64 };
        c
    }

    /// Judges every listed mismatch by the exact answer, `exact(ray)` (the f64 brute force,
    /// [`crate::reference::exact_closest_hit`]): a closest-hit answer is right when it names
    /// the exact triangle or its t (within [`Self::T_TOLERANCE`]), or misses where the exact
    /// answer does; an any-hit answer when its hit or miss is the exact one's. `margin(ray,
    /// triangle, instance)` gives each side's hit triangle's smallest barycentric in f64
    /// ([`crate::reference::exact_triangle`]).
    pub fn judge(&mut self, any: bool, exact: impl Fn(u64) -> Option<ExactHit> + Sync, margin: impl Fn(u64, u32, u32) -> Option<f64> + Sync) {
        use rayon::prelude::*;
        self.mismatches.par_iter_mut().for_each(|m| {
            let e = exact(m.ray);
            let right = |(t, triangle, instance): (f32, u32, u32)| match e {
                None => instance == limits::NONE,
                Some(_) if instance == limits::NONE => false,
                Some(_) if any => true,
                Some(e) => triangle == e.triangle || (t as f64 - e.t).abs() <= Self::T_TOLERANCE as f64 * e.t.abs(),
            };
            m.right = Some(match (right(m.strahl), right(m.driver)) {
                (true, true) => Verdict::Both,
                (true, false) => Verdict::Strahl,
                (false, true) => Verdict::Driver,
                (false, false) => Verdict::Neither,
            });
            m.exact = e;
            let side = |(_, triangle, instance): (f32, u32, u32)| if instance == limits::NONE || triangle == UNKNOWN { None } else { margin(m.ray, triangle, instance) };
            m.strahl_margin = side(m.strahl);
            m.driver_margin = side(m.driver);
        });
    }

    /// Listed mismatches judged so far.
    pub fn judged(&self) -> u64 {
        self.mismatches.iter().filter(|m| m.right.is_some()).count() as u64
    }

    /// Judged mismatches strahl got right (alone or with the driver).
    pub fn strahl_right(&self) -> u64 {
        self.mismatches.iter().filter(|m| matches!(m.right, Some(Verdict::Strahl | Verdict::Both))).count() as u64
    }

    /// Judged mismatches the driver got right (alone or with strahl).
    pub fn driver_right(&self) -> u64 {
        self.mismatches.iter().filter(|m| matches!(m.right, Some(Verdict::Driver | Verdict::Both))).count() as u64
    }

    /// Rays that disagree (all of them, listed or not).
    pub fn mismatch_count(&self) -> u64 {
        self.rays - self.agree
    }
}
