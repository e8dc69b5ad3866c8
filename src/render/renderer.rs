//! The GPU renderer: scene buffers, one descriptor set, pipelines per specialization, frame loop.

use std::collections::HashMap;

use ash::vk;
use gpu_allocator::MemoryLocation;

use super::image::Image;
use super::scene_data::{Accel, SceneData};
use crate::bih::NodeLayout;
use crate::error::{Error, Result, VkContext};
use crate::gpu::pipeline::{self, check_subgroup_size, compute_pipeline_sized, descriptor_type, spirv, subgroup_request, Layouts, SubgroupRequest, BINDING_COUNT};
use crate::gpu::context::time_at_sustained_clock;
use crate::gpu::{Buffer, Context};
use crate::layout::*;
use crate::gpu::pipeline_cache::PipelineCache;
use crate::scene::effects::{EffectMode, Effects};
use crate::scene::Camera;
use super::assign::Assign;
use super::divergence::Divergence;
use super::sort::{RadixSort, SortScope};
use super::wavefront::{ExecutionModel, WavefrontState};

/// Where the BIH nodes live on the GPU.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum NodeMemory {
    /// A storage buffer (any size).
    #[default]
    Storage,
    /// A uniform buffer, the counterpart of the seed's constant memory; only when all nodes fit
    /// `LIMIT_UNIFORM_NODES` (64 KiB).
    Uniform,
}

/// How the batch trace kernel hands rays to invocations (`Renderer::set_trace_schedule`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TraceSchedule {
    /// One ray per invocation (glsl/trace.comp): a subgroup runs until its longest ray is done.
    Grid,
    /// Persistent lanes (glsl/trace_persistent.comp, Aila & Laine 2009, section 4): a lane whose
    /// ray is done takes the next from a queue, once at least `refill` lanes of its subgroup are
    /// idle (1: at once; the subgroup size: only when all are, which replaces no ray mid-flight).
    /// The same hits and work per ray. Runs the full BIH over storage-buffer binary nodes
    /// without divergence counters; any other trace falls back to `Grid`.
    Persistent { refill: u32 },
    /// Per batch, `Persistent` where its rays are long and their subgroups unbalanced, `Grid`
    /// elsewhere: a sample of the batch's subgroups (whole runs of consecutive rays, as the grid
    /// dispatches them), traced on the CPU (`reference::trace_scene_with`, which counts what the
    /// kernels count), runs the persistent lanes where its mean work per ray reaches
    /// [`AUTO_PERSISTENT_WORK`] and its lane balance stays below [`AUTO_PERSISTENT_BALANCE`].
    /// The default, with refill 8.
    Auto { refill: u32 },
}

impl Default for TraceSchedule {
    fn default() -> Self {
        TraceSchedule::Auto { refill: DEFAULT_TRACE_REFILL }
    }
}

/// The default refill (`TraceSchedule::Auto`'s, and `--trace-refill`'s): 8 was the fastest of 1,
/// 8, 16 and 32 on the NVIDIA H200's 1M room (docs/results/h200-persistent).
pub const DEFAULT_TRACE_REFILL: u32 = 8;

impl TraceSchedule {
    /// The name the bench reports: `grid`, `persistent/N` or `auto/N`.
    pub fn name(self) -> String {
        match self {
            TraceSchedule::Grid => "grid".into(),
            TraceSchedule::Persistent { refill } => format!("persistent/{refill}"),
            TraceSchedule::Auto { refill } => format!("auto/{refill}"),
        }
    }

    /// The shader a schedule that ran (not `Auto`, which picks one of the others) traces with.
    pub fn kernel_name(self) -> &'static str {
        match self {
            TraceSchedule::Persistent { .. } => "trace_persistent.comp",
            _ => "trace.comp",
        }
    }
}

/// [`TraceSchedule::Auto`]'s bounds, placed on the NVIDIA H200's crossover measurements of
/// 2026-12-25 (docs/results/h200-crossover: the base room with 0-300k extra triangles, camera,
/// diffuse and AO batches, both schedules; and five seed scenes' batches). How much faster the
/// persistent lanes run than the grid is, per kind of batch, close to a constant over the lane
/// balance (the grid's share of useful lanes, [`lane_balance`]): 0.50 for camera rays, 0.41
/// for AO, 0.34 for diffuse bounces, whatever the room's size, but lower for rays that do
/// little work (0.27-0.35 on the seed scenes' diffuse and AO batches, 6.7-18.3 work per ray).
/// So the persistent lanes run where the sampled work per ray is at least
/// `AUTO_PERSISTENT_WORK` (the rooms' AO batches below it lost) and the lane balance below
/// `AUTO_PERSISTENT_BALANCE` (camera batches above it lost). On the exact work and balance of
/// the 51 batches measured with both schedules (these, and the NVIDIA H100's seed scenes and
/// 1M room: docs/results/h100-persistent-seed, h100-stack-entries) that picks the faster
/// schedule on 50, and on the other (the room with 1k extra triangles, diffuse) one 0.7%
/// slower. The earlier single bound, 64 work per ray, picked the slower one on 7 of them, by
/// up to 29% (camera rays, long but balanced). On a fresh run on the NVIDIA H100
/// (docs/results/h100-crossover) auto ran the faster schedule on 20 of the 21 room batches,
/// within 0.7% of it on all. The 1M room's camera batch lies near the balance bound (exact
/// 0.488; the sample's 0.453), where the two schedules differ by about 5%.
pub const AUTO_PERSISTENT_WORK: f64 = 40.0;
/// See [`AUTO_PERSISTENT_WORK`].
pub const AUTO_PERSISTENT_BALANCE: f64 = 0.5;

/// How many subgroups of a batch (evenly spaced) [`TraceSchedule::Auto`] traces on the CPU, once
/// per batch trace: for the 1M room's camera batch (32 × 32 rays of about 200 work each) 5.5 ms
/// on one core of the 2-core development machine; the exact balance of its 2M rays is 0.488, and
/// samples of 32, 64, 128 and 256 subgroups gave 0.453, 0.493, 0.499 and 0.490 (`cargo test
/// --release --test persistent -- --ignored` checks the default sample against the exact
/// figures).
const AUTO_SAMPLE_SUBGROUPS: usize = 32;

/// Over each run of `width` consecutive rays (a subgroup of the grid's dispatch, the last one
/// possibly short), the mean work per ray, summed, over the largest, summed: the share of the
/// grid's lane time spent on work, were a subgroup as slow as its longest ray. `None` without
/// work.
pub fn lane_balance(work: &[u32], width: usize) -> Option<f64> {
    let (mut mean, mut max) = (0.0, 0.0);
    for lanes in work.chunks(width.max(1)) {
        mean += lanes.iter().map(|&w| w as f64).sum::<f64>() / lanes.len() as f64;
        max += lanes.iter().copied().max().unwrap_or(0) as f64;
    }
    (max > 0.0).then(|| mean / max)
}

/// What [`TraceSchedule::Auto`]'s CPU sample of a batch measured, on which it chose
/// ([`Renderer::last_auto_sample`]).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct AutoSample {
    /// How many rays it traced (whole subgroups).
    pub rays: usize,
    /// Their mean exact work (node visits plus triangle tests), against [`AUTO_PERSISTENT_WORK`].
    pub work_per_ray: f64,
    /// Their [`lane_balance`] in the device's subgroups, against [`AUTO_PERSISTENT_BALANCE`].
    pub lane_balance: f64,
}

impl AutoSample {
    /// `Auto`'s sample of a batch: up to `AUTO_SAMPLE_SUBGROUPS` evenly spaced subgroups (runs of
    /// `subgroup_size` rays, aligned as the grid dispatches them), traced on the CPU
    /// (`reference::trace_scene_with`, which counts the kernels' work exactly); work 0 and
    /// balance 1 for no rays.
    pub fn of(data: &SceneData, rays: &[GpuRay], accel: Accel, any_hit: bool, robustness: &crate::robust::Robustness, subgroup_size: u32) -> AutoSample {
        let width = subgroup_size.max(1) as usize;
        let subgroups = rays.len().div_ceil(width);
        let work: Vec<u32> = (0..subgroups)
            .step_by(subgroups.div_ceil(AUTO_SAMPLE_SUBGROUPS).max(1))
            .flat_map(|g| &rays[g * width..((g + 1) * width).min(rays.len())])
            .map(|r| crate::reference::trace_scene_with(data, &crate::geometry::Ray::from(r), accel, any_hit, robustness).1)
            .collect();
        let mean = if work.is_empty() { 0.0 } else { work.iter().map(|&w| w as f64).sum::<f64>() / work.len() as f64 };
        AutoSample { rays: work.len(), work_per_ray: mean, lane_balance: lane_balance(&work, width).unwrap_or(1.0) }
    }
}

/// What one render does.
#[derive(Clone, Debug)]
pub struct RenderSettings {
    pub width: u32,
    pub height: u32,
    pub frames: u32,
    pub bounces: u32,
    pub seed: u32,
    pub accel: Accel,
    pub nodes: NodeMemory,
    pub camera: Camera,
    /// Workgroup tile, in pixels.
    pub tile: (u32, u32),
}

