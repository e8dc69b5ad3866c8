//! The descriptor set layout every kernel shares, and compute pipelines with specialization constants.

use std::io::Cursor;

use ash::vk;

use super::Context;
use crate::error::{Error, Result, VkContext};
use crate::layout::binding;

/// SPIR-V embedded by build.rs.
pub mod spirv {
    include!(concat!(env!("OUT_DIR"), "/shaders.rs"));
}

/// Bindings that are uniform buffers; every other binding of set 0 is a storage buffer.
const UNIFORM_BINDINGS: [u32; 2] = [binding::PARAMS, binding::NODES_UNIFORM];
/// Number of bindings in set 0 (they are numbered densely from 0, up to the wavefront's
/// buffers; `TARGET`, which the embedding API binds in set 1, has an unused slot here too).
pub const BINDING_COUNT: u32 = binding::WF_COUNTS + 1;
/// Bytes of push constants any kernel may use.
pub const PUSH_CONSTANT_BYTES: u32 = 16;

pub fn descriptor_type(b: u32) -> vk::DescriptorType {
    if UNIFORM_BINDINGS.contains(&b) { vk::DescriptorType::UNIFORM_BUFFER } else { vk::DescriptorType::STORAGE_BUFFER }
}

/// The set layout and pipeline layout shared by every kernel.
pub struct Layouts {
    pub set: vk::DescriptorSetLayout,
    pub pipeline: vk::PipelineLayout,
}

impl Layouts {
    pub fn new(ctx: &Context) -> Result<Layouts> {
        let bindings: Vec<_> = (0..BINDING_COUNT)
            .map(|b| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(b)
                    .descriptor_type(descriptor_type(b))
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        let set = unsafe { ctx.device.create_descriptor_set_layout(&vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings), None) }
            .vk("vkCreateDescriptorSetLayout")?;
        ctx.name(set, "strahl set layout");
        let ranges = [vk::PushConstantRange { stage_flags: vk::ShaderStageFlags::COMPUTE, offset: 0, size: PUSH_CONSTANT_BYTES }];
        let sets = [set];
        let pipeline = unsafe { ctx.device.create_pipeline_layout(&vk::PipelineLayoutCreateInfo::default().set_layouts(&sets).push_constant_ranges(&ranges), None) };
        let pipeline = match pipeline {
            Ok(p) => p,
            Err(e) => {
                unsafe { ctx.device.destroy_descriptor_set_layout(set, None) };
                return Err(Error::Vulkan { what: "vkCreatePipelineLayout", result: e });
            }
        };
        ctx.name(pipeline, "strahl pipeline layout");
        Ok(Layouts { set, pipeline })
    }

    pub fn destroy(self, ctx: &Context) {
        unsafe {
            ctx.device.destroy_pipeline_layout(self.pipeline, None);
            ctx.device.destroy_descriptor_set_layout(self.set, None);
        }
    }
}

/// A compute pipeline built from embedded SPIR-V with `(constant id, value)` specializations.
pub fn compute_pipeline(ctx: &Context, layouts: &Layouts, name: &str, spirv: &[u8], specialization: &[(u32, u32)]) -> Result<vk::Pipeline> {
    compute_pipeline_cached(ctx, layouts, name, spirv, specialization, vk::PipelineCache::null())
}

/// [`compute_pipeline`] through a `VkPipelineCache` (null: none), so a pipeline the driver has
/// compiled before, in this run or a saved one (`super::pipeline_cache`), is not compiled again.
pub fn compute_pipeline_cached(
    ctx: &Context, layouts: &Layouts, name: &str, spirv: &[u8], specialization: &[(u32, u32)], cache: vk::PipelineCache,
) -> Result<vk::Pipeline> {
    compute_pipeline_sized(ctx, layouts, name, spirv, specialization, cache, None)
}

/// A subgroup size a compute pipeline is created with (VK_EXT_subgroup_size_control, core in
/// Vulkan 1.3): `VkPipelineShaderStageRequiredSubgroupSizeCreateInfo::requiredSubgroupSize`,
/// and with `full` the `REQUIRE_FULL_SUBGROUPS` stage flag (every subgroup of a workgroup has
/// all `size` invocations active). Made by [`subgroup_request`], which checks it against the
/// device.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct SubgroupRequest {
    pub size: u32,
    pub full: bool,
}

/// Checks a subgroup size asked for (`None`: the device's default size) against the device
/// alone: a power of two within [`minSubgroupSize`, `maxSubgroupSize`]. `Ok(None)` where the
/// device (or the host, for `Context::from_raw`) has no subgroup size control and nothing was
/// asked: pipelines are then created as before and the driver picks the size.
///
/// # Errors
/// [`Error::NoDevice`] for a size asked of a device without subgroup size control;
/// [`Error::Invalid`] for a size outside the device's range or not a power of two.
pub fn check_subgroup_size(ctx: &Context, size: Option<u32>) -> Result<Option<u32>> {
    let info = &ctx.info;
    let control = info.subgroup_size_control.filter(|c| c.compute());
    let Some(c) = control else {
        return match size {
            None => Ok(None),
            Some(s) => Err(Error::NoDevice(format!(
                "{}: subgroup size {s} asked for, but the device has no subgroup size control (VK_EXT_subgroup_size_control with subgroupSizeControl for compute{}); its default size is {}",
                info.name, if ctx.owns_device() { "" } else { ", enabled by the host" }, info.subgroup_size
            ))),
        };
    };
    let s = size.unwrap_or(info.subgroup_size);
    if !s.is_power_of_two() || s < c.min_size || s > c.max_size {
        return Err(Error::Invalid(format!(
            "{}: subgroup size {s} is not supported: required sizes must be powers of two from {} to {} (default {})",
            info.name, c.min_size, c.max_size, info.subgroup_size
        )));
    }
    Ok(Some(s))
}

