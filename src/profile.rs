//! Pass profiling (`strahl profile`): GPU time and compute-shader invocations of every labelled
//! pass, shader statistics, a Chrome/Perfetto trace, and the pass in flight on device loss.
//!
//! Every pass strahl records is wrapped in a VK_EXT_debug_utils label ([`Context::begin_label`],
//! [`Context::end_label`]; RenderDoc and Nsight show them). The label is also this module's
//! scope: `Passes`, which every context owns, follows the labels of the command buffer
//! [`Context::submit_and_wait`] is recording, so that a VK_ERROR_DEVICE_LOST becomes
//! [`Error::DeviceLost`] naming the submission and its passes, or, where the driver offers
//! VK_NV_device_diagnostic_checkpoints, the pass the GPU had reached (a checkpoint is set at
//! every label boundary).
//!
//! While a [`Profiler`] is attached, each scope also writes two timestamps (start and end, both
//! at `BOTTOM_OF_PIPE`: written once every earlier command has finished, so a pass's time is
//! its own work, not the tail of the previous one), and a pipeline-statistics query
//! (`COMPUTE_SHADER_INVOCATIONS`) runs over every stretch between two label boundaries. Vulkan
//! forbids two active statistics queries in one command buffer, so nested scopes cannot each
//! have their own; summing a scope's stretches and its children's counts gives every scope its
//! exact inclusive count instead. Results are read back after each submission's fence.
//!
//! Timestamps are masked by `timestampValidBits` and scaled by `timestampPeriod`. GPU and host
//! clocks are not the same clock: each submission's GPU scopes are placed on the trace's time
//! line at the host time of its `vkQueueSubmit` (durations and offsets within a submission are
//! GPU time), which keeps every GPU slice inside the host span of its submission. (A
//! VK_EXT_calibrated_timestamps mapping was tried: on lavapipe 22.3 it put GPU scopes up to
//! 0.5 ms before the host had even recorded them, so it is not used.)

use std::ffi::c_void;
use std::sync::Mutex;
use std::time::Instant;

use ash::vk;

use crate::error::{Error, Result, VkContext};
use crate::gpu::pipeline::SubgroupRequest;
use crate::gpu::Context;

/// Timestamp queries available to one submission (two per scope).
const TIMESTAMP_CAPACITY: u32 = 8192;
/// Statistics queries available to one submission (one per stretch between label boundaries).
const STATISTICS_CAPACITY: u32 = 8192;

/// One label scope begun in the command buffer being recorded.
struct Label {
    name: String,
    parent: Option<usize>,
    /// The first of this scope's two timestamp queries (start, end); `None` when the profiler
    /// is detached or its query pools were full.
    timestamps: Option<u32>,
    /// Statistics queries of the stretches this scope ran as the innermost open scope.
    stretches: Vec<u32>,
}

/// The profiler's query pools and what it has measured so far.
struct Recorder {
    timestamps: vk::QueryPool,
    /// Null where the device has no `pipelineStatisticsQuery`.
    statistics: vk::QueryPool,
    next_timestamp: u32,
    next_statistic: u32,
    /// The statistics query open in the command buffer now.
    active: Option<u32>,
    start: Instant,
    submissions: u32,
    passes: Vec<PassTiming>,
    host: Vec<HostSpan>,
    pipelines: Vec<PipelineStatistics>,
    /// Scopes that got no queries because a submission recorded more than the pools hold.
    untimed: u64,
}

impl Recorder {
    fn destroy(self, ctx: &Context) {
        unsafe {
            ctx.device.destroy_query_pool(self.timestamps, None);
            if self.statistics != vk::QueryPool::null() {
                ctx.device.destroy_query_pool(self.statistics, None);
            }
        }
    }

    fn end_stretch(&mut self, ctx: &Context, cmd: vk::CommandBuffer) {
        if let Some(q) = self.active.take() {
            unsafe { ctx.device.cmd_end_query(cmd, self.statistics, q) };
        }
    }

    /// Opens a statistics query for the scope `label` (the caller reserved room for it).
    fn begin_stretch(&mut self, ctx: &Context, cmd: vk::CommandBuffer, label: &mut Label) {
        if self.statistics == vk::QueryPool::null() {
            return;
        }
        let q = self.next_statistic;
        self.next_statistic += 1;
        unsafe {
            ctx.device.cmd_reset_query_pool(cmd, self.statistics, q, 1);
            ctx.device.cmd_begin_query(cmd, self.statistics, q, vk::QueryControlFlags::empty());
        }
        label.stretches.push(q);
        self.active = Some(q);
    }
}