/// Timing of a finished render.
#[derive(Clone, Debug, Default)]
pub struct RenderStats {
    /// Wall time of the frame loop (submission to completion), seconds.
    pub seconds: f64,
    /// GPU time of all frames from timestamp queries, seconds (None if the queue has no timestamps).
    pub gpu_seconds: Option<f64>,
    /// Samples that came out NaN or infinite (dropped from the average).
    pub non_finite_samples: u64,
    /// Every ray the render cast, by kind.
    pub rays: RayTotals,
    /// GPU seconds per pass, summed over frames: the render kernel (in the wavefront, all its
    /// passes), and the assignment sort (zero for `Assign::Tiles`). None without timestamps.
    pub render_gpu_seconds: Option<f64>,
    pub sort_gpu_seconds: Option<f64>,
    /// SIMD utilisation, node visits and triangle tests per bounce; only when
    /// `Renderer::set_divergence_counters(true)` compiled the counters in.
    pub divergence: Option<Divergence>,
}

/// Rays cast by a render, by kind (summed over frames from the GPU's `RayCounters`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RayTotals {
    pub camera: u64,
    pub bounce: u64,
    pub shadow: u64,
}

impl RayTotals {
    pub fn total(&self) -> u64 {
        self.camera + self.bounce + self.shadow
    }
}

#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) enum Kernel {
    Render,
    Trace,
    /// glsl/trace_persistent.comp (`TraceSchedule::Persistent`).
    TracePersistent,
    LayoutProbe,
    /// A pass of the wavefront execution model (src/render/wavefront.rs).
    Wavefront(super::wavefront::Pass),
}

impl Kernel {
    /// Kernels that run the path tracer (glsl/path.glsl): they take the renderer's effects,
    /// roulette and assignment.
    fn shades(self) -> bool {
        matches!(self, Kernel::Render | Kernel::Wavefront(_))
    }
}

/// Everything that selects a specialised pipeline; each field becomes specialization constants
/// (`Variant::specialization`), so code for what a variant leaves out is compiled away.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Variant {
    pub accel: Accel,
    pub nodes: NodeMemory,
    pub tile: (u32, u32),
    /// The effects compiled into the render kernel (other kernels ignore them). The renderer
    /// fills this in from its effect set when it builds a render pipeline.
    pub effects: Effects,
    /// Robustness knobs (src/robust): the renderer sets them from `Renderer::set_robustness`.
    pub robustness: crate::robust::Robustness,
    /// Ray assignment of the render kernel (the renderer sets it from `Renderer::set_assignment`).
    pub assign: Assign,
    /// Divergence counters compiled in (the renderer sets it from `set_divergence_counters`).
    pub divergence: bool,
    /// Russian roulette after this many bounce rays (None: off), render kernel only (the
    /// renderer sets it from `set_russian_roulette`; `glsl/path.glsl`).
    pub roulette: Option<u32>,
    /// Build from the f64-free SPIR-V module (`*_NO_FLOAT64`, build.rs); the renderer sets it
    /// where the device lacks shaderFloat64 or `force_float64_free` asked for it.
    pub float64_free: bool,
    /// The loop-limiter probe compiled in (glsl/common.glsl); the renderer sets it where the
    /// device has `DeviceInfo::loop_iteration_limit`.
    pub loop_probe: bool,
    /// Build from the module whose divergence counters also read the subgroup clock
    /// (`*_CLOCK`, build.rs); the renderer sets it with the counters where the device has
    /// `shaderSubgroupClock` (and f64: the clock modules are the f64 ones).
    pub shader_clock: bool,
}

impl Variant {
    /// The SPIR-V module of a kernel for this variant, of its three builds (build.rs).
    pub(crate) fn module(&self, full: &'static [u8], no_float64: &'static [u8], clock: &'static [u8]) -> &'static [u8] {
        if self.float64_free {
            no_float64
        } else if self.shader_clock {
            clock
        } else {
            full
        }
    }
}

impl Default for Variant {
    fn default() -> Self {
        Variant { accel: Accel::Bih, nodes: NodeMemory::Storage, tile: (8, 8), effects: Effects::all(), robustness: Default::default(), assign: Assign::Tiles, divergence: false, roulette: None, float64_free: false, loop_probe: false, shader_clock: false }
    }
}

impl Variant {
    /// The variant a render with `settings` uses.
    pub fn of(settings: &RenderSettings) -> Variant {
        Variant { accel: settings.accel, nodes: settings.nodes, tile: settings.tile, ..Variant::default() }
    }

    /// `(constant id, value)` pairs for a scene whose BIH has `max_depth`, whose corners are
    /// packed or not and whose nodes have the layout `nodes` (`SceneData::packed_corners`,
    /// `SceneData::node_layout`).
    pub fn specialization(&self, max_depth: u32, packed_corners: bool, nodes: NodeLayout) -> Vec<(u32, u32)> {
        vec![
            (spec::MAX_DEPTH, max_depth),
            (spec::PACKED_CORNERS, packed_corners as u32),
            (spec::PACKED_NODES, (nodes == NodeLayout::Packed) as u32),
            (spec::WIDE_NODES, (nodes == NodeLayout::Wide) as u32),
            (spec::OBJECT_BIH, self.accel.object_bih() as u32),
            (spec::FACE_BIH, self.accel.face_bih() as u32),
            (spec::NODES_IN_UNIFORM, (self.nodes == NodeMemory::Uniform) as u32),
            (spec::TILE_X, self.tile.0),
            (spec::TILE_Y, self.tile.1),
            (spec::ASSIGN, self.assign.spec_value()),
            (spec::DIVERGENCE, self.divergence as u32),
            (spec::RR_START, self.roulette.unwrap_or(limits::NONE)),
            (spec::LOOP_PROBE, self.loop_probe as u32),
        ]
        .into_iter()
        .chain(self.effects.specialization())
        .chain(self.robustness.specialization())
        .collect()
    }
}

/// Timestamp queries: the batch start, then two per frame (after rendering, after sorting).
const MAX_BATCH: u32 = 64;
const TIMESTAMPS: u32 = 1 + 2 * MAX_BATCH;

#[derive(Clone, Copy, PartialEq, Eq, Hash)]
struct PipelineKey {
    kernel: Kernel,
    variant: Variant,
}

/// The scene's buffers, in binding order.
struct SceneBuffers {
    buffers: Vec<Buffer>,
}

/// A renderer for one scene on one context. Drop it before the context.
pub struct Renderer<'c> {
    ctx: &'c Context,
    data: SceneData,
    layouts: Option<Layouts>,
    pool: vk::DescriptorPool,
    set: vk::DescriptorSet,
    scene: SceneBuffers,
    /// By kernel, variant and the required subgroup size it was created with (`None`: none).
    pipelines: HashMap<(PipelineKey, Option<SubgroupRequest>), vk::Pipeline>,
    timestamps: vk::QueryPool,
    /// What the scene contains (`Effects::of(&data)`), and what render pipelines compile in:
    /// the same unless `set_effect_mode` / `set_effects` asked otherwise.
    scene_effects: Effects,
    effects: Effects,
    /// Every pipeline goes through it; `use_disk_cache` makes it persistent.
    cache: Option<PipelineCache>,
    /// Wall time spent creating pipelines (compiling, or fetching from the cache).
    pipeline_seconds: f64,
    /// The embedding API's state (`src/embed.rs`): resolve pipeline, target sets, live frames.
    pub(crate) live: Option<crate::embed::Live>,
    /// The robustness knobs every later pipeline compiles in (`set_robustness`).
    robustness: crate::robust::Robustness,
    /// Ray assignment of later renders, the sort's scope, and the sorter (made on first use).
    assign: Assign,
    sort_scope: SortScope,
    sorter: Option<RadixSort<'c>>,
    sorter_capacity: u32,
    /// Divergence counters in later render and trace pipelines, and the last trace's counts.
    divergence: bool,
    trace_divergence: Option<Divergence>,
    /// Russian roulette of later renders (`set_russian_roulette`).
    roulette: Option<u32>,
    /// How later batch traces schedule their rays (`set_trace_schedule`), and what the last
    /// one ran (`Grid` or `Persistent`).
    trace_schedule: TraceSchedule,
    last_trace_schedule: TraceSchedule,
    last_auto_sample: Option<AutoSample>,
    /// Pipelines come from the f64-free modules: the device lacks shaderFloat64, or
    /// `force_float64_free` asked for them.
    float64_free: bool,
    /// The subgroup size later render, trace and sort pipelines require (`set_subgroup_size`,
    /// checked), `None` where the device has no subgroup size control; and the one the sorter
    /// was made with.
    subgroup_size: Option<u32>,
    sorter_subgroup_size: Option<u32>,
    /// The execution model of later renders (`set_execution`) and the wavefront's buffers and
    /// sort timestamps (src/render/wavefront.rs).
    pub(crate) execution: ExecutionModel,
    pub(crate) wavefront: WavefrontState,
}

