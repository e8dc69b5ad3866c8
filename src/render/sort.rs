//! A GPU key-value radix sort: 32-bit keys, 32-bit values, ascending and stable.
//!
//! The global sort is the least-significant-digit radix sort of Merrill & Grimshaw 2011 ("High
//! Performance and Scalable Radix Sorting") in the three-kernel form of Harada & Howes 2011
//! ("Introduction to GPU Radix Sort"). Each pass sorts by one 8-bit digit, in three dispatches:
//!
//! 1. `sort_hist`: a 256-bin digit histogram per block, stored digit-major
//!    (`hist[digit * blocks + block]`);
//! 2. `sort_scan`: one workgroup per digit scans that digit's row (exclusive) and writes the
//!    row's total; the scatter adds the scan of the 256 totals, which completes the digit-major
//!    exclusive scan of the whole histogram;
//! 3. `sort_scatter`: each block ranks its keys by digit, stably, with subgroup ballots (one
//!    match per digit bit) and per-subgroup counters in shared memory, stages the block in digit
//!    order in shared memory and writes each digit run contiguously to the other buffer pair.
//!
//! Passes alternate between the caller-visible buffers ([`RadixSort::keys`],
//! [`RadixSort::values`]) and a private pair; after an odd number of passes a copy kernel brings
//! the result back, so the sorted pairs always end in the caller's buffers. Only the digits that
//! cover the low `key_bits` bits are sorted, the last one masked to exactly those bits, so the
//! order is the stable order of `key & (2^key_bits - 1)` and short keys cost fewer passes.
//!
//! How many pairs a sort takes is read on the GPU from a one-word count buffer: the host's
//! number ([`RadixSort::record`]) or a counter an earlier pass left in a buffer
//! ([`RadixSort::record_counted`], e.g. the wavefront's live paths), with the dispatches sized
//! for the most it can be and blocks past the count returning at once.
//!
//! [`SortScope::Local`] sorts each block of [`RadixSort::block_size`] pairs on its own, all
//! passes in one dispatch in shared memory (the "local sort" of Harada & Howes), for callers that
//! only need coherence within a block and to measure what the global sort costs on top of it.
//!
//! [`SortScope::Ballot`] is no sort at all: one dispatch regroups each block into
//! [`BALLOT_BINS`] bins, stably, with subgroup ballots (glsl/sort_ballot.comp). A key's bin is
//! the [`BALLOT_BIN_BITS`] bits of `key & (2^key_bits - 1)` that end at the highest bit where
//! the block's keys differ: with `x` the OR over the block of `key ^ first key` (both masked),
//! `shift = max(msb(x) + 1 - BALLOT_BIN_BITS, 0)` (0 when `x` is 0) and
//! `bin = (key >> shift) & (BALLOT_BINS - 1)`. Within a block the bin is monotone in the key,
//! so the result is the block sorted by its keys' top varying 4 bits, equal bins in their
//! original order: coarser than [`SortScope::Local`], at the cost of one ranking pass.
//!
//! The workgroup size is chosen from the subgroup size — the device's default, or one asked
//! of [`RadixSort::with_subgroup_size`]: `min(256, 16 × subgroup size)`, so a workgroup has at
//! most 16 subgroups and the per-subgroup digit counters (16 × 256 words) fit shared memory.
//! Blocks are 8 keys per invocation: 2048 keys on a 32-wide NVIDIA GPU, 1024 on lavapipe
//! (8-wide). The kernels' in-block layout (each subgroup owns `subgroup size × 8` consecutive
//! keys) assumes full subgroups of that size, so where the device has subgroup size control
//! (VK_EXT_subgroup_size_control) every sort pipeline requires that size and full subgroups
//! (`crate::gpu::pipeline::subgroup_request`); elsewhere it relies on the driver using its
//! default size, which is what drivers without the extension do.

use ash::vk;
use gpu_allocator::MemoryLocation;

use crate::error::{Error, Result, VkContext};
use crate::gpu::pipeline::{check_subgroup_size, compute_pipeline_sized, spirv, subgroup_request, Layouts};
use crate::gpu::{Buffer, Context};