#[derive(Default)]
struct State {
    /// The command buffer `submit_and_wait` is recording (null: none; labels elsewhere, e.g. in
    /// a host engine's command buffers, are not followed).
    cmd: vk::CommandBuffer,
    submission: String,
    started: Option<Instant>,
    labels: Vec<Label>,
    open: Vec<usize>,
    recorder: Option<Recorder>,
    /// Command buffers of submissions made while another was being recorded (a nested
    /// `submit_and_wait`): not followed, so the outer one's scopes and queries stay intact.
    nested: Vec<vk::CommandBuffer>,
}

/// The label scopes of the submission in progress, and the attached profiler (see the module
/// documentation). Every [`Context`] owns one.
#[derive(Default)]
pub(crate) struct Passes {
    state: Mutex<State>,
}

/// A checkpoint marker: label `i` begun is `2i + 1`, ended `2i + 2` (never 0, a null marker).
fn marker(label: usize, end: bool) -> usize {
    2 * label + 1 + end as usize
}

impl Passes {
    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// `submit_and_wait` starts recording `cmd` for the submission `label`.
    pub(crate) fn start(&self, cmd: vk::CommandBuffer, label: &str) {
        let mut s = self.lock();
        if s.cmd != vk::CommandBuffer::null() {
            s.nested.push(cmd);
            return;
        }
        s.cmd = cmd;
        s.submission = label.to_string();
        s.started = Some(Instant::now());
        s.labels.clear();
        s.open.clear();
        if let Some(r) = &mut s.recorder {
            r.next_timestamp = 0;
            r.next_statistic = 0;
            r.active = None;
        }
    }

