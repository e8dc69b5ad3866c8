//! The viewer's presentation: surface, swapchain, the canvas strahl resolves into, one frame in
//! flight, and screenshots read back from the presented image.

use std::path::Path;

use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;
use raw_window_handle::{RawDisplayHandle, RawWindowHandle};

use crate::embed::{FrameRequest, Target};
use crate::error::{Error, Result, VkContext};
use crate::gpu::{Buffer, Context};
use crate::render::Renderer;

/// The storage image strahl writes; blitted into the swapchain image every frame.
struct Canvas {
    image: vk::Image,
    view: vk::ImageView,
    allocation: Option<Allocation>,
}

pub struct Presenter {
    surface_fn: ash::khr::surface::Instance,
    swapchain_fn: ash::khr::swapchain::Device,
    surface: vk::SurfaceKHR,
    swapchain: vk::SwapchainKHR,
    format: vk::SurfaceFormatKHR,
    extent: vk::Extent2D,
    /// The window size the swapchain was built for.
    built_for: (u32, u32),
    images: Vec<vk::Image>,
    /// Signalled by each image's frame, waited on by its present.
    rendered: Vec<vk::Semaphore>,
    acquired: vk::Semaphore,
    fence: vk::Fence,
    pool: vk::CommandPool,
    cmd: vk::CommandBuffer,
    canvas: Option<Canvas>,
    /// The canvas format: 8-bit UNORM with strahl's tone map for UNORM swapchains; 16-bit float
    /// (linear, the blit encodes) for sRGB ones.
    canvas_format: vk::Format,
    readback: Option<Buffer>,
    can_read_back: bool,
    out_of_date: bool,
}

const COLOR: vk::ImageSubresourceRange =
    vk::ImageSubresourceRange { aspect_mask: vk::ImageAspectFlags::COLOR, base_mip_level: 0, level_count: 1, base_array_layer: 0, layer_count: 1 };
const COLOR_LAYERS: vk::ImageSubresourceLayers = vk::ImageSubresourceLayers { aspect_mask: vk::ImageAspectFlags::COLOR, mip_level: 0, base_array_layer: 0, layer_count: 1 };

fn image_barrier(image: vk::Image, old: vk::ImageLayout, new: vk::ImageLayout, src: vk::AccessFlags, dst: vk::AccessFlags) -> vk::ImageMemoryBarrier<'static> {
    vk::ImageMemoryBarrier::default()
        .old_layout(old)
        .new_layout(new)
        .src_access_mask(src)
        .dst_access_mask(dst)
        .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
        .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
        .image(image)
        .subresource_range(COLOR)
}

impl Presenter {
    /// A surface on the window and a swapchain of `width` × `height` (or the surface's size).
    pub fn new(ctx: &Context, display: RawDisplayHandle, window: RawWindowHandle, width: u32, height: u32) -> Result<Presenter> {
        let surface_fn = ash::khr::surface::Instance::new(&ctx.entry, &ctx.instance);
        let swapchain_fn = ash::khr::swapchain::Device::new(&ctx.instance, &ctx.device);
        // SAFETY: the handles come from a live winit window, which outlives the presenter.
        let surface = unsafe { ash_window::create_surface(&ctx.entry, &ctx.instance, display, window, None) }.vk("vkCreateSurfaceKHR")?;
        let mut p = Presenter {
            surface_fn,
            swapchain_fn,
            surface,
            swapchain: vk::SwapchainKHR::null(),
            format: vk::SurfaceFormatKHR::default(),
            extent: vk::Extent2D::default(),
            built_for: (0, 0),
            images: Vec::new(),
            rendered: Vec::new(),
            acquired: vk::Semaphore::null(),
            fence: vk::Fence::null(),
            pool: vk::CommandPool::null(),
            cmd: vk::CommandBuffer::null(),
            canvas: None,
            canvas_format: vk::Format::R8G8B8A8_UNORM,
            readback: None,
            can_read_back: false,
            out_of_date: false,
        };
        match p.init(ctx, width, height) {
            Ok(()) => Ok(p),
            Err(e) => {
                p.destroy(ctx);
                Err(e)
            }
        }
    }