fn usage_for(b: u32) -> vk::BufferUsageFlags {
    if descriptor_type(b) == vk::DescriptorType::UNIFORM_BUFFER {
        vk::BufferUsageFlags::UNIFORM_BUFFER
    } else if b == binding::WF_COUNTS {
        // The wavefront's queue counts also hold its vkCmdDispatchIndirect arguments, and the
        // assignment sort copies its survivor count from them.
        vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::INDIRECT_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC
    } else {
        vk::BufferUsageFlags::STORAGE_BUFFER
    }
}

impl<'c> Renderer<'c> {
    /// Uploads `data` and creates the descriptor set. Checks the device's storage range first,
    /// so a scene too big for the GPU gets a clear error instead of a device loss.
    pub fn new(ctx: &'c Context, data: SceneData) -> Result<Renderer<'c>> {
        let limit = ctx.info.max_storage_range as u64;
        let arrays: [(&str, u64); 9] = [
            ("BIH nodes", data.node_buffer_bytes()),
            ("triangle positions", data.corner_buffer_bytes()),
            ("triangles", std::mem::size_of_val(&data.triangles[..]) as u64),
            ("vertices", std::mem::size_of_val(&data.vertices[..]) as u64),
            ("meshes", std::mem::size_of_val(&data.meshes[..]) as u64),
            ("instances", std::mem::size_of_val(&data.instances[..]) as u64),
            ("materials", std::mem::size_of_val(&data.materials[..]) as u64),
            ("texels", std::mem::size_of_val(&data.texels[..]) as u64),
            ("lights", std::mem::size_of_val(&data.lights[..]) as u64),
        ];
        for (what, bytes) in arrays {
            if bytes > limit {
                return Err(Error::TooBig(format!("{what} need {} MiB, the device's maxStorageBufferRange is {} MiB", bytes >> 20, limit >> 20)));
            }
        }
        if data.device_bytes() > ctx.info.device_local_bytes {
            return Err(Error::TooBig(format!("the scene needs {} MiB, the device has {} MiB", data.device_bytes() >> 20, ctx.info.device_local_bytes >> 20)));
        }

        let scene_effects = Effects::of(&data);
        let mut r = Renderer {
            ctx,
            data,
            scene_effects,
            effects: scene_effects,
            cache: None,
            pipeline_seconds: 0.0,
            layouts: None,
            pool: vk::DescriptorPool::null(),
            set: vk::DescriptorSet::null(),
            scene: SceneBuffers { buffers: Vec::new() },
            pipelines: HashMap::new(),
            timestamps: vk::QueryPool::null(),
            live: None,
            robustness: crate::robust::Robustness { f64_fallback: ctx.info.shader_float64, ..Default::default() },
            assign: Assign::Tiles,
            sort_scope: SortScope::Global,
            sorter: None,
            sorter_capacity: 0,
            divergence: false,
            trace_divergence: None,
            roulette: None,
            trace_schedule: TraceSchedule::default(),
            last_trace_schedule: TraceSchedule::Grid,
            last_auto_sample: None,
            float64_free: !ctx.info.shader_float64,
            // The device's default size, required where the device has subgroup size control
            // (a default outside the device's own range would be a driver bug: then none).
            subgroup_size: check_subgroup_size(ctx, None).unwrap_or_else(|e| {
                log::warn!("{e}; pipelines are created without a required subgroup size");
                None
            }),
            sorter_subgroup_size: None,
            execution: ExecutionModel::Mega,
            wavefront: WavefrontState::default(),
        };
        // From here `r`'s Drop cleans up whatever exists if a step fails.
        r.layouts = Some(Layouts::new(ctx)?);
        r.cache = Some(PipelineCache::in_memory(ctx)?);
        let sizes = [
            vk::DescriptorPoolSize { ty: vk::DescriptorType::UNIFORM_BUFFER, descriptor_count: 2 },
            vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_BUFFER, descriptor_count: BINDING_COUNT },
        ];
        r.pool = unsafe { ctx.device.create_descriptor_pool(&vk::DescriptorPoolCreateInfo::default().max_sets(1).pool_sizes(&sizes), None) }
            .vk("vkCreateDescriptorPool")?;
        ctx.name(r.pool, "strahl descriptor pool");
        let set_layouts = [r.layouts.as_ref().unwrap().set];
        r.set = unsafe { ctx.device.allocate_descriptor_sets(&vk::DescriptorSetAllocateInfo::default().descriptor_pool(r.pool).set_layouts(&set_layouts)) }
            .vk("vkAllocateDescriptorSets")?[0];
        ctx.name(r.set, "strahl scene set");

        let d = &r.data;
        let contents: Vec<(u32, &str, Vec<u8>)> = vec![
            (binding::PARAMS, "frame params", bytemuck::bytes_of(&FrameParams::default()).to_vec()),
            (binding::NODES, "BIH nodes", d.node_bytes()),
            (binding::NODES_UNIFORM, "BIH nodes (uniform)", d.uniform_node_bytes()),
            (binding::TRIANGLE_POSITIONS, "triangle positions", d.corner_bytes()),
            (binding::TRIANGLES, "triangles", bytemuck::cast_slice(&d.triangles).to_vec()),
            (binding::VERTICES, "vertices", bytemuck::cast_slice(&d.vertices).to_vec()),
            (binding::MESHES, "meshes", bytemuck::cast_slice(&d.meshes).to_vec()),
            (binding::INSTANCES, "instances", bytemuck::cast_slice(&d.instances).to_vec()),
            (binding::MATERIALS, "materials", bytemuck::cast_slice(&d.materials).to_vec()),
            (binding::TEXTURES, "textures", bytemuck::cast_slice(&d.textures).to_vec()),
            (binding::TEXELS, "texels", bytemuck::cast_slice(&d.texels).to_vec()),
            (binding::LIGHTS, "lights", bytemuck::cast_slice(&d.lights).to_vec()),
            (binding::ACCUMULATION, "accumulation", vec![0u8; 16]),
            (binding::RAYS, "rays", vec![0u8; 16]),
            (binding::HITS, "hits", vec![0u8; 16]),
            (binding::PROBE, "layout probe", vec![0u8; 16]),
            (binding::COUNTERS, "ray counters", bytemuck::bytes_of(&RayCounters::default()).to_vec()),
            // Bound to the sorter's buffers while a reassigning strategy renders.
            (binding::ASSIGN_KEYS, "assignment keys (unused)", vec![0u8; 16]),
            (binding::ASSIGN_PERMUTATION, "assignment permutation (unused)", vec![0u8; 16]),
            (binding::DIVERGENCE, "divergence counters", vec![0u8; 4 * crate::layout::divergence::WORDS as usize]),
            // The embedding API binds its target in set 1; set 0's slot holds a placeholder.
            (binding::TARGET, "target slot (set 1; unused in set 0)", vec![0u8; 16]),
            // The wavefront's path state and queues, sized per render (src/render/wavefront.rs).
            (binding::WF_RAYS, "wavefront rays (unused)", vec![0u8; 16]),
            (binding::WF_THROUGHPUT, "wavefront throughput (unused)", vec![0u8; 16]),
            (binding::WF_RADIANCE, "wavefront radiance (unused)", vec![0u8; 16]),
            (binding::WF_RNG, "wavefront rng state (unused)", vec![0u8; 16]),
            (binding::WF_DEPTH, "wavefront depth and flags (unused)", vec![0u8; 16]),
            (binding::WF_MIS_PDF, "wavefront MIS pdf (unused)", vec![0u8; 16]),
            (binding::WF_HITS, "wavefront hits (unused)", vec![0u8; 20]),
            (binding::WF_QUEUES, "wavefront ray queues (unused)", vec![0u8; 16]),
            (binding::WF_SHADOW_RAYS, "wavefront shadow rays (unused)", vec![0u8; 32]),
            (binding::WF_SHADOW_CONTRIBUTION, "wavefront shadow contributions (unused)", vec![0u8; 16]),
            (binding::WF_SHADOW_QUEUE, "wavefront shadow queue (unused)", vec![0u8; 16]),
            (binding::WF_COUNTS, "wavefront queue counts", vec![0u8; 4 * crate::layout::wavefront::WORDS as usize]),
        ];
        for (b, name, bytes) in contents {
            debug_assert_eq!(b as usize, r.scene.buffers.len());
            let buffer = Buffer::with_data(ctx, name, &bytes, usage_for(b) | vk::BufferUsageFlags::TRANSFER_SRC)?;
            r.scene.buffers.push(buffer);
        }
        r.write_descriptors();

        // Two per frame of a batch (after the render pass, after the sort) plus the batch start.
        let query = vk::QueryPoolCreateInfo::default().query_type(vk::QueryType::TIMESTAMP).query_count(TIMESTAMPS);
        if ctx.info.timestamp_valid_bits > 0 {
            r.timestamps = unsafe { ctx.device.create_query_pool(&query, None) }.vk("vkCreateQueryPool")?;
            ctx.name(r.timestamps, "strahl timestamps");
        }
        Ok(r)
    }

    pub fn data(&self) -> &SceneData {
        &self.data
    }