/// What a sort orders.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum SortScope {
    /// The whole array.
    Global,
    /// Each block of [`RadixSort::block_size`] consecutive pairs on its own (the last block may
    /// be shorter); pairs never leave their block.
    Local,
    /// No sort: each block of [`RadixSort::block_size`] pairs regrouped, stably, into
    /// [`BALLOT_BINS`] bins of its keys' top varying bits by subgroup ballots (one dispatch; see
    /// the module documentation for the bin). Pairs never leave their block.
    Ballot,
}

impl SortScope {
    pub const ALL: [SortScope; 3] = [SortScope::Global, SortScope::Local, SortScope::Ballot];

    /// The name `--sort-scope` takes.
    pub fn name(self) -> &'static str {
        match self {
            SortScope::Global => "global",
            SortScope::Local => "local",
            SortScope::Ballot => "ballot",
        }
    }
}

/// Key bits that pick a [`SortScope::Ballot`] bin (mirrors `BALLOT_BIN_BITS` in
/// glsl/sort_ballot.comp).
pub const BALLOT_BIN_BITS: u32 = 4;
/// Bins of [`SortScope::Ballot`].
pub const BALLOT_BINS: u32 = 1 << BALLOT_BIN_BITS;

/// Digit width of one pass (mirrors `SORT_DIGIT_BITS` in glsl/sort_common.glsl).
const DIGIT_BITS: u32 = 8;
/// Number of digit values.
const RADIX: u32 = 1 << DIGIT_BITS;
/// Keys per invocation per block (`SORT_ITEMS`).
const ITEMS: u32 = 8;
/// Largest workgroup and most subgroups per workgroup the shaders' shared arrays allow
/// (`SORT_MAX_WG`, `SORT_MAX_SUBGROUPS`).
const MAX_WORKGROUP: u32 = 256;
const MAX_SUBGROUPS: u32 = 16;
/// Shared memory the ranking kernels declare (smem, digit_start, global_base, scan_partials and
/// a word), rounded up: the device must offer at least this much.
const SHARED_BYTES: u32 = 4 * (4096 + 256 + 256 + 256 + 1);
/// Bytes of push constants (`SortPush`).
const PUSH_BYTES: u32 = 16;
/// Storage-buffer bindings: keys in, values in, keys out, values out, histogram, digit totals,
/// the count (`SortCount` in glsl/sort_common.glsl).
const BINDINGS: u32 = 7;
/// Workgroups per dispatch dimension every Vulkan device supports.
const MAX_GROUPS: u32 = 65535;

/// The push constants of every sort kernel (`SortPush` in glsl/sort_common.glsl).
#[repr(C)]
#[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Push {
    count: u32,
    shift: u32,
    bits: u32,
    blocks: u32,
}

/// A key-value radix sort with its own pipelines, descriptor sets and buffers for up to
/// `capacity` pairs. Dropping it destroys everything it created; it must not be dropped while a
/// command buffer recorded by [`RadixSort::record`] is still executing.
pub struct RadixSort<'c> {
    ctx: &'c Context,
    capacity: u32,
    workgroup: u32,
    /// The subgroup size the workgroup was chosen for, and whether the pipelines require it.
    subgroup: u32,
    subgroup_required: bool,
    set_layout: vk::DescriptorSetLayout,
    pipeline_layout: vk::PipelineLayout,
    pool: vk::DescriptorPool,
    /// `sets[0]`: caller's buffers in, private buffers out; `sets[1]`: the other way round.
    sets: [vk::DescriptorSet; 2],
    hist: vk::Pipeline,
    scan: vk::Pipeline,
    scatter: vk::Pipeline,
    local: vk::Pipeline,
    ballot: vk::Pipeline,
    copy: vk::Pipeline,
    timestamps: vk::QueryPool,
    /// keys, values, keys (ping-pong), values (ping-pong), histogram, digit totals, count (fewer
    /// only while `new` is building them).
    buffers: Vec<Buffer>,
}