    fn init(&mut self, ctx: &Context, width: u32, height: u32) -> Result<()> {
        let supported = unsafe { self.surface_fn.get_physical_device_surface_support(ctx.physical_device, ctx.queue_family, self.surface) }
            .vk("vkGetPhysicalDeviceSurfaceSupportKHR")?;
        if !supported {
            return Err(Error::NoDevice(format!("{}'s compute queue family cannot present to this window", ctx.info.name)));
        }
        let d = &ctx.device;
        unsafe {
            self.acquired = d.create_semaphore(&vk::SemaphoreCreateInfo::default(), None).vk("vkCreateSemaphore")?;
            ctx.name(self.acquired, "viewer image acquired");
            self.fence = d.create_fence(&vk::FenceCreateInfo::default().flags(vk::FenceCreateFlags::SIGNALED), None).vk("vkCreateFence")?;
            ctx.name(self.fence, "viewer frame fence");
            let pool_info = vk::CommandPoolCreateInfo::default().queue_family_index(ctx.queue_family).flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
            self.pool = d.create_command_pool(&pool_info, None).vk("vkCreateCommandPool")?;
            ctx.name(self.pool, "viewer command pool");
            let alloc = vk::CommandBufferAllocateInfo::default().command_pool(self.pool).command_buffer_count(1);
            self.cmd = d.allocate_command_buffers(&alloc).vk("vkAllocateCommandBuffers")?[0];
            ctx.name(self.cmd, "viewer frame");
        }
        self.rebuild(ctx, width, height)
    }

    pub fn extent(&self) -> vk::Extent2D {
        self.extent
    }

    /// Whether the swapchain must be rebuilt before the next frame (window resized, or the
    /// presentation engine said it is out of date).
    pub fn needs_rebuild(&self, width: u32, height: u32) -> bool {
        self.out_of_date || self.built_for != (width, height)
    }

    /// Waits for the frame in flight, so strahl and the presenter's resources are idle.
    pub fn wait_idle_frame(&self, ctx: &Context) -> Result<()> {
        unsafe { ctx.device.wait_for_fences(&[self.fence], true, u64::MAX) }.vk("vkWaitForFences")
    }

    /// Rebuilds the swapchain and canvas for a window of `width` × `height`.
    pub fn rebuild(&mut self, ctx: &Context, width: u32, height: u32) -> Result<()> {
        let d = &ctx.device;
        unsafe { d.device_wait_idle() }.vk("vkDeviceWaitIdle")?;
        let caps = unsafe { self.surface_fn.get_physical_device_surface_capabilities(ctx.physical_device, self.surface) }
            .vk("vkGetPhysicalDeviceSurfaceCapabilitiesKHR")?;
        let formats = unsafe { self.surface_fn.get_physical_device_surface_formats(ctx.physical_device, self.surface) }
            .vk("vkGetPhysicalDeviceSurfaceFormatsKHR")?;
        let modes = unsafe { self.surface_fn.get_physical_device_surface_present_modes(ctx.physical_device, self.surface) }
            .vk("vkGetPhysicalDeviceSurfacePresentModesKHR")?;
        // strahl's tone map already sRGB-encodes, so a UNORM swapchain shows its bytes as they are.
        let unorm = formats.iter().find(|f| matches!(f.format, vk::Format::B8G8R8A8_UNORM | vk::Format::R8G8B8A8_UNORM));
        self.format = *unorm.or(formats.first()).ok_or_else(|| Error::NoDevice("the surface reports no format".into()))?;
        self.canvas_format = if unorm.is_some() { vk::Format::R8G8B8A8_UNORM } else { vk::Format::R16G16B16A16_SFLOAT };
        // Progressive rendering wants every frame it can get: no vsync wait where avoidable.
        let mode = [vk::PresentModeKHR::MAILBOX, vk::PresentModeKHR::IMMEDIATE].into_iter().find(|m| modes.contains(m)).unwrap_or(vk::PresentModeKHR::FIFO);
        self.extent = if caps.current_extent.width != u32::MAX {
            caps.current_extent
        } else {
            vk::Extent2D {
                width: width.clamp(caps.min_image_extent.width, caps.max_image_extent.width),
                height: height.clamp(caps.min_image_extent.height, caps.max_image_extent.height),
            }
        };
        self.built_for = (width, height);
        self.out_of_date = false;
        if self.extent.width == 0 || self.extent.height == 0 {
            return Err(Error::Invalid("the window has no area".into()));
        }
        self.can_read_back = caps.supported_usage_flags.contains(vk::ImageUsageFlags::TRANSFER_SRC);
        let mut usage = vk::ImageUsageFlags::TRANSFER_DST;
        if self.can_read_back {
            usage |= vk::ImageUsageFlags::TRANSFER_SRC;
        }
        let count = if caps.max_image_count == 0 { caps.min_image_count + 1 } else { (caps.min_image_count + 1).min(caps.max_image_count) };
        let alpha = [vk::CompositeAlphaFlagsKHR::OPAQUE, vk::CompositeAlphaFlagsKHR::INHERIT, vk::CompositeAlphaFlagsKHR::PRE_MULTIPLIED, vk::CompositeAlphaFlagsKHR::POST_MULTIPLIED]
            .into_iter()
            .find(|a| caps.supported_composite_alpha.contains(*a))
            .unwrap_or(vk::CompositeAlphaFlagsKHR::OPAQUE);
        let info = vk::SwapchainCreateInfoKHR::default()
            .surface(self.surface)
            .min_image_count(count)
            .image_format(self.format.format)
            .image_color_space(self.format.color_space)
            .image_extent(self.extent)
            .image_array_layers(1)
            .image_usage(usage)
            .image_sharing_mode(vk::SharingMode::EXCLUSIVE)
            .pre_transform(caps.current_transform)
            .composite_alpha(alpha)
            .present_mode(mode)
            .clipped(true)
            .old_swapchain(self.swapchain);
        let swapchain = unsafe { self.swapchain_fn.create_swapchain(&info, None) }.vk("vkCreateSwapchainKHR")?;
        ctx.name(swapchain, "viewer swapchain");
        if self.swapchain != vk::SwapchainKHR::null() {
            unsafe { self.swapchain_fn.destroy_swapchain(self.swapchain, None) };
        }
        self.swapchain = swapchain;
        self.images = unsafe { self.swapchain_fn.get_swapchain_images(swapchain) }.vk("vkGetSwapchainImagesKHR")?;
        for s in self.rendered.drain(..) {
            unsafe { d.destroy_semaphore(s, None) };
        }
        for i in 0..self.images.len() {
            let s = unsafe { d.create_semaphore(&vk::SemaphoreCreateInfo::default(), None) }.vk("vkCreateSemaphore")?;
            ctx.name(s, &format!("viewer image {i} rendered"));
            self.rendered.push(s);
        }
        self.destroy_canvas(ctx);
        self.canvas = Some(self.create_canvas(ctx)?);
        let bytes = self.extent.width as u64 * self.extent.height as u64 * 4;
        if let Some(old) = self.readback.take() {
            old.destroy(ctx);
        }
        self.readback = Some(Buffer::new(ctx, "viewer screenshot", bytes, vk::BufferUsageFlags::TRANSFER_DST, MemoryLocation::GpuToCpu)?);
        log::info!("swapchain {}x{} {:?} {:?}, {} images", self.extent.width, self.extent.height, self.format.format, mode, self.images.len());
        Ok(())
    }