    /// A label scope `name` begins on `cmd` ([`Context::begin_label`]).
    pub(crate) fn begin(&self, ctx: &Context, cmd: vk::CommandBuffer, name: &str) {
        let mut guard = self.lock();
        let s = &mut *guard;
        if cmd == vk::CommandBuffer::null() || cmd != s.cmd {
            return;
        }
        let index = s.labels.len();
        let mut label = Label { name: name.to_string(), parent: s.open.last().copied(), timestamps: None, stretches: Vec::new() };
        if let Some(r) = &mut s.recorder {
            // Room for this scope's two timestamps, its first stretch and the parent's stretch
            // that resumes when it ends; without room the parent's stretch simply continues.
            let room = r.next_timestamp + 2 <= TIMESTAMP_CAPACITY
                && (r.statistics == vk::QueryPool::null() || r.next_statistic + 2 <= STATISTICS_CAPACITY);
            if room {
                r.end_stretch(ctx, cmd);
                let q = r.next_timestamp;
                r.next_timestamp += 2;
                unsafe {
                    ctx.device.cmd_reset_query_pool(cmd, r.timestamps, q, 2);
                    ctx.device.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, r.timestamps, q);
                }
                label.timestamps = Some(q);
                r.begin_stretch(ctx, cmd, &mut label);
            } else {
                r.untimed += 1;
            }
        }
        if let Some(c) = &ctx.checkpoints {
            unsafe { c.cmd_set_checkpoint(cmd, marker(index, false) as *const c_void) };
        }
        s.labels.push(label);
        s.open.push(index);
    }

    /// The innermost open scope ends on `cmd` ([`Context::end_label`]).
    pub(crate) fn end(&self, ctx: &Context, cmd: vk::CommandBuffer) {
        let mut guard = self.lock();
        let s = &mut *guard;
        if cmd == vk::CommandBuffer::null() || cmd != s.cmd {
            return;
        }
        let Some(index) = s.open.pop() else { return };
        if let (Some(r), Some(q)) = (&mut s.recorder, s.labels[index].timestamps) {
            r.end_stretch(ctx, cmd);
            unsafe { ctx.device.cmd_write_timestamp(cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, r.timestamps, q + 1) };
            if let Some(&parent) = s.open.last() {
                r.begin_stretch(ctx, cmd, &mut s.labels[parent]);
            }
        }
        if let Some(c) = &ctx.checkpoints {
            unsafe { c.cmd_set_checkpoint(cmd, marker(index, true) as *const c_void) };
        }
    }

    /// Before `vkEndCommandBuffer`: closes scopes a caller left open, so every query it began
    /// is ended and every timestamp written.
    pub(crate) fn finish_recording(&self, ctx: &Context, cmd: vk::CommandBuffer) {
        loop {
            let open = {
                let s = self.lock();
                if s.cmd != cmd {
                    return;
                }
                s.open.last().map(|&i| s.labels[i].name.clone())
            };
            match open {
                Some(name) => {
                    log::warn!("label '{name}' was not closed before the submission ended");
                    self.end(ctx, cmd);
                }
                None => return,
            }
        }
    }

    /// After the fence of a submission made at `submitted`: reads its queries (when profiling)
    /// and forgets its labels.
    pub(crate) fn complete(&self, ctx: &Context, cmd: vk::CommandBuffer, submitted: Instant) -> Result<()> {
        let mut guard = self.lock();
        let s = &mut *guard;
        if let Some(i) = s.nested.iter().position(|&c| c == cmd) {
            s.nested.swap_remove(i);
            return Ok(());
        }
        s.cmd = vk::CommandBuffer::null();
        let labels = std::mem::take(&mut s.labels);
        let (Some(r), Some(started)) = (&mut s.recorder, s.started) else { return Ok(()) };
        let done = Instant::now();
        let origin_host = r.start;
        let us = |t: Instant| t.saturating_duration_since(origin_host).as_secs_f64() * 1e6;
        let submission = r.submissions;
        r.submissions += 1;
        r.host.push(HostSpan {
            name: s.submission.clone(),
            start_us: us(started),
            duration_us: (done - started).as_secs_f64() * 1e6,
            submission: Some(submission),
        });
        if r.next_timestamp == 0 {
            return Ok(());
        }
        let mut ticks = vec![0u64; r.next_timestamp as usize];
        unsafe { ctx.device.get_query_pool_results(r.timestamps, 0, &mut ticks, vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT) }
            .vk("vkGetQueryPoolResults (profile timestamps)")?;
        let mut counts = vec![0u64; r.next_statistic as usize];
        if !counts.is_empty() {
            unsafe { ctx.device.get_query_pool_results(r.statistics, 0, &mut counts, vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT) }
                .vk("vkGetQueryPoolResults (profile pipeline statistics)")?;
        }
        let between = |a: u64, b: u64| ctx.info.timestamp_seconds(a, b) * 1e6;
        // Inclusive invocation counts: a scope's own stretches plus its children's (children
        // come after their parent, so one backward sweep suffices).
        let mut invocations: Vec<u64> = labels.iter().map(|l| l.stretches.iter().map(|&q| counts[q as usize]).sum()).collect();
        for i in (0..labels.len()).rev() {
            if let Some(p) = labels[i].parent {
                invocations[p] += invocations[i];
            }
        }
        let Some(root) = labels.first().and_then(|l| l.timestamps) else { return Ok(()) };
        let origin = ticks[root as usize];
        let placed = us(submitted);
        let mut global = vec![None; labels.len()];
        for (i, l) in labels.iter().enumerate() {
            let Some(q) = l.timestamps else { continue };
            let parent = l.parent.and_then(|p| global[p]);
            let depth = parent.map_or(0, |p: usize| r.passes[p].depth + 1);
            let mut path = vec![l.name.as_str()];
            let mut up = l.parent;
            while let Some(p) = up {
                path.push(&labels[p].name);
                up = labels[p].parent;
            }
            path.reverse();
            let frame = path.iter().rev().find_map(|n| frame_number(n));
            global[i] = Some(r.passes.len());
            r.passes.push(PassTiming {
                name: l.name.clone(),
                path: path.join(" > "),
                parent,
                depth,
                submission,
                frame,
                start_us: placed + between(origin, ticks[q as usize]),
                gpu_us: between(ticks[q as usize], ticks[q as usize + 1]),
                invocations: (r.statistics != vk::QueryPool::null()).then_some(invocations[i]),
            });
        }
        Ok(())
    }

    /// A submission that failed before or while it ran: its labels are forgotten, and a lost
    /// device becomes [`Error::DeviceLost`] naming the pass in flight.
    pub(crate) fn failure(&self, ctx: &Context, cmd: vk::CommandBuffer, what: &'static str, result: vk::Result) -> Error {
        let mut s = self.lock();
        if let Some(i) = s.nested.iter().position(|&c| c == cmd) {
            // A nested submission: its passes were not followed; name the submission alone.
            s.nested.swap_remove(i);
            return if result == vk::Result::ERROR_DEVICE_LOST {
                Error::DeviceLost { pass: "a submission made while another was recorded".into(), detail: String::new() }
            } else {
                Error::Vulkan { what, result }
            };
        }
        s.cmd = vk::CommandBuffer::null();
        let labels = std::mem::take(&mut s.labels);
        if result != vk::Result::ERROR_DEVICE_LOST {
            return Error::Vulkan { what, result };
        }
        let submission = s.submission.clone();
        drop(s);
        // Where the driver keeps checkpoints, the last marker each stage reached.
        let reached: Option<Vec<(vk::PipelineStageFlags, usize)>> = ctx.checkpoints.as_ref().map(|c| unsafe {
            let mut data = vec![vk::CheckpointDataNV::default(); c.get_queue_checkpoint_data_len(ctx.queue)];
            c.get_queue_checkpoint_data(ctx.queue, &mut data);
            data.iter().map(|d| (d.stage, d.p_checkpoint_marker as usize)).collect()
        });
        describe_loss(&labels, &submission, reached.as_deref())
    }

    /// The profiler's hook for every pipeline strahl creates (`Renderer`, `RadixSort`): records
    /// its name and, where the context has VK_KHR_pipeline_executable_properties, compiles the
    /// same SPIR-V and specialization once more with `CAPTURE_STATISTICS` and keeps every
    /// statistic the driver reports. Does nothing while no profiler is attached.
    pub(crate) fn pipeline_created(
        &self, ctx: &Context, name: &str, spirv: &[u8], specialization: &[(u32, u32)], layout: vk::PipelineLayout, subgroup: Option<SubgroupRequest>,
    ) {
        if self.lock().recorder.is_none() {
            return;
        }
        let stats = match &ctx.executable_properties {
            Some(pe) => match capture_statistics(ctx, pe, name, spirv, specialization, layout, subgroup) {
                Ok(e) => Some(e),
                Err(e) => {
                    log::warn!("shader statistics of {name}: {e}");
                    None
                }
            },
            None => None,
        };
        if let Some(r) = &mut self.lock().recorder {
            r.pipelines.push(PipelineStatistics { pipeline: name.to_string(), executables: stats });
        }
    }

    /// Destroys an attached profiler's pools (a context dropped with one still attached).
    pub(crate) fn detach(&self, ctx: &Context) {
        if let Some(r) = self.lock().recorder.take() {
            r.destroy(ctx);
        }
    }
}