impl<'c> RadixSort<'c> {
    /// Pipelines and buffers for sorting up to `capacity` pairs.
    ///
    /// # Errors
    /// [`Error::NoDevice`] when the device lacks the subgroup operations (basic, ballot,
    /// arithmetic in compute shaders), a usable subgroup size or enough shared memory;
    /// [`Error::Invalid`] when `capacity` needs more than 65535 blocks; Vulkan and allocation
    /// errors.
    pub fn new(ctx: &'c Context, capacity: u32) -> Result<RadixSort<'c>> {
        Self::with_subgroup_size(ctx, capacity, None)
    }

    /// [`RadixSort::new`] for subgroups of `subgroup_size` (`None`: the device's default size):
    /// the workgroup and block sizes follow from it, and where the device has subgroup size
    /// control every pipeline requires it (and full subgroups).
    ///
    /// # Errors
    /// As [`RadixSort::new`]; also [`Error::NoDevice`] for a size asked of a device without
    /// subgroup size control and [`Error::Invalid`] for one outside the device's range
    /// ([`crate::gpu::pipeline::check_subgroup_size`]).
    pub fn with_subgroup_size(ctx: &'c Context, capacity: u32, subgroup_size: Option<u32>) -> Result<RadixSort<'c>> {
        let info = &ctx.info;
        let required = check_subgroup_size(ctx, subgroup_size)?;
        let subgroup = required.unwrap_or(info.subgroup_size);
        if !subgroup.is_power_of_two() || subgroup > MAX_WORKGROUP {
            return Err(Error::NoDevice(format!("{}: subgroup size {subgroup} is not a power of two up to {MAX_WORKGROUP}", info.name)));
        }
        let mut sg_props = vk::PhysicalDeviceSubgroupProperties::default();
        let mut props2 = vk::PhysicalDeviceProperties2::default().push_next(&mut sg_props);
        // SAFETY: a property query on the context's own physical device.
        unsafe { ctx.instance.get_physical_device_properties2(ctx.physical_device, &mut props2) };
        let needed = vk::SubgroupFeatureFlags::BASIC | vk::SubgroupFeatureFlags::BALLOT | vk::SubgroupFeatureFlags::ARITHMETIC;
        if !sg_props.supported_operations.contains(needed) || !sg_props.supported_stages.contains(vk::ShaderStageFlags::COMPUTE) {
            return Err(Error::NoDevice(format!("{}: the radix sort needs subgroup basic, ballot and arithmetic operations in compute shaders", info.name)));
        }
        // At most MAX_SUBGROUPS subgroups per workgroup, and a power of two dividing 256 (each
        // invocation owns 256 / workgroup digits in the block scan).
        let mut workgroup = (MAX_SUBGROUPS * subgroup).min(MAX_WORKGROUP);
        while workgroup > info.max_workgroup_invocations && workgroup > subgroup {
            workgroup /= 2;
        }
        if workgroup > info.max_workgroup_invocations || workgroup / subgroup > MAX_SUBGROUPS {
            return Err(Error::NoDevice(format!("{}: no workgroup size fits subgroups of {subgroup} within {} invocations", info.name, info.max_workgroup_invocations)));
        }
        if info.max_shared_memory < SHARED_BYTES {
            return Err(Error::NoDevice(format!("{}: the radix sort needs {SHARED_BYTES} bytes of shared memory, the device has {}", info.name, info.max_shared_memory)));
        }
        let request = subgroup_request(ctx, required, (workgroup, 1, 1))?;
        let block = workgroup * ITEMS;
        let max_blocks = capacity.div_ceil(block);
        if max_blocks > MAX_GROUPS {
            return Err(Error::Invalid(format!("radix sort capacity {capacity}: more than {MAX_GROUPS} blocks of {block}")));
        }

        // Everything below is created into `sort`, whose Drop destroys whatever exists if a
        // later step fails.
        let mut sort = RadixSort {
            ctx,
            capacity,
            workgroup,
            subgroup,
            subgroup_required: request.is_some(),
            set_layout: vk::DescriptorSetLayout::null(),
            pipeline_layout: vk::PipelineLayout::null(),
            pool: vk::DescriptorPool::null(),
            sets: [vk::DescriptorSet::null(); 2],
            hist: vk::Pipeline::null(),
            scan: vk::Pipeline::null(),
            scatter: vk::Pipeline::null(),
            local: vk::Pipeline::null(),
            ballot: vk::Pipeline::null(),
            copy: vk::Pipeline::null(),
            timestamps: vk::QueryPool::null(),
            buffers: Vec::new(),
        };
        let d = &ctx.device;

        let bindings: Vec<_> = (0..BINDINGS)
            .map(|b| {
                vk::DescriptorSetLayoutBinding::default()
                    .binding(b)
                    .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE)
            })
            .collect();
        sort.set_layout = unsafe { d.create_descriptor_set_layout(&vk::DescriptorSetLayoutCreateInfo::default().bindings(&bindings), None) }
            .vk("vkCreateDescriptorSetLayout")?;
        ctx.name(sort.set_layout, "radix sort set layout");
        let ranges = [vk::PushConstantRange { stage_flags: vk::ShaderStageFlags::COMPUTE, offset: 0, size: PUSH_BYTES }];
        let set_layouts = [sort.set_layout];
        sort.pipeline_layout = unsafe {
            d.create_pipeline_layout(&vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts).push_constant_ranges(&ranges), None)
        }
        .vk("vkCreatePipelineLayout")?;
        ctx.name(sort.pipeline_layout, "radix sort pipeline layout");

        // `compute_pipeline` takes the pair of layouts as a `Layouts`; these are the sort's own
        // (destroyed by the sort, not through `Layouts::destroy`).
        let layouts = Layouts { set: sort.set_layout, pipeline: sort.pipeline_layout };
        let spec = [(0, workgroup)];
        // Each pipeline is also reported to an attached profiler (its shader statistics).
        let make = |name: &str, code: &[u8]| -> Result<vk::Pipeline> {
            let p = compute_pipeline_sized(ctx, &layouts, name, code, &spec, vk::PipelineCache::null(), request)?;
            ctx.pipeline_created(name, code, &spec, layouts.pipeline, request);
            Ok(p)
        };
        sort.hist = make("radix sort histogram", spirv::SORT_HIST)?;
        sort.scan = make("radix sort scan", spirv::SORT_SCAN)?;
        sort.scatter = make("radix sort scatter", spirv::SORT_SCATTER)?;
        sort.local = make("radix sort local", spirv::SORT_LOCAL)?;
        sort.ballot = make("ballot binning", spirv::SORT_BALLOT)?;
        sort.copy = make("radix sort copy", spirv::SORT_COPY)?;

        let usage = vk::BufferUsageFlags::STORAGE_BUFFER | vk::BufferUsageFlags::TRANSFER_SRC | vk::BufferUsageFlags::TRANSFER_DST;
        let pairs = 4 * capacity as u64;
        for (name, size) in [
            ("radix sort keys", pairs),
            ("radix sort values", pairs),
            ("radix sort keys (ping-pong)", pairs),
            ("radix sort values (ping-pong)", pairs),
            ("radix sort histogram", 4 * RADIX as u64 * max_blocks as u64),
            ("radix sort digit totals", 4 * RADIX as u64),
            ("radix sort count", 4),
        ] {
            let buffer = Buffer::new(ctx, name, size, usage, MemoryLocation::GpuOnly)?;
            sort.buffers.push(buffer);
        }

        let sizes = [vk::DescriptorPoolSize { ty: vk::DescriptorType::STORAGE_BUFFER, descriptor_count: 2 * BINDINGS }];
        sort.pool = unsafe { d.create_descriptor_pool(&vk::DescriptorPoolCreateInfo::default().max_sets(2).pool_sizes(&sizes), None) }
            .vk("vkCreateDescriptorPool")?;
        ctx.name(sort.pool, "radix sort descriptor pool");
        let set_layouts = [sort.set_layout, sort.set_layout];
        let sets = unsafe { d.allocate_descriptor_sets(&vk::DescriptorSetAllocateInfo::default().descriptor_pool(sort.pool).set_layouts(&set_layouts)) }
            .vk("vkAllocateDescriptorSets")?;
        sort.sets = [sets[0], sets[1]];
        ctx.name(sort.sets[0], "radix sort set (keys -> ping-pong)");
        ctx.name(sort.sets[1], "radix sort set (ping-pong -> keys)");
        for (s, order) in [[0usize, 1, 2, 3, 4, 5, 6], [2, 3, 0, 1, 4, 5, 6]].iter().enumerate() {
            let infos: Vec<[vk::DescriptorBufferInfo; 1]> = order.iter().map(|&b| [sort.buffers[b].descriptor()]).collect();
            let writes: Vec<vk::WriteDescriptorSet> = infos
                .iter()
                .enumerate()
                .map(|(binding, info)| {
                    vk::WriteDescriptorSet::default()
                        .dst_set(sort.sets[s])
                        .dst_binding(binding as u32)
                        .descriptor_type(vk::DescriptorType::STORAGE_BUFFER)
                        .buffer_info(info)
                })
                .collect();
            unsafe { d.update_descriptor_sets(&writes, &[]) };
        }

        if info.timestamp_valid_bits > 0 {
            let query = vk::QueryPoolCreateInfo::default().query_type(vk::QueryType::TIMESTAMP).query_count(2);
            sort.timestamps = unsafe { d.create_query_pool(&query, None) }.vk("vkCreateQueryPool")?;
            ctx.name(sort.timestamps, "radix sort timestamps");
        }
        log::debug!("radix sort: capacity {capacity}, workgroup {workgroup} (subgroup {subgroup}{}), block {block}",
            match request {
                Some(r) => format!(", required{}", if r.full { ", full subgroups" } else { "" }),
                None => ", the driver's choice".into(),
            });
        Ok(sort)
    }