    fn create_canvas(&self, ctx: &Context) -> Result<Canvas> {
        let d = &ctx.device;
        let info = vk::ImageCreateInfo::default()
            .image_type(vk::ImageType::TYPE_2D)
            .format(self.canvas_format)
            .extent(vk::Extent3D { width: self.extent.width, height: self.extent.height, depth: 1 })
            .mip_levels(1)
            .array_layers(1)
            .samples(vk::SampleCountFlags::TYPE_1)
            .tiling(vk::ImageTiling::OPTIMAL)
            .usage(vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC);
        let image = unsafe { d.create_image(&info, None) }.vk("vkCreateImage")?;
        ctx.name(image, "viewer canvas");
        let requirements = unsafe { d.get_image_memory_requirements(image) };
        let desc = AllocationCreateDesc { name: "viewer canvas", requirements, location: MemoryLocation::GpuOnly, linear: false, allocation_scheme: AllocationScheme::GpuAllocatorManaged };
        let allocation = match ctx.allocator().allocate(&desc) {
            Ok(a) => a,
            Err(e) => {
                unsafe { d.destroy_image(image, None) };
                return Err(Error::Allocation { name: "viewer canvas".into(), message: e.to_string() });
            }
        };
        let mut canvas = Canvas { image, view: vk::ImageView::null(), allocation: Some(allocation) };
        let a = canvas.allocation.as_ref().expect("just set");
        let bound = unsafe { d.bind_image_memory(image, a.memory(), a.offset()) }.vk("vkBindImageMemory");
        let view = bound.and_then(|_| {
            let view_info = vk::ImageViewCreateInfo::default().image(image).view_type(vk::ImageViewType::TYPE_2D).format(self.canvas_format).subresource_range(COLOR);
            unsafe { d.create_image_view(&view_info, None) }.vk("vkCreateImageView")
        });
        match view {
            Ok(v) => {
                canvas.view = v;
                ctx.name(v, "viewer canvas view");
                Ok(canvas)
            }
            Err(e) => {
                destroy_canvas(ctx, canvas);
                Err(e)
            }
        }
    }

