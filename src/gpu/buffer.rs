//! Named buffers with gpu-allocator memory, uploads through a staging buffer and readbacks.

use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;

use super::Context;
use crate::error::{Error, Result, VkContext};

/// A buffer and its memory. Destroy it with [`Buffer::destroy`] before the context goes.
pub struct Buffer {
    pub raw: vk::Buffer,
    pub size: u64,
    pub name: String,
    allocation: Option<Allocation>,
}

impl Buffer {
    /// A buffer of at least `size` bytes (zero-sized buffers are rounded up to 16 bytes, since
    /// Vulkan forbids them and every binding needs something bound).
    pub fn new(ctx: &Context, name: &str, size: u64, usage: vk::BufferUsageFlags, location: MemoryLocation) -> Result<Buffer> {
        let size = size.max(16);
        let info = vk::BufferCreateInfo::default().size(size).usage(usage).sharing_mode(vk::SharingMode::EXCLUSIVE);
        let raw = unsafe { ctx.device.create_buffer(&info, None) }.vk("vkCreateBuffer")?;
        ctx.name(raw, name);
        let requirements = unsafe { ctx.device.get_buffer_memory_requirements(raw) };
        let allocation = ctx.allocator().allocate(&AllocationCreateDesc {
            name,
            requirements,
            location,
            linear: true,
            allocation_scheme: AllocationScheme::GpuAllocatorManaged,
        });
        let allocation = match allocation {
            Ok(a) => a,
            Err(e) => {
                unsafe { ctx.device.destroy_buffer(raw, None) };
                return Err(Error::Allocation { name: name.into(), message: format!("{size} bytes: {e}") });
            }
        };
        if let Err(e) = unsafe { ctx.device.bind_buffer_memory(raw, allocation.memory(), allocation.offset()) } {
            let _ = ctx.allocator().free(allocation);
            unsafe { ctx.device.destroy_buffer(raw, None) };
            return Err(Error::Vulkan { what: "vkBindBufferMemory", result: e });
        }
        Ok(Buffer { raw, size, name: name.into(), allocation: Some(allocation) })
    }

    /// A device-local buffer holding `data`, uploaded through a staging buffer.
    pub fn with_data(ctx: &Context, name: &str, data: &[u8], usage: vk::BufferUsageFlags) -> Result<Buffer> {
        let buffer = Buffer::new(ctx, name, data.len() as u64, usage | vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuOnly)?;
        if let Err(e) = buffer.upload(ctx, data) {
            buffer.destroy(ctx);
            return Err(e);
        }
        Ok(buffer)
    }

    /// Writes `data` at offset 0, through a temporary staging buffer.
    pub fn upload(&self, ctx: &Context, data: &[u8]) -> Result<()> {
        if data.is_empty() {
            return Ok(());
        }
        let mut staging = Buffer::new(ctx, &format!("{} (staging)", self.name), data.len() as u64, vk::BufferUsageFlags::TRANSFER_SRC, MemoryLocation::CpuToGpu)?;
        let result = (|| {
            staging.mapped_mut()?[..data.len()].copy_from_slice(data);
            let region = [vk::BufferCopy { src_offset: 0, dst_offset: 0, size: data.len() as u64 }];
            ctx.submit_and_wait(&format!("upload {}", self.name), |cmd| unsafe {
                ctx.device.cmd_copy_buffer(cmd, staging.raw, self.raw, &region);
            })
        })();
        staging.destroy(ctx);
        result
    }

    /// Copies the first `size` bytes back to the host.
    pub fn download(&self, ctx: &Context, size: u64) -> Result<Vec<u8>> {
        let mut readback = Buffer::new(ctx, &format!("{} (readback)", self.name), size, vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuToCpu)?;
        let result = (|| {
            let region = [vk::BufferCopy { src_offset: 0, dst_offset: 0, size }];
            ctx.submit_and_wait(&format!("download {}", self.name), |cmd| unsafe {
                let barrier = [vk::MemoryBarrier::default()
                    .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
                    .dst_access_mask(vk::AccessFlags::TRANSFER_READ)];
                ctx.device.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
                    vk::PipelineStageFlags::TRANSFER, vk::DependencyFlags::empty(), &barrier, &[], &[]);
                ctx.device.cmd_copy_buffer(cmd, self.raw, readback.raw, &region);
            })?;
            Ok(readback.mapped_mut()?[..size as usize].to_vec())
        })();
        readback.destroy(ctx);
        result
    }

    /// The host-visible bytes of a `CpuToGpu` or `GpuToCpu` buffer.
    pub fn mapped_mut(&mut self) -> Result<&mut [u8]> {
        let name = self.name.clone();
        self.allocation
            .as_mut()
            .and_then(|a| a.mapped_slice_mut())
            .ok_or(Error::Allocation { name, message: "memory is not host-visible".into() })
    }

    pub fn descriptor(&self) -> vk::DescriptorBufferInfo {
        vk::DescriptorBufferInfo { buffer: self.raw, offset: 0, range: vk::WHOLE_SIZE }
    }

    pub fn destroy(mut self, ctx: &Context) {
        if let Some(a) = self.allocation.take() {
            if let Err(e) = ctx.allocator().free(a) {
                log::error!("freeing {}: {e}", self.name);
            }
        }
        unsafe { ctx.device.destroy_buffer(self.raw, None) };
    }
}