    /// The effects the scene contains.
    pub fn scene_effects(&self) -> Effects {
        self.scene_effects
    }

    /// The effects render pipelines compile in (the scene's, by default).
    pub fn effects(&self) -> Effects {
        self.effects
    }

    /// `Auto`: compile only the scene's effects (the default); `All`: the über-kernel.
    pub fn set_effect_mode(&mut self, mode: EffectMode) {
        self.effects = self.scene_effects.for_mode(mode);
    }

    /// Compiles exactly `effects` into later renders. Turning off an effect the scene has gives
    /// a wrong image; tests do it on purpose, to show the code is really gone.
    pub fn set_effects(&mut self, effects: Effects) {
        self.effects = effects;
    }

    /// Seconds spent creating pipelines so far (compiling, or fetching from the cache).
    pub fn pipeline_seconds(&self) -> f64 {
        self.pipeline_seconds
    }

    /// Backs the pipeline cache by this device's file in `dir` (see `gpu::pipeline_cache`): it is
    /// loaded now, if usable, and saved when the renderer drops. Call it before rendering.
    /// Returns the bytes of cache data loaded (0 for none or an ignored file).
    pub fn use_disk_cache(&mut self, dir: &std::path::Path) -> Result<usize> {
        let cache = PipelineCache::open(self.ctx, dir)?;
        let loaded = cache.loaded_bytes;
        if let Some(old) = self.cache.replace(cache) {
            old.destroy(self.ctx);
        }
        Ok(loaded)
    }