    /// The buffer of keys to sort (and, after [`RadixSort::record`], the sorted keys).
    pub fn keys(&self) -> &Buffer {
        &self.buffers[0]
    }

    /// The buffer of values to sort alongside the keys.
    pub fn values(&self) -> &Buffer {
        &self.buffers[1]
    }

    /// Most pairs one sort takes.
    pub fn capacity(&self) -> u32 {
        self.capacity
    }

    /// The subgroup size the sort's workgroups are laid out for: the size its pipelines
    /// require where [`RadixSort::subgroup_size_required`], else the device's default.
    pub fn subgroup_size(&self) -> u32 {
        self.subgroup
    }

    /// Whether the sort's pipelines were created with a required subgroup size (and full
    /// subgroups): the device has subgroup size control.
    pub fn subgroup_size_required(&self) -> bool {
        self.subgroup_required
    }

    /// Pairs per block: what [`SortScope::Local`] sorts and [`SortScope::Ballot`] bins together
    /// (workgroup size × 8).
    pub fn block_size(&self) -> u32 {
        self.workgroup * ITEMS
    }

    /// Digit passes a global sort of `key_bits` bits makes (8 bits each).
    pub fn passes(key_bits: u32) -> u32 {
        key_bits.min(32).div_ceil(DIGIT_BITS)
    }

