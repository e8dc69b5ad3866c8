//! The wavefront execution model (issue 3): S. Laine, T. Karras and T. Aila, "Megakernels
//! Considered Harmful: Wavefront Path Tracing on GPUs" (HPG 2013).
//!
//! The megakernel (`glsl/render.comp`) runs one invocation per pixel through every bounce, so
//! the invocations of a SIMD group drift apart (different bounces, materials, traversal lengths)
//! and the kernel's register use is that of its most complex path. The wavefront splits each
//! bounce into passes over a queue of live paths, every pass one kind of work:
//!
//! - **generate** (once per frame): every pixel's camera ray, queued in 2D-tile order;
//! - **extend**: the closest hit of every queued ray;
//! - **shade**: emission with MIS, the light-sampling half of next-event estimation (its shadow
//!   ray appended to the shadow queue), scattering and Russian roulette (the survivor appended
//!   to the next queue with an atomic counter: the compaction of live paths);
//! - **connect**: the any-hit test of every shadow ray, adding its contribution if unoccluded;
//! - **finish** (once per frame): every path's radiance into the accumulation buffer.
//!
//! Path state lives in structure-of-arrays buffers (`binding::WF_*`, path i is pixel i). The
//! queue lengths stay on the GPU: a one-invocation **dispatch** pass turns them into
//! `VkDispatchIndirectCommand`s, and the passes run with `vkCmdDispatchIndirect`. A reassigning
//! strategy (`--assign`) sorts the next queue by the keys shade wrote (glsl/assign.glsl's keys
//! of the ray about to be cast) with the renderer's radix sort before the next extend, only the
//! survivors (the sort reads their count on the GPU: `RadixSort::record_counted`); `tiles`
//! keeps compaction order. The shading steps are glsl/path.glsl's, shared with the megakernel,
//! and each pixel's random stream is consumed in the megakernel's order, so a pixel's sample is
//! the same path in both models (tests/wavefront.rs compares images and exact ray counts).

use ash::vk;

use super::assign::Assign;
use super::renderer::{Kernel, RenderSettings, Renderer, Variant};
use crate::error::{Error, Result, VkContext};
use crate::gpu::pipeline::spirv;
use crate::layout::{binding, limits, wavefront as wf};

/// How a render is executed (`--kernel`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ExecutionModel {
    /// One dispatch per frame; each invocation follows one path through all bounces.
    #[default]
    Mega,
    /// Per bounce, separate passes (extend, shade, connect) over compacted ray queues
    /// (Laine, Karras & Aila 2013).
    Wavefront,
}

impl ExecutionModel {
    pub const ALL: [ExecutionModel; 2] = [ExecutionModel::Mega, ExecutionModel::Wavefront];

    /// The name `--kernel` takes.
    pub fn name(self) -> &'static str {
        match self {
            ExecutionModel::Mega => "mega",
            ExecutionModel::Wavefront => "wavefront",
        }
    }
}

/// The wavefront's kernels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(crate) enum Pass {
    Generate,
    Dispatch,
    Extend,
    Shade,
    Connect,
    Finish,
}

impl Pass {
    const ALL: [Pass; 6] = [Pass::Generate, Pass::Dispatch, Pass::Extend, Pass::Shade, Pass::Connect, Pass::Finish];

    pub(crate) fn name(self) -> &'static str {
        match self {
            Pass::Generate => "wavefront generate",
            Pass::Dispatch => "wavefront dispatch",
            Pass::Extend => "wavefront extend",
            Pass::Shade => "wavefront shade",
            Pass::Connect => "wavefront connect",
            Pass::Finish => "wavefront finish",
        }
    }

    /// The embedded SPIR-V (build.rs compiles every glsl/*.comp) of `variant`'s build.
    pub(crate) fn spirv(self, variant: &Variant) -> &'static [u8] {
        let (full, no_float64, clock) = match self {
            Pass::Generate => (spirv::WAVEFRONT_GENERATE, spirv::WAVEFRONT_GENERATE_NO_FLOAT64, spirv::WAVEFRONT_GENERATE_CLOCK),
            Pass::Dispatch => (spirv::WAVEFRONT_DISPATCH, spirv::WAVEFRONT_DISPATCH_NO_FLOAT64, spirv::WAVEFRONT_DISPATCH_CLOCK),
            Pass::Extend => (spirv::WAVEFRONT_EXTEND, spirv::WAVEFRONT_EXTEND_NO_FLOAT64, spirv::WAVEFRONT_EXTEND_CLOCK),
            Pass::Shade => (spirv::WAVEFRONT_SHADE, spirv::WAVEFRONT_SHADE_NO_FLOAT64, spirv::WAVEFRONT_SHADE_CLOCK),
            Pass::Connect => (spirv::WAVEFRONT_CONNECT, spirv::WAVEFRONT_CONNECT_NO_FLOAT64, spirv::WAVEFRONT_CONNECT_CLOCK),
            Pass::Finish => (spirv::WAVEFRONT_FINISH, spirv::WAVEFRONT_FINISH_NO_FLOAT64, spirv::WAVEFRONT_FINISH_CLOCK),
        };
        variant.module(full, no_float64, clock)
    }

    /// The workgroup size: generate takes 2D tiles as the megakernel does; the dispatch pass is
    /// one invocation; the queue passes are one-dimensional.
    pub(crate) fn local_size(self, tile: (u32, u32)) -> (u32, u32, u32) {
        match self {
            Pass::Generate => (tile.0, tile.1, 1),
            Pass::Dispatch => (1, 1, 1),
            _ => (limits::GROUP_1D, 1, 1),
        }
    }
}