    // Crate-internal access for the embedding API (src/embed.rs), which records the same
    // pipelines, descriptor set and buffers into a host's command buffer.
    pub(crate) fn context(&self) -> &'c Context {
        self.ctx
    }

    pub(crate) fn layouts(&self) -> &Layouts {
        self.layouts.as_ref().expect("layouts exist after Renderer::new")
    }

    pub(crate) fn scene_set(&self) -> vk::DescriptorSet {
        self.set
    }

    pub(crate) fn buffer(&self, b: u32) -> &Buffer {
        &self.scene.buffers[b as usize]
    }

    pub(crate) fn data_mut(&mut self) -> &mut SceneData {
        &mut self.data
    }

    /// The ray assignment later renders use (`set_assignment`).
    pub fn assignment(&self) -> Assign {
        self.assign
    }

    pub(crate) fn render_pipeline(&mut self, variant: Variant) -> Result<vk::Pipeline> {
        self.pipeline(PipelineKey { kernel: Kernel::Render, variant })
    }

    /// Reorders later renders' invocations by `assign`'s key, sorted globally, only within each
    /// workgroup-sized block, or binned within each block by subgroup ballots (`scope`; see
    /// [`SortScope`]). `Assign::Tiles` turns reassignment off.
    pub fn set_assignment(&mut self, assign: Assign, scope: SortScope) {
        self.assign = assign;
        self.sort_scope = scope;
    }

    /// Requires subgroups of `size` invocations (`None`: the device's default size) in later
    /// render, trace and assignment-sort pipelines, through VK_EXT_subgroup_size_control's
    /// `requiredSubgroupSize` (core in Vulkan 1.3), with `REQUIRE_FULL_SUBGROUPS` where the
    /// device has `computeFullSubgroups` and the workgroup's x size is a multiple of `size`.
    /// Without subgroup size control (a device without the extension, or a host device whose
    /// [`crate::embed::DeviceFeatures::subgroup_size_control`] is false) only `None` is
    /// accepted, and the driver picks the size. The sort's block size follows the subgroup size
    /// (`RadixSort::block_size`), so a change makes a new sorter on the next reassigning render
    /// or `record`, which (as after `set_assignment`) must then run while nothing recorded by
    /// `record` is pending.
    ///
    /// # Errors
    /// [`Error::NoDevice`] for a size asked without subgroup size control; [`Error::Invalid`]
    /// for a size that is not a power of two within the device's [`minSubgroupSize`,
    /// `maxSubgroupSize`]. The setting is unchanged after an error.
    pub fn set_subgroup_size(&mut self, size: Option<u32>) -> Result<()> {
        self.subgroup_size = check_subgroup_size(self.ctx, size)?;
        Ok(())
    }

    /// The subgroup size of the renderer's pipelines: the size they require where
    /// [`Renderer::subgroup_size_required`], else the device's default `subgroupSize` (what a
    /// driver without subgroup size control uses for compute).
    pub fn subgroup_size(&self) -> u32 {
        self.subgroup_size.unwrap_or(self.ctx.info.subgroup_size)
    }

    /// Whether the renderer's pipelines are created with a required subgroup size.
    pub fn subgroup_size_required(&self) -> bool {
        self.subgroup_size.is_some()
    }

    /// After a reassigning render: the sorted keys and the permutation (invocation → pixel)
    /// the next frame would use, as the GPU left them.
    pub fn assignment_state(&self) -> Result<(Vec<u32>, Vec<u32>)> {
        let sorter = self.sorter.as_ref().ok_or_else(|| Error::Invalid("no reassigning render has run".into()))?;
        let n = self.sorter_capacity as u64 * 4;
        let keys = sorter.keys().download(self.ctx, n)?;
        let values = sorter.values().download(self.ctx, n)?;
        Ok((bytemuck::cast_slice(&keys).to_vec(), bytemuck::cast_slice(&values).to_vec()))
    }

    /// Compiles the robustness knobs `r` into every later render and trace (robust by default).
    /// The f64 fallback is dropped where the device lacks shaderFloat64.
    pub fn set_robustness(&mut self, r: crate::robust::Robustness) {
        self.robustness = crate::robust::Robustness { f64_fallback: r.f64_fallback && self.ctx.info.shader_float64, ..r };
    }

    /// The robustness knobs in use (after `set_robustness`'s device check).
    pub fn robustness(&self) -> crate::robust::Robustness {
        // The f64-free module has no f64 fallback to switch on.
        crate::robust::Robustness { f64_fallback: self.robustness.f64_fallback && !self.float64_free, ..self.robustness }
    }

    /// Builds later pipelines from the f64-free SPIR-V modules even where the device has
    /// shaderFloat64 (for tests, and to measure what the f64-free module costs); `false` goes back
    /// to the device's choice. The f64-free module always uses the watertight test's conservative
    /// f32 fallback (`robustness().f64_fallback` reads false).
    pub fn force_float64_free(&mut self, on: bool) {
        self.float64_free = on || !self.ctx.info.shader_float64;
    }

    /// Whether later pipelines come from the f64-free modules (no `Float64` capability).
    pub fn float64_free(&self) -> bool {
        self.float64_free
    }

    /// Russian roulette in later renders: after `start` bounce rays (None: off, the default) each
    /// further bounce ray survives with probability q = clamp(max throughput component, 0.05,
    /// 0.95) and the survivor's throughput is divided by q (unbiased; `glsl/path.glsl`). A
    /// specialization constant: off, the roulette code is not in the kernel.
    pub fn set_russian_roulette(&mut self, start: Option<u32>) {
        self.roulette = start;
    }

    /// The Russian roulette of later renders (`set_russian_roulette`).
    pub fn russian_roulette(&self) -> Option<u32> {
        self.roulette
    }

    fn write_descriptors(&self) {
        let mut infos: Vec<[vk::DescriptorBufferInfo; 1]> = self.scene.buffers.iter().map(|b| [b.descriptor()]).collect();
        // Once a sorter exists its buffers stay bound as the kernel's keys and permutation, so
        // replacing another buffer (a resize, moved instances) keeps a recorded reassignment going.
        if let Some(sorter) = &self.sorter {
            infos[binding::ASSIGN_KEYS as usize] = [sorter.keys().descriptor()];
            infos[binding::ASSIGN_PERMUTATION as usize] = [sorter.values().descriptor()];
        }
        let writes: Vec<vk::WriteDescriptorSet> = infos
            .iter()
            .enumerate()
            .map(|(b, info)| {
                vk::WriteDescriptorSet::default()
                    .dst_set(self.set)
                    .dst_binding(b as u32)
                    .descriptor_type(descriptor_type(b as u32))
                    .buffer_info(info)
            })
            .collect();
        unsafe { self.ctx.device.update_descriptor_sets(&writes, &[]) };
    }

    /// Replaces the buffer at `binding` by one of `size` bytes (for per-call inputs and outputs).
    pub(crate) fn replace_buffer(&mut self, b: u32, name: &str, size: u64, data: Option<&[u8]>) -> Result<()> {
        let usage = usage_for(b) | vk::BufferUsageFlags::TRANSFER_SRC | vk::BufferUsageFlags::TRANSFER_DST;
        let buffer = match data {
            Some(bytes) => Buffer::with_data(self.ctx, name, bytes, usage)?,
            None => Buffer::new(self.ctx, name, size, usage, MemoryLocation::GpuOnly)?,
        };
        let old = std::mem::replace(&mut self.scene.buffers[b as usize], buffer);
        old.destroy(self.ctx);
        self.write_descriptors();
        Ok(())
    }

    fn pipeline(&mut self, mut key: PipelineKey) -> Result<vk::Pipeline> {
        // Every render pipeline gets the renderer's effect set, whoever asks (render, embedding);
        // the other kernels don't read the effect constants, so one pipeline serves all sets.
        key.variant.effects = if key.kernel.shades() { self.effects } else { Effects::all() };
        key.variant.robustness = self.robustness();
        key.variant.roulette = if key.kernel.shades() { self.roulette } else { None };
        key.variant.float64_free = self.float64_free;
        key.variant.assign = if key.kernel.shades() { self.assign } else { Assign::Tiles };
        key.variant.divergence = self.divergence && key.kernel != Kernel::LayoutProbe;
        key.variant.shader_clock = key.variant.divergence && self.counts_clock();
        key.variant.loop_probe = self.ctx.info.loop_iteration_limit.is_some() && key.kernel != Kernel::LayoutProbe;
        // The render and trace kernels run with the renderer's subgroup size (their subgroup
        // sums, and the divergence counters' ballots, then see the size reported); the layout
        // probe uses no subgroup operation.
        let local = match key.kernel {
            Kernel::Render => Some((key.variant.tile.0, key.variant.tile.1, 1)),
            Kernel::Trace | Kernel::TracePersistent => Some((limits::GROUP_1D, 1, 1)),
            Kernel::LayoutProbe => None,
            Kernel::Wavefront(pass) => Some(pass.local_size(key.variant.tile)),
        };
        let subgroup = match local {
            Some(local) => subgroup_request(self.ctx, self.subgroup_size, local)?,
            None => None,
        };
        if let Some(&p) = self.pipelines.get(&(key, subgroup)) {
            return Ok(p);
        }
        if key.variant.nodes == NodeMemory::Uniform && self.data.nodes.len() > limits::UNIFORM_NODES as usize {
            return Err(Error::TooBig(format!(
                "{} BIH nodes ({} bytes) exceed the uniform buffer's {} nodes; use --nodes storage",
                self.data.nodes.len(), self.data.nodes.len() * std::mem::size_of::<BihNode>(), limits::UNIFORM_NODES
            )));
        }
        let (name, code) = match key.kernel {
            Kernel::Render => ("render", key.variant.module(spirv::RENDER, spirv::RENDER_NO_FLOAT64, spirv::RENDER_CLOCK)),
            Kernel::Trace => ("trace", key.variant.module(spirv::TRACE, spirv::TRACE_NO_FLOAT64, spirv::TRACE_CLOCK)),
            Kernel::TracePersistent => ("trace_persistent", key.variant.module(spirv::TRACE_PERSISTENT, spirv::TRACE_PERSISTENT_NO_FLOAT64, spirv::TRACE_PERSISTENT_CLOCK)),
            Kernel::LayoutProbe => ("layout_probe", spirv::LAYOUT_PROBE),
            Kernel::Wavefront(pass) => (pass.name(), pass.spirv(&key.variant)),
        };
        let (packed, node_layout) = (self.data.packed_corners(), self.data.node_layout());
        let spec = key.variant.specialization(self.data.max_depth, packed, node_layout);
        let v = &key.variant;
        let effects = if key.kernel.shades() { v.effects.names().join(" ") } else { "-".into() };
        let label = format!("{name}{} {:?} {:?} tile {:?}, depth {}{}, {} nodes, effects {effects}{}", if v.float64_free { " (f64-free module)" } else { "" }, v.accel, v.nodes, v.tile, self.data.max_depth,
            if packed { ", packed triangles" } else { "" }, node_layout.name(), subgroup.map(|r| format!(", subgroup {}{}", r.size, if r.full { " full" } else { "" })).unwrap_or_default());
        let cache = self.cache.as_ref().map_or(vk::PipelineCache::null(), |c| c.handle);
        let start = std::time::Instant::now();
        let p = compute_pipeline_sized(self.ctx, self.layouts.as_ref().unwrap(), &label, code, &spec, cache, subgroup)?;
        self.ctx.pipeline_created(&label, code, &spec, self.layouts.as_ref().unwrap().pipeline, subgroup);
        self.pipeline_seconds += start.elapsed().as_secs_f64();
        log::debug!("pipeline {label}: {:.1} ms", start.elapsed().as_secs_f64() * 1e3);
        self.pipelines.insert((key, subgroup), p);
        Ok(p)
    }

    /// The pipeline of `kernel` for `variant`, with the renderer's settings (src/render/wavefront.rs).
    pub(crate) fn kernel_pipeline(&mut self, kernel: Kernel, variant: Variant) -> Result<vk::Pipeline> {
        self.pipeline(PipelineKey { kernel, variant })
    }

    pub(crate) fn bind(&self, cmd: vk::CommandBuffer, pipeline: vk::Pipeline) {
        let d = &self.ctx.device;
        unsafe {
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, pipeline);
            d.cmd_bind_descriptor_sets(cmd, vk::PipelineBindPoint::COMPUTE, self.layouts.as_ref().unwrap().pipeline, 0, &[self.set], &[]);
        }
    }

    pub(crate) fn push(&self, cmd: vk::CommandBuffer, words: &[u32]) {
        let mut bytes = [0u8; pipeline::PUSH_CONSTANT_BYTES as usize];
        bytes[..words.len() * 4].copy_from_slice(bytemuck::cast_slice(words));
        unsafe { self.ctx.device.cmd_push_constants(cmd, self.layouts.as_ref().unwrap().pipeline, vk::ShaderStageFlags::COMPUTE, 0, &bytes) };
    }

    fn compute_barrier(&self, cmd: vk::CommandBuffer) {
        let barrier = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE)
            .dst_access_mask(vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE)];
        unsafe {
            self.ctx.device.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::COMPUTE_SHADER, vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::DependencyFlags::empty(), &barrier, &[], &[]);
        }
    }

    /// Compiles the divergence counters (SIMD utilisation, node visits and triangle tests per
    /// bounce; `glsl/divergence.glsl`) into later render and trace pipelines, or takes them out.
    /// Off (the default), the counting code is not in the kernel at all. Counting needs subgroup
    /// ballot and vote operations, which Vulkan 1.1 devices report; without them this fails.
    pub fn set_divergence_counters(&mut self, on: bool) -> Result<()> {
        let needed = vk::SubgroupFeatureFlags::BALLOT | vk::SubgroupFeatureFlags::VOTE | vk::SubgroupFeatureFlags::ARITHMETIC;
        if on && !self.ctx.info.subgroup_operations.contains(needed) {
            return Err(Error::NoDevice(format!("{} lacks subgroup ballot/vote/arithmetic in compute shaders, which divergence counters need", self.ctx.info.name)));
        }
        self.divergence = on;
        Ok(())
    }

    /// The divergence counters of the last `trace` (None unless they were compiled in).
    pub fn last_trace_divergence(&self) -> Option<Divergence> {
        self.trace_divergence
    }

    fn reset_divergence(&self, cmd: vk::CommandBuffer) {
        unsafe { self.ctx.device.cmd_fill_buffer(cmd, self.scene.buffers[binding::DIVERGENCE as usize].raw, 0, vk::WHOLE_SIZE, 0) };
    }

    /// Whether the divergence counters, when compiled in, also read the subgroup clock: the
    /// device has it, and the renderer uses the f64 modules (the clock builds are those).
    fn counts_clock(&self) -> bool {
        self.ctx.info.shader_subgroup_clock && !self.float64_free
    }

    fn read_divergence(&self) -> Result<Divergence> {
        let bytes = self.scene.buffers[binding::DIVERGENCE as usize].download(self.ctx, 4 * crate::layout::divergence::WORDS as u64)?;
        Ok(Divergence::from_words(bytemuck::cast_slice(&bytes), self.counts_clock()))
    }

    /// Renders `settings.frames` progressive frames and returns their average.
    /// `progress(frames_done)` is called after every submitted batch of frames.
    pub fn render(&mut self, settings: &RenderSettings, mut progress: impl FnMut(u32)) -> Result<(Image, RenderStats)> {
        if settings.width == 0 || settings.height == 0 || settings.frames == 0 {
            return Err(Error::Invalid("width, height and frames must be at least 1".into()));
        }
        let pixels = settings.width as u64 * settings.height as u64;
        if pixels * 16 > self.ctx.info.max_storage_range as u64 {
            return Err(Error::TooBig(format!("{}x{} needs an accumulation buffer beyond maxStorageBufferRange", settings.width, settings.height)));
        }
        self.check_loop_limit(settings)?;
        let wavefront = self.execution == ExecutionModel::Wavefront;
        if wavefront {
            self.check_wavefront_size(settings)?;
        }
        let pipeline = if wavefront { vk::Pipeline::null() } else { self.pipeline(PipelineKey { kernel: Kernel::Render, variant: Variant::of(settings) })? };
        let params = self.data.frame_params(&settings.camera, settings.width, settings.height, settings.bounces, settings.seed);
        self.scene.buffers[binding::PARAMS as usize].upload(self.ctx, bytemuck::bytes_of(&params))?;
        self.replace_buffer(binding::ACCUMULATION, "accumulation", pixels * 16, None)?;

        let reassign = self.assign != Assign::Tiles;
        if reassign && !wavefront {
            self.prepare_assignment(settings)?;
        }

        // Batches keep each submission short (driver watchdogs) and let the progress bar move.
        let per_frame_rays = pixels * (settings.bounces as u64 + 1);
        // Also bounds each batch's 32-bit ray counters: 2 * 50M < 2^32 even with a shadow ray per bounce.
        let batch = ((50_000_000 / per_frame_rays.max(1)) as u32).clamp(1, MAX_BATCH);
        // The wavefront reorders between bounces instead (its own sorts; no frame permutation).
        let wave = if wavefront { Some(self.prepare_wavefront(settings, batch)?) } else { None };
        let start = std::time::Instant::now();
        let mut gpu_seconds = 0.0;
        let (mut render_seconds, mut sort_seconds) = (0.0, 0.0);
        let mut have_gpu_time = self.timestamps != vk::QueryPool::null();
        let mut frame = 0;
        let mut rays = RayTotals::default();
        let counters = self.scene.buffers[binding::COUNTERS as usize].raw;
        let mut divergence = self.divergence.then(Divergence::default);
        while frame < settings.frames {
            let count = batch.min(settings.frames - frame);
            let ts = self.timestamps;
            self.ctx.submit_and_wait("render frames", |cmd| unsafe {
                let d = &self.ctx.device;
                // 32-bit counters are zeroed per batch and summed in 64 bits on the host.
                d.cmd_fill_buffer(cmd, counters, 0, vk::WHOLE_SIZE, 0);
                if divergence.is_some() {
                    self.reset_divergence(cmd);
                }
                let barrier = [vk::MemoryBarrier::default()
                    .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
                    .dst_access_mask(vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE)];
                d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::COMPUTE_SHADER,
                    vk::DependencyFlags::empty(), &barrier, &[], &[]);
                if ts != vk::QueryPool::null() {
                    d.cmd_reset_query_pool(cmd, ts, 0, 1 + 2 * count);
                    d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::TOP_OF_PIPE, ts, 0);
                }
                for (k, f) in (frame..frame + count).enumerate() {
                    let queries = (ts != vk::QueryPool::null()).then_some((ts, 1 + 2 * k as u32));
                    match &wave {
                        Some(w) => self.record_wavefront_frame(cmd, w, f, k as u32, settings, queries),
                        None => self.record_frame(cmd, pipeline, f, vk::Extent2D { width: settings.width, height: settings.height }, settings.tile, queries),
                    }
                }
            })?;
            if have_gpu_time {
                match self.pass_seconds(count) {
                    Some((total, render, sort)) => {
                        // The wavefront's sorts run between its bounces, timed on their own.
                        let between = if wave.is_some() { self.wavefront_sort_seconds(count) } else { 0.0 };
                        gpu_seconds += total;
                        render_seconds += render - between;
                        sort_seconds += sort + between;
                    }
                    None => have_gpu_time = false,
                }
            }
            let c = self.read_counters()?;
            if c.loops_cut > 0 {
                return Err(self.loops_cut_error(c.loops_cut, settings.accel, Some(settings.bounces)));
            }
            rays.camera += c.camera as u64;
            rays.bounce += c.bounce as u64;
            rays.shadow += c.shadow as u64;
            if let Some(d) = &mut divergence {
                d.accumulate(&self.read_divergence()?);
            }
            frame += count;
            progress(frame);
        }
        let seconds = start.elapsed().as_secs_f64();
        let bytes = self.scene.buffers[binding::ACCUMULATION as usize].download(self.ctx, pixels * 16)?;
        let sums: &[[f32; 4]] = bytemuck::cast_slice(&bytes);
        let mut non_finite = 0u64;
        let scale = 1.0 / settings.frames as f32;
        let pixels = sums
            .iter()
            .map(|s| {
                non_finite += s[3] as u64;
                glam::Vec3::new(s[0], s[1], s[2]) * scale
            })
            .collect();
        let image = Image { width: settings.width, height: settings.height, pixels };
        Ok((image, RenderStats {
            seconds,
            gpu_seconds: have_gpu_time.then_some(gpu_seconds),
            non_finite_samples: non_finite,
            rays,
            render_gpu_seconds: have_gpu_time.then_some(render_seconds),
            sort_gpu_seconds: have_gpu_time.then_some(sort_seconds),
            divergence,
        }))
    }

    /// The ray counters as the last submitted work left them.
    pub(crate) fn read_counters(&self) -> Result<RayCounters> {
        let size = std::mem::size_of::<RayCounters>() as u64;
        Ok(bytemuck::pod_read_unaligned(&self.scene.buffers[binding::COUNTERS as usize].download(self.ctx, size)?))
    }

    /// The error for work whose loops the driver ended by force (the `LOOP_PROBE` count):
    /// the exact check behind `check_loop_limit`'s estimate.
    pub(crate) fn loops_cut_error(&self, invocations: u32, accel: Accel, bounces: Option<u32>) -> Error {
        let limit = self.ctx.info.loop_iteration_limit.unwrap_or_default();
        let bounces = bounces.map_or(String::new(), |b| format!(" with {b} bounces"));
        // Under a full hierarchy the loops run long only where a leaf holds more triangles than
        // the limit (coplanar duplicates no plane can split): no other accel helps there.
        let advice = if accel == Accel::Bih { "fewer triangles per leaf, or another device" } else { "use --accel bih or faces, fewer bounces, or another device" };
        Error::TooBig(format!(
            "{} ended the shader loops of {invocations} invocations by force after {limit} iterations (its loop limiter), so --accel {}{bounces} over {} triangles would give a wrong result: {advice}",
            self.ctx.info.name, accel.name(), self.data.instanced_triangles()
        ))
    }

    /// Refuses a render the driver would silently cut short: a linear face scan tests every
    /// triangle of every reached object once per ray, and a path casts up to 2B + 1 rays, so
    /// the loops of one invocation can run (2B + 1) × triangles times — beyond lavapipe's 65535.
    fn check_loop_limit(&self, settings: &RenderSettings) -> Result<()> {
        let Some(limit) = self.ctx.info.loop_iteration_limit else { return Ok(()) };
        if settings.accel.face_bih() {
            return Ok(());
        }
        let triangles = self.data.instanced_triangles();
        // A wavefront invocation traces one ray; a megakernel one a whole path's.
        let rays = if self.execution == ExecutionModel::Wavefront { 1 } else { 2 * settings.bounces as u64 + 1 };
        let worst = rays * (triangles + self.data.instances.len() as u64);
        if worst > limit {
            return Err(Error::TooBig(format!(
                "{} ends shader loops after {limit} iterations per invocation; --accel {} over {triangles} triangles with {} bounces may need {worst}, so the image would be wrong: use --accel bih or faces, fewer bounces, or another device",
                self.ctx.info.name, settings.accel.name(), settings.bounces
            )));
        }
        Ok(())
    }

    /// Makes the sorter big enough, binds its buffers as the kernel's key and permutation
    /// buffers, and seeds the permutation with tile order (frame 0 runs as `Tiles` does).
    fn prepare_assignment(&mut self, settings: &RenderSettings) -> Result<()> {
        let ctx = self.ctx;
        let sorter = self.ensure_sorter(settings.width * settings.height)?;
        sorter.values().upload(ctx, bytemuck::cast_slice(&super::assign::tile_order(settings.width, settings.height, settings.tile)))?;
        Ok(())
    }

    /// A sorter for at least `pixels` pairs, bound as the kernel's key and permutation buffers
    /// (`write_descriptors`). Creating one replaces buffers and rewrites the descriptor set, so
    /// it must happen while no submitted work uses them; a big enough sorter of the renderer's
    /// subgroup size (`set_subgroup_size`) is kept as it is.
    pub(crate) fn ensure_sorter(&mut self, pixels: u32) -> Result<&RadixSort<'c>> {
        if self.sorter.is_none() || self.sorter_capacity < pixels || self.sorter_subgroup_size != self.subgroup_size {
            self.sorter = None;
            self.sorter_capacity = 0;
            let made = RadixSort::with_subgroup_size(self.ctx, pixels, self.subgroup_size).map(|sorter| {
                self.sorter = Some(sorter);
                self.sorter_capacity = pixels;
                self.sorter_subgroup_size = self.subgroup_size;
            });
            // Rebinds the keys and permutation, to the new sorter or (failed) the unused buffers.
            self.write_descriptors();
            made?;
        }
        Ok(self.sorter.as_ref().expect("made above"))
    }

    /// The sorter of reassigning renders, once one has been made.
    pub(crate) fn sorter(&self) -> Option<&RadixSort<'c>> {
        self.sorter.as_ref()
    }

    /// The sort scope later renders use (`set_assignment`).
    pub fn sort_scope(&self) -> SortScope {
        self.sort_scope
    }

    /// Records frame `frame` of a progressive render of `extent` pixels with `pipeline` (a
    /// render pipeline of the current assignment) into `cmd`: the render dispatch and, for a
    /// reassigning strategy, the sort of the keys it wrote into the next frame's permutation
    /// (the sorter must exist: `ensure_sorter`). Each is followed by a compute → compute barrier
    /// (`SHADER_WRITE` → `SHADER_READ | SHADER_WRITE`), so the next frame sees both. With
    /// `timestamps` = (pool, q) it writes timestamp q after the render and q + 1 after the sort.
    /// `render` and the embedding API's `record` both record their frames with it.
    pub(crate) fn record_frame(&self, cmd: vk::CommandBuffer, pipeline: vk::Pipeline, frame: u32, extent: vk::Extent2D, tile: (u32, u32), timestamps: Option<(vk::QueryPool, u32)>) {
        let d = &self.ctx.device;
        let (width, height) = (extent.width, extent.height);
        let reassign = self.assign != Assign::Tiles;
        let groups = if reassign {
            // One tile's worth of invocations per workgroup, workgroups in a row (see render.comp).
            ((width * height).div_ceil(tile.0 * tile.1), 1)
        } else {
            (width.div_ceil(tile.0), height.div_ceil(tile.1))
        };
        // A `frame N` scope around the frame's passes (strahl profile folds frames by it); it
        // closes before timestamp q + 1, so the frame scope lies within the frame's timestamps.
        self.ctx.begin_label(cmd, &format!("frame {frame}"));
        self.ctx.begin_label(cmd, "render");
        // Bound every frame: the sort binds its own pipelines and descriptor set.
        self.bind(cmd, pipeline);
        self.push(cmd, &[frame]);
        unsafe { d.cmd_dispatch(cmd, groups.0, groups.1, 1) };
        self.compute_barrier(cmd);
        self.ctx.end_label(cmd);
        if let Some((pool, q)) = timestamps {
            unsafe { d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, pool, q) };
        }
        if let (true, Some(sorter)) = (reassign, &self.sorter) {
            self.ctx.begin_label(cmd, &format!("assignment sort ({})", self.assign.name()));
            sorter.record(cmd, width * height, self.assign.key_bits(), self.sort_scope);
            self.compute_barrier(cmd);
            self.ctx.end_label(cmd);
        }
        self.ctx.end_label(cmd);
        if let Some((pool, q)) = timestamps {
            unsafe { d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, pool, q + 1) };
        }
    }

    /// (total, render, sort) GPU seconds of the last batch of `frames` frames.
    fn pass_seconds(&self, frames: u32) -> Option<(f64, f64, f64)> {
        let n = (1 + 2 * frames) as usize;
        let mut ticks = vec![0u64; n];
        unsafe {
            self.ctx.device.get_query_pool_results(self.timestamps, 0, &mut ticks, vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT).ok()?;
        }
        let dt = |a: usize, b: usize| self.ctx.info.timestamp_seconds(ticks[a], ticks[b]);
        let (mut render, mut sort) = (0.0, 0.0);
        for k in 0..frames as usize {
            render += dt(2 * k, 2 * k + 1);
            sort += dt(2 * k + 1, 2 * k + 2);
        }
        Some((dt(0, n - 1), render, sort))
    }

    /// GPU seconds between the two timestamps of the last submission, masked by
    /// `timestampValidBits` and scaled by `timestampPeriod`.
    fn elapsed_gpu_seconds(&self) -> Option<f64> {
        let mut ticks = [0u64; 2];
        unsafe {
            self.ctx.device.get_query_pool_results(self.timestamps, 0, &mut ticks, vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT).ok()?;
        }
        Some(self.ctx.info.timestamp_seconds(ticks[0], ticks[1]))
    }

    /// The device this renderer runs on.
    pub fn device_info(&self) -> &crate::gpu::DeviceInfo {
        &self.ctx.info
    }

    /// Closest (or, with `any_hit`, any) hits of a batch of world-space rays. Every ray's tmin
    /// must be at least 0 (`Error::Invalid` otherwise, before anything is traced).
    pub fn trace(&mut self, rays: &[GpuRay], accel: Accel, nodes: NodeMemory, any_hit: bool) -> Result<Vec<GpuHit>> {
        if rays.is_empty() {
            return Ok(Vec::new());
        }
        self.trace_submit(rays, accel, nodes, any_hit)?;
        self.download_hits(rays.len())
    }

    /// The hits buffer's first `count` hits.
    fn download_hits(&self, count: usize) -> Result<Vec<GpuHit>> {
        let bytes = self.scene.buffers[binding::HITS as usize].download(self.ctx, (count * std::mem::size_of::<GpuHit>()) as u64)?;
        Ok(bytemuck::cast_slice(&bytes).to_vec())
    }

    /// Uploads a non-empty batch and the scene constants and traces it once into the hits
    /// buffer, with the loop-limit checks, and reads the divergence counters when compiled in.
    fn trace_submit(&mut self, rays: &[GpuRay], accel: Accel, nodes: NodeMemory, any_hit: bool) -> Result<()> {
        check_ray_tmin(rays)?;
        if let (Some(limit), false) = (self.ctx.info.loop_iteration_limit, accel.face_bih()) {
            let worst = self.data.instanced_triangles() + self.data.instances.len() as u64;
            if worst > limit {
                return Err(Error::TooBig(format!("{} ends shader loops after {limit} iterations; a linear scan of {worst} triangles exceeds it", self.ctx.info.name)));
            }
        }
        (self.last_trace_schedule, self.last_auto_sample) = self.resolve_trace_schedule(rays, accel, nodes, any_hit);
        let (kernel, push, groups) = self.trace_kernel(self.last_trace_schedule, rays.len() as u32, any_hit);
        let pipeline = self.pipeline(PipelineKey { kernel, variant: Variant { accel, nodes, tile: (1, 1), ..Variant::default() } })?;
        // Only the scene constants matter to the trace kernel; the camera part is unused.
        let camera = Camera { position: glam::Vec3::ZERO, forward: glam::Vec3::NEG_Z, up: glam::Vec3::Y, yfov: 1.0 };
        let params = self.data.frame_params(&camera, 1, 1, 0, 0);
        self.scene.buffers[binding::PARAMS as usize].upload(self.ctx, bytemuck::bytes_of(&params))?;
        self.replace_buffer(binding::RAYS, "rays", 0, Some(bytemuck::cast_slice(rays)))?;
        let hit_bytes = (rays.len() * std::mem::size_of::<GpuHit>()) as u64;
        self.replace_buffer(binding::HITS, "hits", hit_bytes, None)?;
        let counting = self.divergence;
        let counters = self.scene.buffers[binding::COUNTERS as usize].raw;
        self.ctx.submit_and_wait("trace rays", |cmd| unsafe {
            // The loop-limiter probe counts into the ray counters' last word.
            self.ctx.device.cmd_fill_buffer(cmd, counters, 0, vk::WHOLE_SIZE, 0);
            if counting {
                self.reset_divergence(cmd);
            }
            let barrier = [vk::MemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
                .dst_access_mask(vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE)];
            self.ctx.device.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::DependencyFlags::empty(), &barrier, &[], &[]);
            self.bind(cmd, pipeline);
            self.push(cmd, &push);
            self.ctx.device.cmd_dispatch(cmd, groups, 1, 1);
        })?;
        let cut = self.read_counters()?.loops_cut;
        if cut > 0 {
            return Err(self.loops_cut_error(cut, accel, None));
        }
        self.trace_divergence = if counting { Some(self.read_divergence()?) } else { None };
        Ok(())
    }

    /// Traces the same batch `repeats` times and returns the hits and the GPU seconds of each
    /// repeat's dispatch alone (upload and readback excluded), for throughput measurements.
    /// The hits are those the last timed dispatch wrote (into a zeroed buffer).
    pub fn trace_timed(&mut self, rays: &[GpuRay], accel: Accel, nodes: NodeMemory, any_hit: bool, repeats: u32) -> Result<(Vec<GpuHit>, Vec<f64>)> {
        if self.timestamps == vk::QueryPool::null() {
            return Err(Error::NoDevice(format!("{} has no timestamp queries on its compute queue", self.ctx.info.name)));
        }
        if rays.is_empty() {
            self.last_trace_schedule = TraceSchedule::Grid;
            self.last_auto_sample = None;
        } else {
            self.trace_submit(rays, accel, nodes, any_hit)?;
        }
        let (kernel, push, groups) = self.trace_kernel(self.last_trace_schedule, rays.len() as u32, any_hit);
        let pipeline = self.pipeline(PipelineKey { kernel, variant: Variant { accel, nodes, tile: (1, 1), ..Variant::default() } })?;
        let queue = kernel == Kernel::TracePersistent;
        let times = time_at_sustained_clock(self.ctx.info.clock_lead_seconds, repeats, |lead| self.time_trace_dispatch(pipeline, groups, push, queue, lead))?;
        let hits = if rays.is_empty() { Vec::new() } else { self.download_hits(rays.len())? };
        Ok((hits, times))
    }

    /// How later batch traces (`trace`, `trace_timed`) schedule their rays; the default is
    /// [`TraceSchedule::Auto`]. A schedule the trace can't run with falls back to the grid
    /// (see [`TraceSchedule::Persistent`]); [`Renderer::trace_runs_persistent`] says where it
    /// can, [`Renderer::last_trace_schedule`] what the last batch ran.
    pub fn set_trace_schedule(&mut self, schedule: TraceSchedule) {
        self.trace_schedule = schedule;
    }

    /// The schedule set for later batch traces.
    pub fn trace_schedule(&self) -> TraceSchedule {
        self.trace_schedule
    }

    /// Whether a trace with `accel` and `nodes` can run the persistent kernel under the schedule
    /// set (under `Auto`, a batch of long rays then does).
    pub fn trace_runs_persistent(&self, accel: Accel, nodes: NodeMemory) -> bool {
        let wide = self.data.node_layout() == crate::bih::NodeLayout::Wide && nodes == NodeMemory::Storage;
        matches!(self.trace_schedule, TraceSchedule::Persistent { .. } | TraceSchedule::Auto { .. })
            && accel == Accel::Bih
            && !wide
            && !self.divergence
            && self.ctx.info.subgroup_operations.contains(vk::SubgroupFeatureFlags::BALLOT)
    }

    /// The schedule the last batch trace ran: `Grid` or `Persistent` (what `Auto` chose).
    pub fn last_trace_schedule(&self) -> TraceSchedule {
        self.last_trace_schedule
    }

    /// What `Auto`'s sample measured of the last batch trace, where `Auto` was set and the
    /// persistent kernel could run (else `None`: then nothing was sampled).
    pub fn last_auto_sample(&self) -> Option<AutoSample> {
        self.last_auto_sample
    }

    /// The schedule a batch runs under the one set (`Grid` or `Persistent`), and what `Auto`'s
    /// sample measured where it took one.
    fn resolve_trace_schedule(&self, rays: &[GpuRay], accel: Accel, nodes: NodeMemory, any_hit: bool) -> (TraceSchedule, Option<AutoSample>) {
        if !self.trace_runs_persistent(accel, nodes) {
            return (TraceSchedule::Grid, None);
        }
        match self.trace_schedule {
            TraceSchedule::Auto { refill } => {
                let sample = AutoSample::of(&self.data, rays, accel, any_hit, &self.robustness, self.ctx.info.subgroup_size);
                let persistent = sample.work_per_ray >= AUTO_PERSISTENT_WORK && sample.lane_balance < AUTO_PERSISTENT_BALANCE;
                (if persistent { TraceSchedule::Persistent { refill } } else { TraceSchedule::Grid }, Some(sample))
            }
            TraceSchedule::Persistent { refill } => (TraceSchedule::Persistent { refill }, None),
            TraceSchedule::Grid => (TraceSchedule::Grid, None),
        }
    }

    /// The kernel a batch trace of `count` rays runs under `schedule` (`Grid` or `Persistent`),
    /// its push constants and its workgroups (glsl/trace.comp, glsl/trace_persistent.comp).
    fn trace_kernel(&self, schedule: TraceSchedule, count: u32, any_hit: bool) -> (Kernel, [u32; 4], u32) {
        match schedule {
            TraceSchedule::Persistent { refill } => {
                // Under a loop limiter (lavapipe's: glsl/common.glsl) an invocation's loops count
                // together over all its rays, so each takes at most two, and the dispatch is
                // half the grid: every lane must then take a second ray (the refill is exercised
                // wherever the tests run). Elsewhere a lane takes rays until the queue is dry,
                // and the grid's workgroups start as the GPU has room (those that find the
                // queue empty end at once).
                let rays_per_lane = if self.ctx.info.loop_iteration_limit.is_some() { 2 } else { 0 };
                let lanes = count.div_ceil(rays_per_lane.max(1));
                (Kernel::TracePersistent, [count, any_hit as u32, refill.max(1), rays_per_lane], lanes.div_ceil(limits::GROUP_1D))
            }
            _ => (Kernel::Trace, [count, any_hit as u32, 0, 0], count.div_ceil(limits::GROUP_1D)),
        }
    }

    /// GPU seconds of one trace dispatch over the uploaded batch, recorded after `lead` untimed
    /// ones in the same command buffer (they keep the clocks up: `time_at_sustained_clock`).
    /// With `queue` (the persistent kernel) the ray queue is zeroed before each dispatch; the
    /// hits buffer is zeroed before the timed one, so that what it holds after is that
    /// dispatch's work alone.
    fn time_trace_dispatch(&self, pipeline: vk::Pipeline, groups: u32, push: [u32; 4], queue: bool, lead: u32) -> Result<f64> {
        let ts = self.timestamps;
        let counters = self.scene.buffers[binding::COUNTERS as usize].raw;
        let hits = self.scene.buffers[binding::HITS as usize].raw;
        let queue_offset = std::mem::offset_of!(RayCounters, trace_queue) as u64;
        self.ctx.submit_and_wait("trace rays (timed)", |cmd| unsafe {
            let d = &self.ctx.device;
            d.cmd_reset_query_pool(cmd, ts, 0, 2);
            self.bind(cmd, pipeline);
            self.push(cmd, &push);
            let filled = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::TRANSFER_WRITE).dst_access_mask(vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE)];
            let reset = |timed: bool| {
                if timed {
                    d.cmd_fill_buffer(cmd, hits, 0, vk::WHOLE_SIZE, 0);
                }
                if queue {
                    d.cmd_fill_buffer(cmd, counters, queue_offset, 4, 0);
                }
                if timed || queue {
                    d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::COMPUTE_SHADER, vk::DependencyFlags::empty(), &filled, &[], &[]);
                }
            };
            // Each dispatch rewrites the hits (write-after-write between them), and with the
            // queue its counter, which the next fill overwrites.
            let order = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::SHADER_WRITE).dst_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)];
            for _ in 0..lead {
                reset(false);
                d.cmd_dispatch(cmd, groups, 1, 1);
                d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::COMPUTE_SHADER, vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER, vk::DependencyFlags::empty(), &order, &[], &[]);
            }
            reset(true);
            // Written once the lead dispatches have finished their compute stage.
            d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::COMPUTE_SHADER, ts, 0);
            d.cmd_dispatch(cmd, groups, 1, 1);
            d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, ts, 1);
        })?;
        self.elapsed_gpu_seconds().ok_or(Error::Vulkan { what: "vkGetQueryPoolResults", result: vk::Result::NOT_READY })
    }

    /// Runs the generated layout probe and returns the bytes it wrote (every shared struct in
    /// `STRUCT_FIELDS` order, packed as the scalar layout packs them).
    pub fn layout_probe(&mut self) -> Result<Vec<u8>> {
        let size: usize = STRUCT_FIELDS.iter().map(|s| s.1).sum();
        let pipeline = self.pipeline(PipelineKey { kernel: Kernel::LayoutProbe, variant: Variant { tile: (1, 1), ..Variant::default() } })?;
        self.replace_buffer(binding::PROBE, "layout probe", size as u64, None)?;
        self.ctx.submit_and_wait("layout probe", |cmd| unsafe {
            self.bind(cmd, pipeline);
            self.ctx.device.cmd_dispatch(cmd, 1, 1, 1);
        })?;
        self.scene.buffers[binding::PROBE as usize].download(self.ctx, size as u64)
    }
}