    /// Records the sort of the first `count` pairs of [`RadixSort::keys`] / [`RadixSort::values`]
    /// by their low `key_bits` bits into `cmd`, with the barriers between its own dispatches.
    ///
    /// The caller adds a barrier before (its writes of the buffers → compute-shader reads) and
    /// after (compute-shader writes → its reads). `count` above the capacity is clamped to it
    /// (and logged: use [`RadixSort::sort`] for a checked call); `key_bits` above 32 counts as 32;
    /// `count` 0 or `key_bits` 0 records nothing.
    pub fn record(&self, cmd: vk::CommandBuffer, count: u32, key_bits: u32, scope: SortScope) {
        self.record_from(cmd, count, None, key_bits, scope);
    }

    /// [`RadixSort::record`] for a count that only the GPU knows: the sort takes the first
    /// `min(max_count, n)` pairs, where `n` is the `u32` at byte `offset` of `buffer` when the
    /// sort runs (e.g. a queue counter an earlier pass appended to). Its dispatches are sized for
    /// `max_count`; blocks past `n` return at once, so the cost follows `n`. `buffer` needs
    /// `TRANSFER_SRC` usage, and the caller's barrier before must also make its write of the
    /// count visible to transfer reads.
    pub fn record_counted(&self, cmd: vk::CommandBuffer, max_count: u32, buffer: vk::Buffer, offset: u64, key_bits: u32, scope: SortScope) {
        self.record_from(cmd, max_count, Some((buffer, offset)), key_bits, scope);
    }