/// The pipelines of one wavefront render.
#[derive(Clone, Copy)]
pub(crate) struct Pipelines {
    generate: vk::Pipeline,
    dispatch: vk::Pipeline,
    extend: vk::Pipeline,
    shade: vk::Pipeline,
    connect: vk::Pipeline,
    finish: vk::Pipeline,
}

/// The structure-of-arrays buffers sized per path: (binding, name, bytes per path).
const PATH_BUFFERS: [(u32, &str, u64); 11] = [
    (binding::WF_RAYS, "wavefront rays", 32),
    (binding::WF_THROUGHPUT, "wavefront throughput", 12),
    (binding::WF_RADIANCE, "wavefront radiance", 12),
    (binding::WF_RNG, "wavefront rng state", 4),
    (binding::WF_DEPTH, "wavefront depth and flags", 4),
    (binding::WF_MIS_PDF, "wavefront MIS pdf", 4),
    (binding::WF_HITS, "wavefront hits", std::mem::size_of::<crate::layout::WavefrontHit>() as u64),
    (binding::WF_QUEUES, "wavefront ray queues", 8),
    (binding::WF_SHADOW_RAYS, "wavefront shadow rays", 32),
    (binding::WF_SHADOW_CONTRIBUTION, "wavefront shadow contributions", 12),
    (binding::WF_SHADOW_QUEUE, "wavefront shadow queue", 4),
];

/// What the renderer keeps between wavefront renders: the paths its buffers are sized for and
/// a timestamp pool for the assignment sorts, which run between a frame's bounces (two queries
/// per sort).
#[derive(Default)]
pub(crate) struct WavefrontState {
    paths: u32,
    sort_queries: vk::QueryPool,
    sort_query_count: u32,
    /// Sorts per frame of the current render (for reading the sort timestamps back).
    sorts_per_frame: u32,
}

impl WavefrontState {
    pub(crate) fn destroy(self, ctx: &crate::gpu::Context) {
        if self.sort_queries != vk::QueryPool::null() {
            unsafe { ctx.device.destroy_query_pool(self.sort_queries, None) };
        }
    }
}

/// One barrier between wavefront passes: compute and transfer writes become visible to later
/// compute shaders, indirect-argument reads and transfers.
fn pass_barrier(ctx: &crate::gpu::Context, cmd: vk::CommandBuffer) {
    let barrier = [vk::MemoryBarrier::default()
        .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
        .dst_access_mask(
            vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::INDIRECT_COMMAND_READ | vk::AccessFlags::TRANSFER_READ | vk::AccessFlags::TRANSFER_WRITE,
        )];
    unsafe {
        ctx.device.cmd_pipeline_barrier(
            cmd,
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::DRAW_INDIRECT | vk::PipelineStageFlags::TRANSFER,
            vk::DependencyFlags::empty(),
            &barrier,
            &[],
            &[],
        );
    }
}

/// Workgroups (x, y) of a one-dimensional wavefront dispatch over `n` items (`wf_index()`).
fn groups_1d(n: u32) -> (u32, u32) {
    let groups = n.div_ceil(limits::GROUP_1D);
    (groups.min(wf::ROW_GROUPS), groups.div_ceil(wf::ROW_GROUPS))
}

impl<'c> Renderer<'c> {
    /// Runs later renders with the megakernel (the default) or the wavefront
    /// ([`ExecutionModel`]). Every assignment strategy runs in both; the images agree
    /// statistically and, for one seed, to rounding (tests/wavefront.rs). The embedding API's
    /// `Renderer::record` records the megakernel whatever this says.
    pub fn set_execution(&mut self, model: ExecutionModel) {
        self.execution = model;
    }