/// `Some(n)` for the renderer's frame scope label `frame n`.
fn frame_number(label: &str) -> Option<u32> {
    label.strip_prefix("frame ")?.parse().ok()
}

/// The [`Error::DeviceLost`] for a submission `submission` whose labels were `labels`, with the
/// checkpoints (stage, marker) the driver reports, if it keeps them.
fn describe_loss(labels: &[Label], submission: &str, checkpoints: Option<&[(vk::PipelineStageFlags, usize)]>) -> Error {
    let path = |mut i: usize| {
        let mut names = vec![labels[i].name.as_str()];
        while let Some(p) = labels[i].parent {
            names.push(&labels[p].name);
            i = p;
        }
        names.reverse();
        names.join(" > ")
    };
    let valid = |m: usize| m > 0 && m <= 2 * labels.len();
    if let Some(points) = checkpoints {
        // Markers grow in recording order, so the largest one any stage reached is the furthest
        // the GPU got; the largest at BOTTOM_OF_PIPE is the last it finished.
        let reached = points.iter().map(|p| p.1).filter(|&m| valid(m)).max();
        let finished = points.iter().filter(|p| p.0.contains(vk::PipelineStageFlags::BOTTOM_OF_PIPE)).map(|p| p.1).filter(|&m| valid(m)).max();
        if let Some(m) = reached {
            let label = (m - 1) / 2;
            // A begin marker: that pass was running; an end marker: its enclosing pass was.
            let pass = if m % 2 == 1 { path(label) } else { labels[label].parent.map_or(submission.to_string(), path) };
            let done = finished
                .map(|f| format!("; the last boundary it finished: '{}' {}", path((f - 1) / 2), if f % 2 == 1 { "began" } else { "ended" }))
                .unwrap_or_default();
            return Error::DeviceLost { pass, detail: format!(" (VK_NV_device_diagnostic_checkpoints{done})") };
        }
    }
    let detail = if labels.len() > 1 {
        let n = labels.len() - 1;
        format!(" ({n} passes recorded in it, from '{}' to '{}'; the driver reports no checkpoints, so it could be any of them)", path(1), path(n))
    } else {
        String::new()
    };
    Error::DeviceLost { pass: submission.to_string(), detail }
}

fn c_text(chars: &[std::ffi::c_char]) -> String {
    // Vulkan's fixed-size description strings end at a NUL within the array.
    let bytes: Vec<u8> = chars.iter().take_while(|&&c| c != 0).map(|&c| c as u8).collect();
    String::from_utf8_lossy(&bytes).into_owned()
}