    fn destroy_canvas(&mut self, ctx: &Context) {
        if let Some(c) = self.canvas.take() {
            destroy_canvas(ctx, c);
        }
    }

    /// Renders one frame with strahl and presents it; with `screenshot`, also copies the
    /// presented image for [`Presenter::save_screenshot`]. Returns the samples per pixel shown,
    /// or `None` when the swapchain was out of date (nothing was drawn).
    pub fn frame(&mut self, ctx: &Context, renderer: &mut Renderer, request: &FrameRequest, screenshot: bool) -> Result<Option<u32>> {
        let d = &ctx.device;
        let acquired = unsafe { self.swapchain_fn.acquire_next_image(self.swapchain, u64::MAX, self.acquired, vk::Fence::null()) };
        let index = match acquired {
            Ok((index, suboptimal)) => {
                self.out_of_date |= suboptimal;
                index
            }
            Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => {
                self.out_of_date = true;
                return Ok(None);
            }
            Err(e) => return Err(Error::Vulkan { what: "vkAcquireNextImageKHR", result: e }),
        };
        let image = self.images[index as usize];
        let canvas = self.canvas.as_ref().expect("a canvas exists after rebuild");
        let screenshot = screenshot && self.can_read_back;
        let request = FrameRequest { tone_map: self.canvas_format == vk::Format::R8G8B8A8_UNORM, ..request.clone() };
        let frames;
        unsafe {
            d.reset_fences(&[self.fence]).vk("vkResetFences")?;
            d.reset_command_buffer(self.cmd, vk::CommandBufferResetFlags::empty()).vk("vkResetCommandBuffer")?;
            d.begin_command_buffer(self.cmd, &vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT)).vk("vkBeginCommandBuffer")?;
            // The canvas is rewritten whole every frame, so its old contents may be discarded.
            let target = Target { image: canvas.image, view: canvas.view, extent: self.extent, layout: vk::ImageLayout::UNDEFINED };
            // SAFETY: the command buffer is recording, outside a render pass, and goes to the
            // context's queue after the previous frame's (whose fence was waited on).
            frames = renderer.record(self.cmd, &target, &request)?.frames;
            // strahl leaves the canvas in GENERAL after a COMPUTE_SHADER write; the blit reads it.
            let to_blit = [
                image_barrier(canvas.image, vk::ImageLayout::GENERAL, vk::ImageLayout::TRANSFER_SRC_OPTIMAL, vk::AccessFlags::SHADER_WRITE, vk::AccessFlags::TRANSFER_READ),
                image_barrier(image, vk::ImageLayout::UNDEFINED, vk::ImageLayout::TRANSFER_DST_OPTIMAL, vk::AccessFlags::empty(), vk::AccessFlags::TRANSFER_WRITE),
            ];
            d.cmd_pipeline_barrier(self.cmd, vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::TRANSFER,
                vk::DependencyFlags::empty(), &[], &[], &to_blit);
            let corner = vk::Offset3D { x: self.extent.width as i32, y: self.extent.height as i32, z: 1 };
            let blit = vk::ImageBlit { src_subresource: COLOR_LAYERS, src_offsets: [vk::Offset3D::default(), corner], dst_subresource: COLOR_LAYERS, dst_offsets: [vk::Offset3D::default(), corner] };
            d.cmd_blit_image(self.cmd, canvas.image, vk::ImageLayout::TRANSFER_SRC_OPTIMAL, image, vk::ImageLayout::TRANSFER_DST_OPTIMAL, &[blit], vk::Filter::NEAREST);
            let mut layout = vk::ImageLayout::TRANSFER_DST_OPTIMAL;
            let mut access = vk::AccessFlags::TRANSFER_WRITE;
            if screenshot {
                // Read back exactly what is presented: the swapchain image after the blit.
                let to_copy = [image_barrier(image, layout, vk::ImageLayout::TRANSFER_SRC_OPTIMAL, access, vk::AccessFlags::TRANSFER_READ)];
                d.cmd_pipeline_barrier(self.cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::TRANSFER, vk::DependencyFlags::empty(), &[], &[], &to_copy);
                let region = vk::BufferImageCopy { image_subresource: COLOR_LAYERS, image_extent: vk::Extent3D { width: self.extent.width, height: self.extent.height, depth: 1 }, ..Default::default() };
                let readback = self.readback.as_ref().expect("a readback buffer exists after rebuild").raw;
                d.cmd_copy_image_to_buffer(self.cmd, image, vk::ImageLayout::TRANSFER_SRC_OPTIMAL, readback, &[region]);
                let to_host = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::TRANSFER_WRITE).dst_access_mask(vk::AccessFlags::HOST_READ)];
                d.cmd_pipeline_barrier(self.cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::HOST, vk::DependencyFlags::empty(), &to_host, &[], &[]);
                layout = vk::ImageLayout::TRANSFER_SRC_OPTIMAL;
                access = vk::AccessFlags::TRANSFER_READ;
            }
            let to_present = [image_barrier(image, layout, vk::ImageLayout::PRESENT_SRC_KHR, access, vk::AccessFlags::empty())];
            d.cmd_pipeline_barrier(self.cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::BOTTOM_OF_PIPE, vk::DependencyFlags::empty(), &[], &[], &to_present);
            d.end_command_buffer(self.cmd).vk("vkEndCommandBuffer")?;
            let waits = [self.acquired];
            let stages = [vk::PipelineStageFlags::TRANSFER];
            let cmds = [self.cmd];
            let signals = [self.rendered[index as usize]];
            let submit = [vk::SubmitInfo::default().wait_semaphores(&waits).wait_dst_stage_mask(&stages).command_buffers(&cmds).signal_semaphores(&signals)];
            d.queue_submit(ctx.queue, &submit, self.fence).vk("vkQueueSubmit")?;
            let swapchains = [self.swapchain];
            let indices = [index];
            let present = vk::PresentInfoKHR::default().wait_semaphores(&signals).swapchains(&swapchains).image_indices(&indices);
            match self.swapchain_fn.queue_present(ctx.queue, &present) {
                Ok(suboptimal) => self.out_of_date |= suboptimal,
                Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => self.out_of_date = true,
                Err(e) => return Err(Error::Vulkan { what: "vkQueuePresentKHR", result: e }),
            }
        }
        Ok(Some(frames))
    }

    /// Writes the image the last `frame(.., screenshot: true)` presented to a PNG.
    pub fn save_screenshot(&mut self, ctx: &Context, path: &Path) -> Result<()> {
        if !self.can_read_back {
            return Err(Error::NoDevice("this surface's swapchain images cannot be read back (no TRANSFER_SRC usage)".into()));
        }
        self.wait_idle_frame(ctx)?;
        let (w, h) = (self.extent.width, self.extent.height);
        let bgr = matches!(self.format.format, vk::Format::B8G8R8A8_UNORM | vk::Format::B8G8R8A8_SRGB);
        let bytes = self.readback.as_mut().expect("a readback buffer exists after rebuild").mapped_mut()?;
        let rgb: Vec<u8> = bytes[..(w * h * 4) as usize]
            .chunks_exact(4)
            .flat_map(|p| if bgr { [p[2], p[1], p[0]] } else { [p[0], p[1], p[2]] })
            .collect();
        crate::render::image::write_png_rgb8(path, w, h, rgb)
    }

    /// Destroys everything the presenter made (the device must be idle or about to be).
    pub fn destroy(mut self, ctx: &Context) {
        let d = &ctx.device;
        unsafe {
            let _ = d.device_wait_idle();
        }
        self.destroy_canvas(ctx);
        if let Some(b) = self.readback.take() {
            b.destroy(ctx);
        }
        unsafe {
            for s in self.rendered.drain(..) {
                d.destroy_semaphore(s, None);
            }
            if self.acquired != vk::Semaphore::null() {
                d.destroy_semaphore(self.acquired, None);
            }
            if self.fence != vk::Fence::null() {
                d.destroy_fence(self.fence, None);
            }
            if self.pool != vk::CommandPool::null() {
                d.destroy_command_pool(self.pool, None);
            }
            if self.swapchain != vk::SwapchainKHR::null() {
                self.swapchain_fn.destroy_swapchain(self.swapchain, None);
            }
            self.surface_fn.destroy_surface(self.surface, None);
        }
    }
}

fn destroy_canvas(ctx: &Context, mut c: Canvas) {
    unsafe {
        if c.view != vk::ImageView::null() {
            ctx.device.destroy_image_view(c.view, None);
        }
        ctx.device.destroy_image(c.image, None);
    }
    if let Some(a) = c.allocation.take() {
        if let Err(e) = ctx.allocator().free(a) {
            log::error!("freeing the viewer canvas: {e}");
        }
    }
}