    /// The execution model of later renders.
    pub fn execution(&self) -> ExecutionModel {
        self.execution
    }

    /// Refuses, with [`Error::TooBig`], a wavefront render whose structure-of-arrays buffers
    /// exceed `maxStorageBufferRange` or, with the scene and accumulation, the device's memory
    /// (checked before anything is allocated).
    pub(crate) fn check_wavefront_size(&self, settings: &RenderSettings) -> Result<()> {
        let ctx = self.context();
        let paths = settings.width as u64 * settings.height as u64;
        let limit = ctx.info.max_storage_range as u64;
        let mut total = 0u64;
        for (_, name, per_path) in PATH_BUFFERS {
            let bytes = per_path * paths;
            if bytes > limit {
                return Err(Error::TooBig(format!(
                    "the wavefront's {} for {}x{} need {} MiB, the device's maxStorageBufferRange is {} MiB; use --kernel mega or a smaller image",
                    name.trim_start_matches("wavefront "), settings.width, settings.height, bytes >> 20, limit >> 20
                )));
            }
            total += bytes;
        }
        let needed = total + self.data().device_bytes() + 16 * paths;
        if needed > ctx.info.device_local_bytes {
            return Err(Error::TooBig(format!(
                "the wavefront needs {} MiB for {}x{} (path state, queues and the scene), the device has {} MiB; use --kernel mega or a smaller image",
                needed >> 20, settings.width, settings.height, ctx.info.device_local_bytes >> 20
            )));
        }
        Ok(())
    }

    /// Sizes the structure-of-arrays buffers for `settings`' image, makes the sorter of a
    /// reassigning strategy and the sort timestamps (for batches of `batch` frames), and returns
    /// the pipelines.
    pub(crate) fn prepare_wavefront(&mut self, settings: &RenderSettings, batch: u32) -> Result<Pipelines> {
        self.check_wavefront_size(settings)?;
        let ctx = self.context();
        let paths = settings.width * settings.height;
        if self.wavefront.paths != paths {
            self.wavefront.paths = 0;
            for (b, name, per_path) in PATH_BUFFERS {
                self.replace_buffer(b, name, per_path * paths as u64, None)?;
            }
            self.wavefront.paths = paths;
        }
        let reassign = self.assignment() != Assign::Tiles;
        if reassign {
            self.ensure_sorter(paths)?;
        }
        // Two timestamps around each sort: one sort per bounce but the last.
        let sorts = if reassign { settings.bounces } else { 0 };
        self.wavefront.sorts_per_frame = sorts;
        let queries = 2 * sorts * batch;
        if ctx.info.timestamp_valid_bits > 0 && queries > self.wavefront.sort_query_count {
            let old = std::mem::replace(&mut self.wavefront.sort_queries, vk::QueryPool::null());
            if old != vk::QueryPool::null() {
                unsafe { ctx.device.destroy_query_pool(old, None) };
            }
            self.wavefront.sort_query_count = 0;
            let info = vk::QueryPoolCreateInfo::default().query_type(vk::QueryType::TIMESTAMP).query_count(queries);
            self.wavefront.sort_queries = unsafe { ctx.device.create_query_pool(&info, None) }.vk("vkCreateQueryPool")?;
            ctx.name(self.wavefront.sort_queries, "strahl wavefront sort timestamps");
            self.wavefront.sort_query_count = queries;
        }
        let variant = Variant::of(settings);
        let mut made = [vk::Pipeline::null(); 6];
        for (i, pass) in Pass::ALL.into_iter().enumerate() {
            made[i] = self.kernel_pipeline(Kernel::Wavefront(pass), variant)?;
        }
        Ok(Pipelines { generate: made[0], dispatch: made[1], extend: made[2], shade: made[3], connect: made[4], finish: made[5] })
    }