fn capture_statistics(
    ctx: &Context, pe: &ash::khr::pipeline_executable_properties::Device, name: &str, spirv: &[u8], specialization: &[(u32, u32)],
    layout: vk::PipelineLayout, subgroup: Option<SubgroupRequest>,
) -> Result<Vec<ExecutableStatistics>> {
    // The same SPIR-V, specialization and required subgroup size as the real pipeline, so the
    // statistics are of the same code.
    let pipeline = crate::gpu::pipeline::create_compute_pipeline(
        ctx, layout, &format!("{name} (statistics capture)"), spirv, specialization, vk::PipelineCache::null(), subgroup,
        vk::PipelineCreateFlags::CAPTURE_STATISTICS_KHR,
    )?;
    let result = (|| {
        let executables = unsafe { pe.get_pipeline_executable_properties(&vk::PipelineInfoKHR::default().pipeline(pipeline)) }
            .vk("vkGetPipelineExecutablePropertiesKHR")?;
        let mut out = Vec::new();
        for (index, e) in executables.iter().enumerate() {
            let info = vk::PipelineExecutableInfoKHR::default().pipeline(pipeline).executable_index(index as u32);
            let stats = unsafe { pe.get_pipeline_executable_statistics(&info) }.vk("vkGetPipelineExecutableStatisticsKHR")?;
            let statistics = stats
                .iter()
                .map(|s| Statistic {
                    name: c_text(&s.name),
                    description: c_text(&s.description),
                    value: unsafe {
                        match s.format {
                            vk::PipelineExecutableStatisticFormatKHR::BOOL32 => StatisticValue::Bool(s.value.b32 != 0),
                            vk::PipelineExecutableStatisticFormatKHR::INT64 => StatisticValue::Int(s.value.i64),
                            vk::PipelineExecutableStatisticFormatKHR::UINT64 => StatisticValue::Uint(s.value.u64),
                            _ => StatisticValue::Float(s.value.f64),
                        }
                    },
                })
                .collect();
            out.push(ExecutableStatistics { name: c_text(&e.name), description: c_text(&e.description), subgroup_size: e.subgroup_size, statistics });
        }
        Ok(out)
    })();
    unsafe { ctx.device.destroy_pipeline(pipeline, None) };
    result
}

/// One label scope's GPU time, as recorded by a [`Profiler`].
#[derive(Clone, Debug)]
pub struct PassTiming {
    /// The label, e.g. `render` or `frame 3`.
    pub name: String,
    /// The labels from the submission down to this one, joined by ` > `.
    pub path: String,
    /// Index (in [`Profile::passes`]) of the enclosing scope; `None` for a submission.
    pub parent: Option<usize>,
    /// 0 for a submission's own scope, 1 for a pass in it, and so on.
    pub depth: u32,
    /// Which submission (0, 1, ...) of the profile it ran in.
    pub submission: u32,
    /// The frame, for a scope inside the renderer's `frame N` scope (or that scope itself).
    pub frame: Option<u32>,
    /// Start on the profile's time line, µs since [`Profiler::attach`] (see the module
    /// documentation for how GPU time is placed on it).
    pub start_us: f64,
    /// GPU time between the scope's two timestamps, µs.
    pub gpu_us: f64,
    /// Compute-shader invocations the scope launched, nested scopes included (`None` without
    /// `pipelineStatisticsQuery`).
    pub invocations: Option<u64>,
}

/// A stretch of host time on the profile's time line.
#[derive(Clone, Debug)]
pub struct HostSpan {
    pub name: String,
    pub start_us: f64,
    pub duration_us: f64,
    /// For the span of a submission (recording to fence), which one.
    pub submission: Option<u32>,
}

/// A pipeline compiled while profiling, with the driver's statistics where it reports them.
#[derive(Clone, Debug)]
pub struct PipelineStatistics {
    /// The pipeline's name (as given to `ctx.name`).
    pub pipeline: String,
    /// Per executable (shader stage or driver-internal part), every statistic;
    /// `None` without VK_KHR_pipeline_executable_properties.
    pub executables: Option<Vec<ExecutableStatistics>>,
}

#[derive(Clone, Debug)]
pub struct ExecutableStatistics {
    pub name: String,
    pub description: String,
    pub subgroup_size: u32,
    pub statistics: Vec<Statistic>,
}

#[derive(Clone, Debug)]
pub struct Statistic {
    pub name: String,
    pub description: String,
    pub value: StatisticValue,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StatisticValue {
    Bool(bool),
    Int(i64),
    Uint(u64),
    Float(f64),
}

impl std::fmt::Display for StatisticValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StatisticValue::Bool(b) => write!(f, "{b}"),
            StatisticValue::Int(v) => write!(f, "{v}"),
            StatisticValue::Uint(v) => write!(f, "{v}"),
            StatisticValue::Float(v) => write!(f, "{v}"),
        }
    }
}

/// Attaches pass profiling to a context: while it lives, every labelled pass strahl submits on
/// `ctx` is timed and its compute-shader invocations counted. [`Profiler::finish`] returns what
/// was measured; dropping it unfinished just detaches.
pub struct Profiler<'c> {
    ctx: &'c Context,
    start: Instant,
}