    fn record_from(&self, cmd: vk::CommandBuffer, count: u32, count_source: Option<(vk::Buffer, u64)>, key_bits: u32, scope: SortScope) {
        let count = if count > self.capacity {
            log::error!("radix sort of {count} pairs clamped to its capacity {}", self.capacity);
            self.capacity
        } else {
            count
        };
        let key_bits = key_bits.min(32);
        if count == 0 || key_bits == 0 {
            return;
        }
        let ctx = self.ctx;
        let d = &ctx.device;
        let blocks = count.div_ceil(self.block_size());
        // The count the kernels read (glsl/sort_common.glsl's sort_count()). Its write waits for
        // every earlier compute work in the command buffer (an earlier sort still reading the old
        // count: a write-after-read, which the callers' compute-to-compute barriers don't order).
        let count_buffer = self.buffers[6].raw;
        unsafe {
            d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::COMPUTE_SHADER, vk::PipelineStageFlags::TRANSFER, vk::DependencyFlags::empty(), &[], &[], &[]);
            match count_source {
                None => d.cmd_fill_buffer(cmd, count_buffer, 0, 4, count),
                Some((buffer, offset)) => d.cmd_copy_buffer(cmd, buffer, count_buffer, &[vk::BufferCopy { src_offset: offset, dst_offset: 0, size: 4 }]),
            }
            let b = [vk::MemoryBarrier::default().src_access_mask(vk::AccessFlags::TRANSFER_WRITE).dst_access_mask(vk::AccessFlags::SHADER_READ)];
            d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::TRANSFER, vk::PipelineStageFlags::COMPUTE_SHADER, vk::DependencyFlags::empty(), &b, &[], &[]);
        }
        let barrier = || {
            let b = [vk::MemoryBarrier::default()
                .src_access_mask(vk::AccessFlags::SHADER_WRITE)
                .dst_access_mask(vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE)];
            unsafe {
                d.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::COMPUTE_SHADER, vk::PipelineStageFlags::COMPUTE_SHADER,
                    vk::DependencyFlags::empty(), &b, &[], &[]);
            }
        };
        let dispatch = |pipeline: vk::Pipeline, set: vk::DescriptorSet, push: Push, groups: u32| unsafe {
            d.cmd_bind_pipeline(cmd, vk::PipelineBindPoint::COMPUTE, pipeline);
            d.cmd_bind_descriptor_sets(cmd, vk::PipelineBindPoint::COMPUTE, self.pipeline_layout, 0, &[set], &[]);
            d.cmd_push_constants(cmd, self.pipeline_layout, vk::ShaderStageFlags::COMPUTE, 0, bytemuck::bytes_of(&push));
            d.cmd_dispatch(cmd, groups, 1, 1);
        };
        match scope {
            SortScope::Local => {
                ctx.begin_label(cmd, "radix sort (local)");
                dispatch(self.local, self.sets[0], Push { count, shift: 0, bits: key_bits, blocks }, blocks);
                ctx.end_label(cmd);
            }
            SortScope::Ballot => {
                // In place on the caller's buffers, one workgroup per block (sort_ballot.comp).
                ctx.begin_label(cmd, "ballot binning");
                dispatch(self.ballot, self.sets[0], Push { count, shift: 0, bits: key_bits, blocks }, blocks);
                ctx.end_label(cmd);
            }
            SortScope::Global => {
                ctx.begin_label(cmd, "radix sort");
                let passes = Self::passes(key_bits);
                for pass in 0..passes {
                    let shift = pass * DIGIT_BITS;
                    let bits = (key_bits - shift).min(DIGIT_BITS);
                    let push = Push { count, shift, bits, blocks };
                    let set = self.sets[(pass % 2) as usize];
                    if pass > 0 {
                        barrier(); // the previous scatter's output is this pass's input
                    }
                    // One label per digit pass and per kernel: each is a pass scope of its own
                    // (RenderDoc, Nsight, `strahl profile`).
                    ctx.begin_label(cmd, &format!("digit pass {pass} (bits {shift}-{})", shift + bits - 1));
                    let labelled = |name: &str, pipeline: vk::Pipeline, groups: u32| {
                        ctx.begin_label(cmd, name);
                        dispatch(pipeline, set, push, groups);
                        ctx.end_label(cmd);
                    };
                    labelled("histogram", self.hist, blocks);
                    barrier();
                    labelled("scan", self.scan, 1 << bits);
                    barrier();
                    labelled("scatter", self.scatter, blocks);
                    ctx.end_label(cmd);
                }
                if passes % 2 == 1 {
                    barrier();
                    ctx.begin_label(cmd, "copy back");
                    dispatch(self.copy, self.sets[1], Push { count, shift: 0, bits: 0, blocks }, blocks);
                    ctx.end_label(cmd);
                }
                ctx.end_label(cmd);
            }
        }
    }

    fn check(&self, count: usize, key_bits: u32) -> Result<u32> {
        if count > self.capacity as usize {
            return Err(Error::Invalid(format!("radix sort of {count} pairs: the capacity is {}", self.capacity)));
        }
        if key_bits > 32 {
            return Err(Error::Invalid(format!("radix sort by {key_bits} key bits: keys have 32")));
        }
        Ok(count as u32)
    }

    /// Uploads `keys` and `values`, sorts them and downloads the result (for tests and
    /// benchmarks; a renderer records [`RadixSort::record`] into its own command buffers).
    ///
    /// # Errors
    /// [`Error::Invalid`] when the slices differ in length, exceed the capacity or `key_bits`
    /// exceeds 32; Vulkan and allocation errors.
    pub fn sort(&mut self, keys: &[u32], values: &[u32], key_bits: u32, scope: SortScope) -> Result<(Vec<u32>, Vec<u32>)> {
        if keys.len() != values.len() {
            return Err(Error::Invalid(format!("radix sort of {} keys with {} values", keys.len(), values.len())));
        }
        let count = self.check(keys.len(), key_bits)?;
        if count == 0 {
            return Ok((Vec::new(), Vec::new()));
        }
        let ctx = self.ctx;
        self.keys().upload(ctx, bytemuck::cast_slice(keys))?;
        self.values().upload(ctx, bytemuck::cast_slice(values))?;
        ctx.submit_and_wait("radix sort", |cmd| {
            upload_barrier(ctx, cmd);
            self.record(cmd, count, key_bits, scope);
        })?;
        let bytes = 4 * count as u64;
        let keys = bytemuck::pod_collect_to_vec(&self.keys().download(ctx, bytes)?);
        let values = bytemuck::pod_collect_to_vec(&self.values().download(ctx, bytes)?);
        Ok((keys, values))
    }

    /// Sorts `count` pseudo-random pairs (keys masked to `key_bits`) `repeats` times and returns
    /// the median throughput in millions of keys per second, from GPU timestamps around each sort
    /// (`timestampPeriod`, masked by `timestampValidBits`). Each repeat starts from the same
    /// unsorted data, restored by a copy outside the timed range. Without timestamps on the
    /// queue, the host's wall time of each submission is used instead.
    ///
    /// # Errors
    /// [`Error::Invalid`] for `count` of 0 or above the capacity, `key_bits` above 32 or
    /// `repeats` of 0; Vulkan and allocation errors.
    pub fn throughput(&mut self, count: u32, key_bits: u32, scope: SortScope, repeats: u32) -> Result<f64> {
        self.check(count as usize, key_bits)?;
        if count == 0 || repeats == 0 {
            return Err(Error::Invalid("radix sort throughput needs at least one pair and one repeat".into()));
        }
        let ctx = self.ctx;
        let mask = if key_bits >= 32 { u32::MAX } else { (1u32 << key_bits) - 1 };
        // A PCG-style integer hash (O'Neill 2014) of the index: reproducible random keys.
        let hash = |i: u32| {
            let s = i.wrapping_mul(747_796_405).wrapping_add(2_891_336_453);
            let w = ((s >> ((s >> 28) + 4)) ^ s).wrapping_mul(277_803_737);
            (w >> 22) ^ w
        };
        let keys: Vec<u32> = (0..count).map(|i| hash(i) & mask).collect();
        let values: Vec<u32> = (0..count).collect();
        let usage = vk::BufferUsageFlags::TRANSFER_SRC;
        let src_keys = Buffer::with_data(ctx, "radix sort benchmark keys", bytemuck::cast_slice(&keys), usage)?;
        let src_values = match Buffer::with_data(ctx, "radix sort benchmark values", bytemuck::cast_slice(&values), usage) {
            Ok(b) => b,
            Err(e) => {
                src_keys.destroy(ctx);
                return Err(e);
            }
        };
        let result = (|| {
            let mut seconds = Vec::with_capacity(repeats as usize);
            let region = [vk::BufferCopy { src_offset: 0, dst_offset: 0, size: 4 * count as u64 }];
            for _ in 0..repeats {
                let ts = self.timestamps;
                let start = std::time::Instant::now();
                ctx.submit_and_wait("radix sort benchmark", |cmd| unsafe {
                    let d = &ctx.device;
                    d.cmd_copy_buffer(cmd, src_keys.raw, self.keys().raw, &region);
                    d.cmd_copy_buffer(cmd, src_values.raw, self.values().raw, &region);
                    upload_barrier(ctx, cmd);
                    if ts != vk::QueryPool::null() {
                        d.cmd_reset_query_pool(cmd, ts, 0, 2);
                        d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, ts, 0);
                    }
                    self.record(cmd, count, key_bits, scope);
                    if ts != vk::QueryPool::null() {
                        d.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, ts, 1);
                    }
                })?;
                let wall = start.elapsed().as_secs_f64();
                seconds.push(self.gpu_seconds().unwrap_or(wall));
            }
            seconds.sort_by(|a, b| a.total_cmp(b));
            let median = seconds[seconds.len() / 2];
            Ok(count as f64 / median.max(1e-12) * 1e-6)
        })();
        src_keys.destroy(ctx);
        src_values.destroy(ctx);
        result
    }

    /// Seconds between the two timestamps of the last benchmark submission.
    fn gpu_seconds(&self) -> Option<f64> {
        if self.timestamps == vk::QueryPool::null() {
            return None;
        }
        let mut ticks = [0u64; 2];
        unsafe {
            self.ctx.device.get_query_pool_results(self.timestamps, 0, &mut ticks, vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT).ok()?;
        }
        Some(self.ctx.info.timestamp_seconds(ticks[0], ticks[1]))
    }
}