/// The [`SubgroupRequest`] for a kernel of workgroup size `local` (x, y, z) with subgroup size
/// `size` ([`check_subgroup_size`]'s answer; `None` gives `None`). Full subgroups are required
/// where the device has `computeFullSubgroups` and `local.x` is a multiple of the size, which
/// Vulkan demands for the flag (VUID-VkPipelineShaderStageCreateInfo-flags-02759).
///
/// # Errors
/// [`Error::Invalid`] when the workgroup has more than `maxComputeWorkgroupSubgroups` subgroups
/// of that size (VUID-VkPipelineShaderStageCreateInfo-pNext-02757).
pub fn subgroup_request(ctx: &Context, size: Option<u32>, local: (u32, u32, u32)) -> Result<Option<SubgroupRequest>> {
    let (Some(size), Some(c)) = (size, ctx.info.subgroup_size_control) else { return Ok(None) };
    let invocations = local.0 * local.1 * local.2;
    if invocations > size * c.max_compute_workgroup_subgroups {
        return Err(Error::Invalid(format!(
            "{}: a workgroup of {invocations} invocations needs more than maxComputeWorkgroupSubgroups ({}) subgroups of {size}",
            ctx.info.name, c.max_compute_workgroup_subgroups
        )));
    }
    Ok(Some(SubgroupRequest { size, full: c.full_subgroups && local.0 % size == 0 }))
}

/// [`compute_pipeline_cached`] with a required subgroup size (`None`: the driver's choice).
pub fn compute_pipeline_sized(
    ctx: &Context, layouts: &Layouts, name: &str, spirv: &[u8], specialization: &[(u32, u32)], cache: vk::PipelineCache,
    subgroup: Option<SubgroupRequest>,
) -> Result<vk::Pipeline> {
    create_compute_pipeline(ctx, layouts.pipeline, name, spirv, specialization, cache, subgroup, vk::PipelineCreateFlags::empty())
}

/// A compute pipeline named `name` from `spirv`'s `main`, with `specialization` as
/// (constant id, u32 value) pairs, a required subgroup size (`None`: the driver's choice) and
/// creation `flags` (e.g. `CAPTURE_STATISTICS_KHR` for the profiler's shader statistics).
#[allow(clippy::too_many_arguments)]
pub fn create_compute_pipeline(
    ctx: &Context, layout: vk::PipelineLayout, name: &str, spirv: &[u8], specialization: &[(u32, u32)], cache: vk::PipelineCache,
    subgroup: Option<SubgroupRequest>, flags: vk::PipelineCreateFlags,
) -> Result<vk::Pipeline> {
    if subgroup.is_some() && !ctx.subgroup_size_control_enabled() {
        return Err(Error::NoDevice(format!("{name}: a required subgroup size needs subgroup size control, which {} lacks", ctx.info.name)));
    }
    let code = ash::util::read_spv(&mut Cursor::new(spirv)).map_err(|e| Error::Invalid(format!("embedded SPIR-V of {name}: {e}")))?;
    let module = unsafe { ctx.device.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&code), None) }.vk("vkCreateShaderModule")?;
    ctx.name(module, name);
    let entries: Vec<vk::SpecializationMapEntry> = specialization
        .iter()
        .enumerate()
        .map(|(i, &(id, _))| vk::SpecializationMapEntry { constant_id: id, offset: 4 * i as u32, size: 4 })
        .collect();
    let data: Vec<u8> = specialization.iter().flat_map(|&(_, v)| v.to_ne_bytes()).collect();
    let spec = vk::SpecializationInfo::default().map_entries(&entries).data(&data);
    let mut required = vk::PipelineShaderStageRequiredSubgroupSizeCreateInfo::default().required_subgroup_size(subgroup.map_or(0, |r| r.size));
    let mut stage = vk::PipelineShaderStageCreateInfo::default()
        .stage(vk::ShaderStageFlags::COMPUTE)
        .module(module)
        .name(c"main")
        .specialization_info(&spec);
    if let Some(r) = subgroup {
        stage = stage.push_next(&mut required);
        if r.full {
            stage = stage.flags(vk::PipelineShaderStageCreateFlags::REQUIRE_FULL_SUBGROUPS);
        }
    }
    let info = [vk::ComputePipelineCreateInfo::default().flags(flags).stage(stage).layout(layout)];
    let result = unsafe { ctx.device.create_compute_pipelines(cache, &info, None) };
    unsafe { ctx.device.destroy_shader_module(module, None) };
    let pipeline = result.map_err(|(_, e)| Error::Vulkan { what: "vkCreateComputePipelines", result: e })?[0];
    ctx.name(pipeline, name);
    Ok(pipeline)
}