impl<'c> Profiler<'c> {
    /// # Errors
    /// [`Error::NoDevice`] when the compute queue has no timestamps; [`Error::Invalid`] when a
    /// profiler is already attached to `ctx`; Vulkan errors creating the query pools.
    pub fn attach(ctx: &'c Context) -> Result<Profiler<'c>> {
        if ctx.info.timestamp_valid_bits == 0 {
            return Err(Error::NoDevice(format!("{} has no timestamp queries on its compute queue, which profiling needs", ctx.info.name)));
        }
        let d = &ctx.device;
        let info = vk::QueryPoolCreateInfo::default().query_type(vk::QueryType::TIMESTAMP).query_count(TIMESTAMP_CAPACITY);
        let timestamps = unsafe { d.create_query_pool(&info, None) }.vk("vkCreateQueryPool")?;
        ctx.name(timestamps, "strahl profile timestamps");
        let mut statistics = vk::QueryPool::null();
        if ctx.pipeline_statistics_enabled() {
            let info = vk::QueryPoolCreateInfo::default()
                .query_type(vk::QueryType::PIPELINE_STATISTICS)
                .query_count(STATISTICS_CAPACITY)
                .pipeline_statistics(vk::QueryPipelineStatisticFlags::COMPUTE_SHADER_INVOCATIONS);
            match unsafe { d.create_query_pool(&info, None) } {
                Ok(p) => statistics = p,
                Err(e) => {
                    unsafe { d.destroy_query_pool(timestamps, None) };
                    return Err(Error::Vulkan { what: "vkCreateQueryPool (pipeline statistics)", result: e });
                }
            }
            ctx.name(statistics, "strahl profile pipeline statistics");
        }
        let start = Instant::now();
        let recorder = Recorder {
            timestamps,
            statistics,
            next_timestamp: 0,
            next_statistic: 0,
            active: None,
            start,
            submissions: 0,
            passes: Vec::new(),
            host: Vec::new(),
            pipelines: Vec::new(),
            untimed: 0,
        };
        let mut s = ctx.passes.lock();
        if s.recorder.is_some() {
            drop(s);
            recorder.destroy(ctx);
            return Err(Error::Invalid("a profiler is already attached to this context".into()));
        }
        s.recorder = Some(recorder);
        Ok(Profiler { ctx, start })
    }

    /// µs since [`Profiler::attach`] (the profile's time line).
    pub fn now_us(&self) -> f64 {
        self.start.elapsed().as_secs_f64() * 1e6
    }

    /// Adds a host span (e.g. the CPU work of a command) to the profile.
    pub fn host_span(&self, name: &str, start_us: f64, end_us: f64) {
        if let Some(r) = &mut self.ctx.passes.lock().recorder {
            r.host.push(HostSpan { name: name.to_string(), start_us, duration_us: (end_us - start_us).max(0.0), submission: None });
        }
    }

    /// Detaches and returns everything measured.
    pub fn finish(self) -> Profile {
        let recorder = self.ctx.passes.lock().recorder.take();
        let info = &self.ctx.info;
        let mut profile = Profile {
            device: info.name.clone(),
            driver: info.driver.clone(),
            timestamp_period_ns: info.timestamp_period_ns,
            timestamp_valid_bits: info.timestamp_valid_bits,
            pipeline_statistics: false,
            executable_properties: self.ctx.executable_properties.is_some(),
            submissions: 0,
            untimed: 0,
            passes: Vec::new(),
            host: Vec::new(),
            pipelines: Vec::new(),
        };
        if let Some(mut r) = recorder {
            profile.pipeline_statistics = r.statistics != vk::QueryPool::null();
            profile.submissions = r.submissions;
            profile.untimed = r.untimed;
            profile.passes = std::mem::take(&mut r.passes);
            profile.host = std::mem::take(&mut r.host);
            profile.host.sort_by(|a, b| a.start_us.total_cmp(&b.start_us));
            profile.pipelines = std::mem::take(&mut r.pipelines);
            r.destroy(self.ctx);
        }
        profile
    }
}

impl Drop for Profiler<'_> {
    fn drop(&mut self) {
        // After `finish` the recorder is gone and this does nothing.
        self.ctx.passes.detach(self.ctx);
    }
}

/// What a [`Profiler`] measured.
#[derive(Clone, Debug)]
pub struct Profile {
    pub device: String,
    pub driver: String,
    pub timestamp_period_ns: f32,
    pub timestamp_valid_bits: u32,
    /// Whether invocation counts were recorded (`pipelineStatisticsQuery`).
    pub pipeline_statistics: bool,
    /// Whether the context had VK_KHR_pipeline_executable_properties (shader statistics).
    pub executable_properties: bool,
    pub submissions: u32,
    /// Scopes left untimed because one submission recorded more than the query pools hold.
    pub untimed: u64,
    /// Every timed scope, in submission and recording order (a parent before its children).
    pub passes: Vec<PassTiming>,
    /// Host spans, by start.
    pub host: Vec<HostSpan>,
    /// Every pipeline created while profiling, in creation order.
    pub pipelines: Vec<PipelineStatistics>,
}