/// Makes transfer writes (uploads, copies) of earlier commands or submissions visible to the
/// sort's shaders.
fn upload_barrier(ctx: &Context, cmd: vk::CommandBuffer) {
    let b = [vk::MemoryBarrier::default()
        .src_access_mask(vk::AccessFlags::TRANSFER_WRITE | vk::AccessFlags::SHADER_WRITE)
        .dst_access_mask(vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE)];
    unsafe {
        ctx.device.cmd_pipeline_barrier(cmd, vk::PipelineStageFlags::TRANSFER | vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::PipelineStageFlags::COMPUTE_SHADER, vk::DependencyFlags::empty(), &b, &[], &[]);
    }
}

impl Drop for RadixSort<'_> {
    fn drop(&mut self) {
        let ctx = self.ctx;
        let d = &ctx.device;
        // Reverse creation order; null handles (a `new` that failed part way) are skipped.
        unsafe {
            if self.timestamps != vk::QueryPool::null() {
                d.destroy_query_pool(self.timestamps, None);
            }
            if self.pool != vk::DescriptorPool::null() {
                // Destroying the pool frees its sets.
                d.destroy_descriptor_pool(self.pool, None);
            }
        }
        for buffer in self.buffers.drain(..).rev() {
            buffer.destroy(ctx);
        }
        unsafe {
            for pipeline in [self.copy, self.ballot, self.local, self.scatter, self.scan, self.hist] {
                if pipeline != vk::Pipeline::null() {
                    d.destroy_pipeline(pipeline, None);
                }
            }
            if self.pipeline_layout != vk::PipelineLayout::null() {
                d.destroy_pipeline_layout(self.pipeline_layout, None);
            }
            if self.set_layout != vk::DescriptorSetLayout::null() {
                d.destroy_descriptor_set_layout(self.set_layout, None);
            }
        }
    }
}