    /// Records frame `frame` (number `k` of its batch) of a wavefront render into `cmd`: generate,
    /// then per bounce dispatch → extend → shade → dispatch → connect (→ the assignment sort),
    /// then finish, with a barrier after every pass. With `timestamps` = (pool, q) it writes
    /// timestamps q and q + 1 at the frame's end (the sorts inside are timed on their own pool).
    pub(crate) fn record_wavefront_frame(
        &self, cmd: vk::CommandBuffer, p: &Pipelines, frame: u32, k: u32, settings: &RenderSettings, timestamps: Option<(vk::QueryPool, u32)>,
    ) {
        let ctx = self.context();
        let d = &ctx.device;
        let (width, height, tile) = (settings.width, settings.height, settings.tile);
        let paths = width * height;
        let counts = self.buffer(binding::WF_COUNTS).raw;
        let reassign = self.assignment() != Assign::Tiles;
        let sorter = self.sorter().filter(|_| reassign);
        let sort_pool = self.wavefront.sort_queries;
        let per_frame = self.wavefront.sorts_per_frame;
        if sort_pool != vk::QueryPool::null() && per_frame > 0 {
            unsafe { d.cmd_reset_query_pool(cmd, sort_pool, 2 * per_frame * k, 2 * per_frame) };
        }
        let pass = |label: &str, pipeline: vk::Pipeline, push: [u32; 3], groups: Option<(u32, u32)>, indirect_at: u32| {
            ctx.begin_label(cmd, label);
            self.bind(cmd, pipeline);
            self.push(cmd, &push);
            unsafe {
                match groups {
                    Some((x, y)) => d.cmd_dispatch(cmd, x, y, 1),
                    None => d.cmd_dispatch_indirect(cmd, counts, 4 * indirect_at as u64),
                }
            }
            pass_barrier(ctx, cmd);
            ctx.end_label(cmd);
        };

        ctx.begin_label(cmd, &format!("frame {frame}"));
        pass("generate", p.generate, [frame, 0, 0], Some((width.div_ceil(tile.0), height.div_ceil(tile.1))), 0);
        for depth in 0..=settings.bounces {
            // Shade at the last bounce only gathers emission: no shadow rays, no survivors.
            let last = depth == settings.bounces;
            let half = depth % 2;
            ctx.begin_label(cmd, &format!("bounce {depth}"));
            pass("queue count", p.dispatch, [frame, half, 0], Some((1, 1)), 0);
            pass("extend", p.extend, [frame, half, 0], None, wf::EXTEND_ARGS);
            pass("shade", p.shade, [frame, half, 0], None, wf::EXTEND_ARGS);
            if !last {
                pass("shadow queue count", p.dispatch, [frame, half, 1], Some((1, 1)), 0);
                pass("connect", p.connect, [frame, half, 0], None, wf::CONNECT_ARGS);
                if let Some(sorter) = sorter {
                    let q = 2 * (per_frame * k + depth);
                    if sort_pool != vk::QueryPool::null() {
                        unsafe { d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, sort_pool, q) };
                    }
                    ctx.begin_label(cmd, &format!("assignment sort ({})", self.assignment().name()));
                    // Only the survivors: shade appended their keys at slots 0..count[NEXT], and
                    // the sort reads that count on the GPU (dead paths cost nothing).
                    sorter.record_counted(cmd, paths, counts, 4 * wf::NEXT as u64, self.assignment().key_bits(), self.sort_scope());
                    pass_barrier(ctx, cmd);
                    // The sorted path indices become the next bounce's queue.
                    let region = [vk::BufferCopy { src_offset: 0, dst_offset: 4 * ((1 - half) * paths) as u64, size: 4 * paths as u64 }];
                    unsafe { d.cmd_copy_buffer(cmd, sorter.values().raw, self.buffer(binding::WF_QUEUES).raw, &region) };
                    pass_barrier(ctx, cmd);
                    ctx.end_label(cmd);
                    if sort_pool != vk::QueryPool::null() {
                        unsafe { d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, sort_pool, q + 1) };
                    }
                }
            }
            ctx.end_label(cmd);
        }
        pass("finish", p.finish, [frame, 0, 0], Some(groups_1d(paths)), 0);
        ctx.end_label(cmd);
        if let Some((pool, q)) = timestamps {
            unsafe {
                d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, pool, q);
                d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, pool, q + 1);
            }
        }
    }

    /// GPU seconds the assignment sorts of the last batch of `frames` wavefront frames took
    /// (0 without sorts or timestamps), so `render` can book them as sort time.
    pub(crate) fn wavefront_sort_seconds(&self, frames: u32) -> f64 {
        let ctx = self.context();
        let n = (2 * self.wavefront.sorts_per_frame * frames) as usize;
        if n == 0 || self.wavefront.sort_queries == vk::QueryPool::null() {
            return 0.0;
        }
        let mut ticks = vec![0u64; n];
        let ok = unsafe {
            ctx.device.get_query_pool_results(self.wavefront.sort_queries, 0, &mut ticks, vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT)
        };
        if ok.is_err() {
            return 0.0;
        }
        ticks.chunks_exact(2).map(|t| ctx.info.timestamp_seconds(t[0], t[1])).sum()
    }
}