/// Passes aggregated over frames and submissions ([`Profile::summary`]).
#[derive(Clone, Debug)]
pub struct PassSummary {
    /// The path with `frame N` written `frame *`.
    pub path: String,
    pub name: String,
    pub depth: u32,
    pub calls: u64,
    pub gpu_us: f64,
    pub min_us: f64,
    pub max_us: f64,
    pub invocations: Option<u64>,
}

impl Profile {
    /// GPU time of all submissions, µs (the sum of their top-level scopes).
    pub fn gpu_us(&self) -> f64 {
        self.passes.iter().filter(|p| p.parent.is_none()).map(|p| p.gpu_us).sum()
    }

    /// Scopes with the same path (frames folded together), in order of first appearance.
    pub fn summary(&self) -> Vec<PassSummary> {
        let mut out: Vec<PassSummary> = Vec::new();
        let mut index = std::collections::HashMap::new();
        for p in &self.passes {
            let path = p.path.split(" > ").map(|n| if frame_number(n).is_some() { "frame *" } else { n }).collect::<Vec<_>>().join(" > ");
            let i = *index.entry(path.clone()).or_insert_with(|| {
                out.push(PassSummary { path, name: if frame_number(&p.name).is_some() { "frame *".into() } else { p.name.clone() }, depth: p.depth, calls: 0, gpu_us: 0.0, min_us: f64::INFINITY, max_us: 0.0, invocations: p.invocations.map(|_| 0) });
                out.len() - 1
            });
            let s = &mut out[i];
            s.calls += 1;
            s.gpu_us += p.gpu_us;
            s.min_us = s.min_us.min(p.gpu_us);
            s.max_us = s.max_us.max(p.gpu_us);
            if let (Some(a), Some(b)) = (&mut s.invocations, p.invocations) {
                *a += b;
            }
        }
        // Children listed right after their parents: order by path prefix of first appearance.
        let mut ordered = Vec::with_capacity(out.len());
        fn place(all: &[PassSummary], parent: &str, depth: u32, ordered: &mut Vec<PassSummary>) {
            for s in all.iter().filter(|s| s.depth == depth && (depth == 0 || s.path.strip_prefix(parent).is_some_and(|r| r.starts_with(" > ") && !r[3..].contains(" > ")))) {
                ordered.push(s.clone());
                place(all, &s.path, depth + 1, ordered);
            }
        }
        place(&out, "", 0, &mut ordered);
        ordered
    }

    /// The summary as a Markdown table: pass, calls, GPU ms (total, mean, min, max), share of
    /// the profile's GPU time, invocations.
    pub fn markdown_table(&self) -> String {
        let total = self.gpu_us().max(1e-9);
        let mut md = String::from("| pass | calls | GPU ms | mean µs | min µs | max µs | % of GPU time | invocations |\n|---|---:|---:|---:|---:|---:|---:|---:|\n");
        for s in self.summary() {
            // Markdown tables drop leading spaces: nesting shows as one "· " per level.
            let indent = "· ".repeat(s.depth as usize);
            let inv = s.invocations.map_or("-".to_string(), |v| v.to_string());
            md += &format!(
                "| {indent}{} | {} | {:.3} | {:.1} | {:.1} | {:.1} | {:.1} | {inv} |\n",
                s.name, s.calls, s.gpu_us * 1e-3, s.gpu_us / s.calls as f64, s.min_us, s.max_us, 100.0 * s.gpu_us / total
            );
        }
        md
    }

    /// The shader statistics, one Markdown table per pipeline, or one line saying why there
    /// are none.
    pub fn shader_statistics_markdown(&self) -> String {
        if !self.executable_properties {
            return format!("{} does not offer VK_KHR_pipeline_executable_properties: no shader statistics (registers, spills, instruction counts) from this driver.\n", self.device);
        }
        let mut md = String::new();
        for p in &self.pipelines {
            md += &format!("**{}**\n\n", p.pipeline);
            match &p.executables {
                Some(executables) => {
                    for e in executables {
                        md += &format!("{} ({}, subgroup size {}):\n\n| statistic | value | description |\n|---|---:|---|\n", e.name, e.description, e.subgroup_size);
                        for s in &e.statistics {
                            md += &format!("| {} | {} | {} |\n", s.name, s.value, s.description);
                        }
                        md += "\n";
                    }
                }
                None => md += "statistics could not be captured (see the log)\n\n",
            }
        }
        md
    }