impl Drop for Renderer<'_> {
    fn drop(&mut self) {
        let ctx = self.ctx;
        unsafe {
            let _ = ctx.device.device_wait_idle();
            for (_, p) in self.pipelines.drain() {
                ctx.device.destroy_pipeline(p, None);
            }
        }
        if let Some(cache) = self.cache.take() {
            // A cache that can't be saved only costs the next run its compile time: warn, go on.
            if let Err(e) = cache.save(ctx) {
                log::warn!("{e}");
            }
            cache.destroy(ctx);
        }
        std::mem::take(&mut self.wavefront).destroy(ctx);
        unsafe {
            if self.timestamps != vk::QueryPool::null() {
                ctx.device.destroy_query_pool(self.timestamps, None);
            }
            if self.pool != vk::DescriptorPool::null() {
                ctx.device.destroy_descriptor_pool(self.pool, None);
            }
        }
        if let Some(live) = self.live.take() {
            live.destroy(ctx);
        }
        for b in self.scene.buffers.drain(..) {
            b.destroy(ctx);
        }
        if let Some(l) = self.layouts.take() {
            l.destroy(ctx);
        }
    }
}

/// Every traced ray's tmin must be at least 0, as Vulkan asks of OpTraceRayKHR's Tmin: the BIH
/// split's slab margin scales every plane distance as a positive one, which gives the exact
/// widening's children only while the interval starts at or after 0 (src/bih/traverse.rs
/// `split`). A NaN tmin fails too.
pub(crate) fn check_ray_tmin(rays: &[GpuRay]) -> Result<()> {
    match rays.iter().position(|r| !(r.tmin >= 0.0)) {
        Some(i) => Err(Error::Invalid(format!("ray {i} has tmin {}: a ray's tmin must be at least 0", rays[i].tmin))),
        None => Ok(()),
    }
}
