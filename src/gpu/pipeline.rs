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
/// Number of bindings in set 0 (they are numbered densely from 0).
pub const BINDING_COUNT: u32 = binding::ASSIGN_PERMUTATION + 1;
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
    let stage = vk::PipelineShaderStageCreateInfo::default()
        .stage(vk::ShaderStageFlags::COMPUTE)
        .module(module)
        .name(c"main")
        .specialization_info(&spec);
    let info = [vk::ComputePipelineCreateInfo::default().stage(stage).layout(layouts.pipeline)];
    let result = unsafe { ctx.device.create_compute_pipelines(cache, &info, None) };
    unsafe { ctx.device.destroy_shader_module(module, None) };
    let pipeline = result.map_err(|(_, e)| Error::Vulkan { what: "vkCreateComputePipelines", result: e })?[0];
    ctx.name(pipeline, name);
    Ok(pipeline)
}