    /// The Chrome trace event format ("JSON Object Format": a `traceEvents` array of complete
    /// `"ph": "X"` events, µs) that chrome://tracing and ui.perfetto.dev open. Process 1 is the
    /// GPU's compute queue (pass scopes, nested), process 0 the host (one span per submission
    /// plus the spans added with [`Profiler::host_span`]). `other` goes into `otherData`.
    pub fn trace_json(&self, other: serde_json::Value) -> serde_json::Value {
        use serde_json::json;
        // ns resolution; an end is rounded as an end (not start + rounded duration), so a scope
        // nested in another stays nested after rounding.
        let round = |us: f64| (us * 1e3).round() / 1e3;
        let span = |start: f64, duration: f64| (round(start), round(start + duration) - round(start));
        let mut events = vec![
            json!({"name": "process_name", "ph": "M", "pid": 0, "tid": 0, "args": {"name": "host"}}),
            json!({"name": "thread_name", "ph": "M", "pid": 0, "tid": 0, "args": {"name": "strahl"}}),
            json!({"name": "process_name", "ph": "M", "pid": 1, "tid": 0, "args": {"name": format!("GPU: {}", self.device)}}),
            json!({"name": "thread_name", "ph": "M", "pid": 1, "tid": 1, "args": {"name": "compute queue"}}),
        ];
        for h in &self.host {
            let mut args = json!({});
            if let Some(s) = h.submission {
                args["submission"] = json!(s);
            }
            let (ts, dur) = span(h.start_us, h.duration_us);
            events.push(json!({"name": h.name, "cat": "host", "ph": "X", "ts": ts, "dur": dur, "pid": 0, "tid": 0, "args": args}));
        }
        for (i, p) in self.passes.iter().enumerate() {
            let mut args = json!({"index": i, "path": p.path, "submission": p.submission, "depth": p.depth});
            if let Some(parent) = p.parent {
                args["parent"] = json!(parent);
            }
            if let Some(f) = p.frame {
                args["frame"] = json!(f);
            }
            if let Some(n) = p.invocations {
                args["compute_shader_invocations"] = json!(n);
            }
            let (ts, dur) = span(p.start_us, p.gpu_us);
            events.push(json!({"name": p.name, "cat": "gpu", "ph": "X", "ts": ts, "dur": dur, "pid": 1, "tid": 1, "args": args}));
        }
        json!({"traceEvents": events, "displayTimeUnit": "ms", "otherData": other})
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `render frames > frame 0 > render`, `... > assignment sort`, `render frames > frame 1 > render`.
    fn labels() -> Vec<Label> {
        let l = |name: &str, parent: Option<usize>| Label { name: name.into(), parent, timestamps: None, stretches: vec![] };
        vec![l("render frames", None), l("frame 0", Some(0)), l("render", Some(1)), l("assignment sort", Some(1)), l("frame 1", Some(0)), l("render", Some(4))]
    }

    #[test]
    fn device_loss_without_checkpoints_names_the_submission_and_its_passes() {
        let e = describe_loss(&labels(), "render frames", None);
        let text = e.to_string();
        assert!(matches!(&e, Error::DeviceLost { pass, .. } if pass == "render frames"), "{text}");
        assert!(text.contains("5 passes") && text.contains("from 'render frames > frame 0' to") && text.contains("'render frames > frame 1 > render'"), "{text}");
        assert!(!text.contains('\n'));
    }

    #[test]
    fn device_loss_with_checkpoints_names_the_pass_reached() {
        let top = vk::PipelineStageFlags::TOP_OF_PIPE;
        let bottom = vk::PipelineStageFlags::BOTTOM_OF_PIPE;
        // The GPU began frame 1's render (label 5) and had finished frame 0's sort (label 3).
        let e = describe_loss(&labels(), "render frames", Some(&[(top, marker(5, false)), (bottom, marker(3, true))]));
        let text = e.to_string();
        assert!(matches!(&e, Error::DeviceLost { pass, .. } if pass == "render frames > frame 1 > render"), "{text}");
        assert!(text.contains("'render frames > frame 0 > assignment sort' ended"), "{text}");
        // Reached only the end of frame 0's render: frame 0 itself was in flight.
        let e = describe_loss(&labels(), "render frames", Some(&[(top, marker(2, true))]));
        assert!(matches!(&e, Error::DeviceLost { pass, .. } if pass == "render frames > frame 0"), "{e}");
        // Markers that aren't this submission's are ignored.
        let e = describe_loss(&labels(), "render frames", Some(&[(top, 999)]));
        assert!(matches!(&e, Error::DeviceLost { pass, .. } if pass == "render frames"), "{e}");
    }

    #[test]
    fn frame_labels_parse() {
        assert_eq!(frame_number("frame 12"), Some(12));
        assert_eq!(frame_number("frame x"), None);
        assert_eq!(frame_number("render"), None);
    }
}
