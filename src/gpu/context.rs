//! The Vulkan context: instance, device, one compute queue and a gpu-allocator `Allocator`.
//!
//! [`Context::new`] creates all of it headless (no surface); [`Context::with_extensions`] adds
//! instance and device extensions (the viewer's surface and swapchain). Everything strahl creates
//! is named through VK_EXT_debug_utils when present and destroyed in reverse order by `Drop`.
//! [`Context::from_raw`] runs strahl on a host engine's instance, device, queue and (optionally)
//! allocator instead: ownership flags then keep `Drop` from destroying what strahl did not create.

use std::ffi::{c_void, CStr, CString};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};

use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};

use crate::error::{Error, Result, VkContext};

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

/// How to create a [`Context`].
#[derive(Clone, Debug, Default)]
pub struct ContextOptions {
    /// Index into [`list_devices`]; `None` picks the first discrete GPU, else the first device.
    pub device_index: Option<usize>,
    /// Enable the Khronos validation layer (also enabled by `STRAHL_VALIDATION=1`).
    pub validation: bool,
}

/// Extra extensions for a context strahl creates (e.g. a window's surface and swapchain).
///
/// Both lists are additive: strahl's own instance extensions (debug utils, portability
/// enumeration, when present) are always enabled too. A missing extension is an error.
#[derive(Clone, Debug, Default)]
pub struct ContextExtensions {
    /// Instance extensions, e.g. what `ash_window::enumerate_required_extensions` returns.
    pub instance: Vec<&'static CStr>,
    /// Device extensions, e.g. `ash::khr::swapchain::NAME`.
    pub device: Vec<&'static CStr>,
}

/// Optional capabilities a caller of [`Context::with_features`] asks for; all off by default, so
/// ordinary runs create exactly the device they did before.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ContextFeatures {
    /// The driver's ray tracing (only `strahl bench --trace --backend rtpipeline|both` asks,
    /// for `crate::rtpipeline`): VK_KHR_acceleration_structure, VK_KHR_ray_tracing_pipeline and
    /// VK_KHR_deferred_host_operations with the `accelerationStructure`, `rayTracingPipeline`
    /// and (Vulkan 1.2) `bufferDeviceAddress` features, and an allocator that allocates memory
    /// with device addresses. Enabled only where the device offers all of it; otherwise the
    /// context is created without it and [`Context::ray_tracing`] says what was missing.
    pub ray_tracing: bool,
}

/// Whether a context has the driver's ray tracing enabled ([`ContextFeatures::ray_tracing`]).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum RayTracing {
    /// Not asked for (every context but `strahl bench --backend rtpipeline|both`'s).
    #[default]
    NotRequested,
    /// Asked for, but the device lacks these extensions or features (named as Vulkan names them).
    Missing(Vec<String>),
    /// Enabled: the extensions, their features, `bufferDeviceAddress`, and device-address memory.
    Enabled,
}

/// The extensions and features the driver's ray tracing needs that `pd` lacks (none: all there).
fn ray_tracing_missing(instance: &ash::Instance, pd: vk::PhysicalDevice, available: &[vk::ExtensionProperties]) -> Vec<String> {
    let offered = |name: &CStr| available.iter().any(|e| e.extension_name_as_c_str() == Ok(name));
    let extensions = [ash::khr::ray_tracing_pipeline::NAME, ash::khr::acceleration_structure::NAME, ash::khr::deferred_host_operations::NAME];
    let mut missing: Vec<String> = extensions.iter().filter(|n| !offered(n)).map(|n| n.to_string_lossy().into_owned()).collect();
    let mut f12 = vk::PhysicalDeviceVulkan12Features::default();
    let mut accel = vk::PhysicalDeviceAccelerationStructureFeaturesKHR::default();
    let mut rt = vk::PhysicalDeviceRayTracingPipelineFeaturesKHR::default();
    let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut f12);
    // An extension's feature struct may be chained only where the device offers the extension.
    let chain = missing.is_empty();
    if chain {
        f2 = f2.push_next(&mut accel).push_next(&mut rt);
    }
    // SAFETY: plain queries on a physical device of this instance.
    unsafe { instance.get_physical_device_features2(pd, &mut f2) };
    if f12.buffer_device_address != vk::TRUE {
        missing.push("bufferDeviceAddress".into());
    }
    if chain && accel.acceleration_structure != vk::TRUE {
        missing.push("accelerationStructure".into());
    }
    if chain && rt.ray_tracing_pipeline != vk::TRUE {
        missing.push("rayTracingPipeline".into());
    }
    missing
}

/// A host engine's Vulkan objects, handed to [`Context::from_raw`].
///
/// strahl keeps clones of the handles and never destroys any of them: the host destroys its
/// device and instance after dropping the [`Context`] (and every `Renderer` on it).
pub struct RawContext {
    /// The host's loader entry. strahl keeps a clone, which keeps libvulkan loaded.
    pub entry: ash::Entry,
    /// The host's instance (Vulkan 1.2 or newer).
    pub instance: ash::Instance,
    /// The physical device `device` was created on.
    pub physical_device: vk::PhysicalDevice,
    /// The host's device, created with at least [`crate::embed::required_features`] enabled.
    pub device: ash::Device,
    /// The features the host enabled on `device` (at least the required ones). strahl uses the
    /// optional ones only when they are set here, e.g. f64 fallbacks only with `shader_float64`,
    /// required subgroup sizes only with `subgroup_size_control`.
    pub features: crate::embed::DeviceFeatures,
    /// A queue family of `device` with compute support.
    pub queue_family: u32,
    /// A queue of `queue_family` that strahl submits its uploads to, and that the host submits
    /// command buffers recorded by `Renderer::record` to.
    pub queue: vk::Queue,
    /// The host's allocator, shared: strahl allocates its buffers from it and frees them before
    /// the context drops, but never drops the allocator itself. `None`: strahl creates and owns
    /// an allocator of its own on the host's device.
    pub allocator: Option<Arc<Mutex<Allocator>>>,
    /// Whether the host enabled `VK_EXT_debug_utils` on `instance`. strahl then names its
    /// objects and labels its passes.
    pub debug_utils: bool,
    /// Whether the host enabled the Khronos validation layer; with `debug_utils`, strahl then
    /// registers a messenger of its own that counts messages ([`Context::validation_counter`]).
    pub validation: bool,
}

/// What strahl needs to know about the chosen physical device.
#[derive(Clone, Debug)]
pub struct DeviceInfo {
    /// `deviceName`.
    pub name: String,
    /// Discrete, integrated, CPU, ...
    pub device_type: vk::PhysicalDeviceType,
    /// The Vulkan version the device supports.
    pub api_version: u32,
    /// Driver name and version.
    pub driver: String,
    /// Default subgroup size.
    pub subgroup_size: u32,
    /// Subgroup operations compute shaders may use (0 where the device offers none to compute).
    pub subgroup_operations: vk::SubgroupFeatureFlags,
    /// VK_EXT_subgroup_size_control (core in Vulkan 1.3): the subgroup sizes a pipeline may
    /// require; `None` where the device does not offer the extension.
    pub subgroup_size_control: Option<SubgroupSizeControl>,
    /// `maxUniformBufferRange`, bytes.
    pub max_uniform_range: u32,
    /// `maxStorageBufferRange`, bytes.
    pub max_storage_range: u32,
    /// `maxComputeSharedMemorySize`, bytes.
    pub max_shared_memory: u32,
    /// `maxComputeWorkGroupInvocations`.
    pub max_workgroup_invocations: u32,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period_ns: f32,
    /// Valid bits of the compute queue's timestamps (0: no timestamps).
    pub timestamp_valid_bits: u32,
    /// `shaderFloat64`: supported (strahl's own device) or enabled (`Context::from_raw`).
    pub shader_float64: bool,
    /// VK_KHR_shader_clock's `shaderSubgroupClock`: supported (strahl's own device, which then
    /// enables it) or enabled (`Context::from_raw`). The divergence counters then also count
    /// clock ticks per ray.
    pub shader_subgroup_clock: bool,
    /// Loop iterations the driver allows one shader invocation before it ends the loop by
    /// force: llvmpipe/lavapipe stops after 65535 iterations shared by all loops of a shader
    /// (`LP_MAX_TGSI_LOOP_ITERATIONS` in Mesa's gallivm). `None`: no such limit known.
    pub loop_iteration_limit: Option<u64>,
    /// The largest device-local memory heap, bytes.
    pub device_local_bytes: u64,
    /// GPU seconds of untimed work recorded before a short timed dispatch, so that it runs at
    /// the clock a sustained load gets ([`time_at_sustained_clock`]): 0.05 on a GPU, 0 on a CPU
    /// device, which has no such governor. On the H100, between the trace bench's millisecond
    /// submissions the SM clock fell from 1980 to 345 MHz (`nvidia-smi`, once a second) and the
    /// measured throughput with it, by up to 5.5× (docs/results/clocks-h100). A field, so that a
    /// host (or a test on lavapipe) can set its own.
    pub clock_lead_seconds: f64,
}

/// What VK_EXT_subgroup_size_control offers on a device (`VkPhysicalDeviceSubgroupSizeControl
/// Properties` and `...Features`). strahl requires a subgroup size for its render and sort
/// pipelines where it can (`crate::gpu::pipeline::subgroup_request`), so that the size the
/// kernels run with is known rather than the driver's choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SubgroupSizeControl {
    /// `minSubgroupSize`: the smallest size a pipeline may require.
    pub min_size: u32,
    /// `maxSubgroupSize`: the largest.
    pub max_size: u32,
    /// `maxComputeWorkgroupSubgroups`: a compute workgroup with a required size may have at
    /// most this many subgroups.
    pub max_compute_workgroup_subgroups: u32,
    /// `requiredSubgroupSizeStages`: the stages a size may be required for.
    pub required_size_stages: vk::ShaderStageFlags,
    /// The `subgroupSizeControl` feature: supported ([`list_devices`]) or enabled (a context).
    pub size_control: bool,
    /// The `computeFullSubgroups` feature (REQUIRE_FULL_SUBGROUPS): supported or enabled, as above.
    pub full_subgroups: bool,
}

impl SubgroupSizeControl {
    /// Whether compute pipelines may require a subgroup size (the feature, and compute among
    /// `requiredSubgroupSizeStages`).
    pub fn compute(&self) -> bool {
        self.size_control && self.required_size_stages.contains(vk::ShaderStageFlags::COMPUTE)
    }
}

impl DeviceInfo {
    /// Seconds between two timestamps of the compute queue: both masked to
    /// `timestampValidBits` (the width of the queue's counter, Vulkan spec "Timestamp
    /// Queries") and subtracted modulo 2^bits, so a counter that wrapped between them still
    /// gives the interval; scaled by `timestampPeriod`.
    pub fn timestamp_seconds(&self, start: u64, end: u64) -> f64 {
        timestamp_ticks(start, end, self.timestamp_valid_bits) as f64 * self.timestamp_period_ns as f64 * 1e-9
    }
}

/// The untimed load before the first timed dispatch, in multiples of the lead before each:
/// the H100's governor took about a second of sustained load to climb back to 1980 MHz.
pub const CLOCK_RAMP: f64 = 20.0;

/// Times `repeats` dispatches with `time(n)`, which records `n` untimed dispatches and then
/// the timed one in one command buffer and returns the timed one's GPU seconds. With a clock
/// lead of `lead` seconds (`DeviceInfo::clock_lead_seconds`; 0: none), a ramp of such
/// submissions ([`CLOCK_RAMP`] leads) comes first and every timed dispatch follows a lead's
/// worth of untimed ones, counted by the fastest dispatch seen so far.
pub fn time_at_sustained_clock(lead: f64, repeats: u32, mut time: impl FnMut(u32) -> crate::Result<f64>) -> crate::Result<Vec<f64>> {
    let mut estimate = if lead > 0.0 { time(0)? } else { 0.0 };
    let dispatches = |estimate: f64| if estimate > 0.0 { (lead / estimate).ceil().min(100_000.0) as u32 } else { 0 };
    if estimate > 0.0 {
        let mut ramped = 0.0;
        for _ in 0..1000 {
            if ramped >= CLOCK_RAMP * lead {
                break;
            }
            let n = dispatches(estimate);
            let t = time(n)?;
            ramped += (n + 1) as f64 * t;
            estimate = estimate.min(t);
        }
    }
    (0..repeats)
        .map(|_| {
            let t = time(dispatches(estimate))?;
            estimate = estimate.min(t);
            Ok(t)
        })
        .collect()
}

/// Ticks from `start` to `end` of a counter with `bits` valid bits.
fn timestamp_ticks(start: u64, end: u64, bits: u32) -> u64 {
    let mask = if bits >= 64 { u64::MAX } else { (1u64 << bits) - 1 };
    (end & mask).wrapping_sub(start & mask) & mask
}

#[cfg(test)]
mod timestamp_tests {
    use super::timestamp_ticks;

    #[test]
    fn ticks_ignore_undefined_high_bits_and_survive_a_wrap() {
        assert_eq!(timestamp_ticks(100, 350, 64), 250);
        // 36 valid bits: whatever lies above them is masked off.
        assert_eq!(timestamp_ticks(0xABC0_0000_0010, 0x1230_0000_0020, 36), 0x10);
        // The counter wrapped between the two reads.
        assert_eq!(timestamp_ticks((1 << 36) - 5, 7, 36), 12);
        assert_eq!(timestamp_ticks(u64::MAX - 1, 3, 64), 5);
    }
}

#[cfg(test)]
mod clock_tests {
    use super::{time_at_sustained_clock, CLOCK_RAMP};

    /// A governor like the H100's: a dispatch takes 1 ms at the sustained clock and 5.7 ms (345
    /// against 1980 MHz) until 0.8 s of load have run.
    struct Governor {
        busy: f64,
        dispatches: u32,
        submissions: u32,
    }

    impl Governor {
        fn submit(&mut self, lead: u32) -> crate::Result<f64> {
            self.submissions += 1;
            let mut timed = 0.0;
            for i in 0..=lead {
                let t = if self.busy >= 0.8 { 1e-3 } else { 5.7e-3 };
                self.busy += t;
                self.dispatches += 1;
                timed = if i == lead { t } else { timed };
            }
            Ok(timed)
        }
    }

    #[test]
    fn timed_dispatches_run_at_the_sustained_clock() {
        let mut g = Governor { busy: 0.0, dispatches: 0, submissions: 0 };
        let times = time_at_sustained_clock(0.05, 10, |lead| g.submit(lead)).unwrap();
        assert_eq!(times.len(), 10);
        assert!(times.iter().all(|&t| t == 1e-3), "every timed dispatch after the ramp is at the sustained clock: {times:?}");
        // The ramp ran at least CLOCK_RAMP leads of load; each timed dispatch follows 50 of 1 ms.
        assert!(g.busy >= CLOCK_RAMP * 0.05 + 10.0 * 0.05, "{} s of load", g.busy);
        assert!(g.busy < 3.0, "no more than a few seconds of load: {}", g.busy);
        // Without a lead (a CPU device) each repeat is one bare dispatch: the idle clock shows.
        let mut g = Governor { busy: 0.0, dispatches: 0, submissions: 0 };
        let times = time_at_sustained_clock(0.0, 4, |lead| g.submit(lead)).unwrap();
        assert_eq!((times, g.dispatches, g.submissions), (vec![5.7e-3; 4], 4, 4));
    }
}

impl std::fmt::Display for DeviceInfo {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.api_version;
        writeln!(f, "{} ({:?}), Vulkan {}.{}.{}, driver {}", self.name, self.device_type,
            vk::api_version_major(v), vk::api_version_minor(v), vk::api_version_patch(v), self.driver)?;
        writeln!(f, "  subgroup size            {} (default)", self.subgroup_size)?;
        match &self.subgroup_size_control {
            Some(c) => writeln!(f, "  subgroup size control    min {}, max {}, {} subgroups per workgroup; required sizes in compute: {}, full subgroups: {}",
                c.min_size, c.max_size, c.max_compute_workgroup_subgroups, if c.compute() { "yes" } else { "no" }, if c.full_subgroups { "yes" } else { "no" })?,
            None => writeln!(f, "  subgroup size control    no (no VK_EXT_subgroup_size_control; the driver picks the size)")?,
        }
        writeln!(f, "  max uniform range        {} bytes", self.max_uniform_range)?;
        writeln!(f, "  max storage range        {} bytes", self.max_storage_range)?;
        writeln!(f, "  shared memory            {} bytes", self.max_shared_memory)?;
        writeln!(f, "  workgroup invocations    {}", self.max_workgroup_invocations)?;
        writeln!(f, "  timestamp period         {} ns ({} valid bits)", self.timestamp_period_ns, self.timestamp_valid_bits)?;
        writeln!(f, "  shaderFloat64            {}", self.shader_float64)?;
        writeln!(f, "  shaderSubgroupClock      {}", self.shader_subgroup_clock)?;
        write!(f, "  device-local memory      {} MiB", self.device_local_bytes >> 20)
    }
}

/// Messages the validation layer reported, counted so tests can assert there were none.
#[derive(Debug, Default)]
pub struct ValidationCounter {
    /// Messages of ERROR severity.
    pub errors: AtomicU32,
    /// Messages of WARNING severity.
    pub warnings: AtomicU32,
}

/// A Vulkan device, one compute queue and an allocator that strahl's renderers run on.
///
/// Created by strahl ([`Context::new`], [`Context::with_extensions`]), which then owns and
/// destroys everything, or wrapped around a host's objects ([`Context::from_raw`]), which then
/// destroys only what strahl itself created (its command pool, debug messenger and, when the host
/// gave none, its allocator).
pub struct Context {
    // Field order is not drop order: `Drop` tears down explicitly, in reverse creation order.
    /// The loader entry; kept alive as long as the context.
    pub entry: ash::Entry,
    /// The instance (strahl's own, or the host's).
    pub instance: ash::Instance,
    /// The physical device the device was created on.
    pub physical_device: vk::PhysicalDevice,
    /// The logical device.
    pub device: ash::Device,
    /// The queue family of `queue`.
    pub queue_family: u32,
    /// The compute queue strahl submits to.
    pub queue: vk::Queue,
    /// Properties and limits of the physical device.
    pub info: DeviceInfo,
    /// Always `Some` until `Drop`; taken there so an owned allocator drops before the device.
    allocator: Option<Arc<Mutex<Allocator>>>,
    /// Whether strahl created (and so drops) the allocator.
    owns_allocator: bool,
    debug_instance: Option<ash::ext::debug_utils::Instance>,
    debug_device: Option<ash::ext::debug_utils::Device>,
    messenger: vk::DebugUtilsMessengerEXT,
    /// Owned through the messenger's user-data pointer; freed after the messenger.
    validation: Option<Arc<ValidationCounter>>,
    command_pool: vk::CommandPool,
    /// Command buffers and fences of finished submissions, reused by the next ones (see
    /// [`Context::submit_and_wait`]); freed with the pool.
    spare_submissions: Mutex<Vec<Submission>>,
    /// Whether strahl created (and so destroys) the instance and device.
    owns_device: bool,
    /// `pipelineStatisticsQuery` is enabled (strahl's device: where supported; a host's: as it said).
    pipeline_statistics: bool,
    /// VK_KHR_pipeline_executable_properties with `pipelineExecutableInfo`, where the device
    /// offers it (`crate::profile` reads shader statistics through it).
    pub(crate) executable_properties: Option<ash::khr::pipeline_executable_properties::Device>,
    /// VK_NV_device_diagnostic_checkpoints, where offered: a checkpoint at every label boundary
    /// tells which pass the GPU had reached when a device is lost (`crate::profile`).
    pub(crate) checkpoints: Option<ash::nv::device_diagnostic_checkpoints::Device>,
    /// The labels of the submission in flight and the attached profiler, if any.
    pub(crate) passes: crate::profile::Passes,
    /// The driver's ray tracing: enabled only where [`ContextFeatures::ray_tracing`] asked and
    /// the device has it.
    ray_tracing: RayTracing,
}

/// Loads the Vulkan loader; a missing `libvulkan.so.1` becomes one clear error.
fn load_entry() -> Result<ash::Entry> {
    // SAFETY: loading libvulkan runs its initialisers, which is what every Vulkan program does.
    unsafe { ash::Entry::load() }.map_err(|e| Error::NoDevice(format!("cannot load the Vulkan loader (libvulkan.so.1): {e}")))
}

fn validation_requested(options: &ContextOptions) -> bool {
    options.validation || std::env::var("STRAHL_VALIDATION").is_ok_and(|v| v != "0" && !v.is_empty())
}

fn create_instance(entry: &ash::Entry, validation: bool, extra: &[&'static CStr]) -> Result<(ash::Instance, bool, bool)> {
    // SAFETY: plain queries on a loaded entry.
    let layers = unsafe { entry.enumerate_instance_layer_properties() }.vk("vkEnumerateInstanceLayerProperties")?;
    let has_validation = layers.iter().any(|l| l.layer_name_as_c_str() == Ok(VALIDATION_LAYER));
    let extensions = unsafe { entry.enumerate_instance_extension_properties(None) }.vk("vkEnumerateInstanceExtensionProperties")?;
    let has_debug_utils = extensions.iter().any(|e| e.extension_name_as_c_str() == Ok(ash::ext::debug_utils::NAME));
    if validation && !has_validation {
        log::warn!("validation requested but VK_LAYER_KHRONOS_validation is not installed");
    }
    let use_validation = validation && has_validation;
    let layer_ptrs: Vec<*const i8> = if use_validation { vec![VALIDATION_LAYER.as_ptr()] } else { vec![] };
    let mut ext_ptrs: Vec<*const i8> = vec![];
    if has_debug_utils {
        ext_ptrs.push(ash::ext::debug_utils::NAME.as_ptr());
    }
    // Portability enumeration lets the loader list non-conformant (e.g. MoltenVK) devices too.
    let has_portability = extensions.iter().any(|e| e.extension_name_as_c_str() == Ok(ash::khr::portability_enumeration::NAME));
    if has_portability {
        ext_ptrs.push(ash::khr::portability_enumeration::NAME.as_ptr());
    }
    for &name in extra {
        if !extensions.iter().any(|e| e.extension_name_as_c_str() == Ok(name)) {
            return Err(Error::NoDevice(format!("the Vulkan instance lacks {}", name.to_string_lossy())));
        }
        if !ext_ptrs.contains(&name.as_ptr()) {
            ext_ptrs.push(name.as_ptr());
        }
    }
    let app = vk::ApplicationInfo::default()
        .application_name(c"strahl")
        .engine_name(c"strahl")
        .api_version(vk::API_VERSION_1_2);
    let mut info = vk::InstanceCreateInfo::default()
        .application_info(&app)
        .enabled_layer_names(&layer_ptrs)
        .enabled_extension_names(&ext_ptrs);
    if has_portability {
        info = info.flags(vk::InstanceCreateFlags::ENUMERATE_PORTABILITY_KHR);
    }
    // SAFETY: every pointer in `info` outlives the call.
    let instance = unsafe { entry.create_instance(&info, None) }.map_err(|e| Error::NoDevice(format!("vkCreateInstance failed: {e}")))?;
    Ok((instance, use_validation, has_debug_utils))
}

unsafe extern "system" fn debug_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _types: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: the layer passes valid callback data; `user` is the Arc'd counter we registered.
    let message = unsafe { (*data).message_as_c_str() }.map(|m| m.to_string_lossy().into_owned()).unwrap_or_default();
    let counter = unsafe { &*(user as *const ValidationCounter) };
    if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) {
        counter.errors.fetch_add(1, Ordering::Relaxed);
        log::error!("vulkan: {message}");
    } else if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::WARNING) {
        counter.warnings.fetch_add(1, Ordering::Relaxed);
        log::warn!("vulkan: {message}");
    } else {
        log::debug!("vulkan: {message}");
    }
    vk::FALSE
}

fn device_info(instance: &ash::Instance, pd: vk::PhysicalDevice) -> DeviceInfo {
    let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
    let mut driver = vk::PhysicalDeviceDriverProperties::default();
    let mut props2 = vk::PhysicalDeviceProperties2::default().push_next(&mut subgroup).push_next(&mut driver);
    // SAFETY: `pd` came from this instance.
    unsafe { instance.get_physical_device_properties2(pd, &mut props2) };
    let p = props2.properties;
    let features = unsafe { instance.get_physical_device_features(pd) };
    let memory = unsafe { instance.get_physical_device_memory_properties(pd) };
    let device_local_bytes = memory.memory_heaps[..memory.memory_heap_count as usize]
        .iter()
        .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
        .map(|h| h.size)
        .max()
        .unwrap_or(0);
    let queues = unsafe { instance.get_physical_device_queue_family_properties(pd) };
    let timestamp_valid_bits = queues.iter().find(|q| q.queue_flags.contains(vk::QueueFlags::COMPUTE)).map_or(0, |q| q.timestamp_valid_bits);
    // SAFETY: `pd` came from this instance. An extension's structs are chained below only
    // where the device lists the extension.
    let extensions = unsafe { instance.enumerate_device_extension_properties(pd) }.unwrap_or_default();
    let offered = |name: &CStr| extensions.iter().any(|e| e.extension_name_as_c_str() == Ok(name));
    let subgroup_size_control = offered(ash::ext::subgroup_size_control::NAME).then(|| subgroup_size_control(instance, pd));
    let driver_name = driver.driver_name_as_c_str().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let driver_info = driver.driver_info_as_c_str().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    DeviceInfo {
        name: p.device_name_as_c_str().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        device_type: p.device_type,
        api_version: p.api_version,
        driver: format!("{driver_name} {driver_info}").trim().to_string(),
        subgroup_size: subgroup.subgroup_size,
        subgroup_operations: if subgroup.supported_stages.contains(vk::ShaderStageFlags::COMPUTE) {
            subgroup.supported_operations
        } else {
            vk::SubgroupFeatureFlags::empty()
        },
        subgroup_size_control,
        max_uniform_range: p.limits.max_uniform_buffer_range,
        max_storage_range: p.limits.max_storage_buffer_range,
        max_shared_memory: p.limits.max_compute_shared_memory_size,
        max_workgroup_invocations: p.limits.max_compute_work_group_invocations,
        timestamp_period_ns: p.limits.timestamp_period,
        timestamp_valid_bits,
        shader_float64: features.shader_float64 == vk::TRUE,
        shader_subgroup_clock: offered(ash::khr::shader_clock::NAME) && shader_subgroup_clock(instance, pd),
        loop_iteration_limit: (driver.driver_id == vk::DriverId::MESA_LLVMPIPE).then_some(65535),
        device_local_bytes,
        clock_lead_seconds: if p.device_type == vk::PhysicalDeviceType::CPU { 0.0 } else { 0.05 },
    }
}

/// What VK_EXT_subgroup_size_control offers on `pd` (what it supports); call it only where the
/// device lists the extension. strahl's instance is Vulkan 1.2, so on a 1.3 device too the
/// extension (which 1.3 drivers keep listing) is what makes the 1.3 feature usable.
fn subgroup_size_control(instance: &ash::Instance, pd: vk::PhysicalDevice) -> SubgroupSizeControl {
    // SAFETY: plain queries on a physical device of this instance, which lists the extension.
    let mut props = vk::PhysicalDeviceSubgroupSizeControlProperties::default();
    let mut props2 = vk::PhysicalDeviceProperties2::default().push_next(&mut props);
    unsafe { instance.get_physical_device_properties2(pd, &mut props2) };
    let mut features = vk::PhysicalDeviceSubgroupSizeControlFeatures::default();
    let mut features2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut features);
    unsafe { instance.get_physical_device_features2(pd, &mut features2) };
    SubgroupSizeControl {
        min_size: props.min_subgroup_size,
        max_size: props.max_subgroup_size,
        max_compute_workgroup_subgroups: props.max_compute_workgroup_subgroups,
        required_size_stages: props.required_subgroup_size_stages,
        size_control: features.subgroup_size_control == vk::TRUE,
        full_subgroups: features.compute_full_subgroups == vk::TRUE,
    }
}

/// Whether `pd` has VK_KHR_shader_clock's `shaderSubgroupClock` feature; call it only where the
/// device lists the extension.
fn shader_subgroup_clock(instance: &ash::Instance, pd: vk::PhysicalDevice) -> bool {
    // SAFETY: a plain query on a physical device of this instance, which lists the extension.
    let mut clock = vk::PhysicalDeviceShaderClockFeaturesKHR::default();
    let mut features2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut clock);
    unsafe { instance.get_physical_device_features2(pd, &mut features2) };
    clock.shader_subgroup_clock == vk::TRUE
}

/// Every Vulkan device the loader reports, in its order (the order `--device N` indexes).
pub fn list_devices() -> Result<Vec<DeviceInfo>> {
    let entry = load_entry()?;
    let (instance, _, _) = create_instance(&entry, false, &[])?;
    // SAFETY: the instance is destroyed after its last use below.
    let devices = unsafe { instance.enumerate_physical_devices() }.vk("vkEnumeratePhysicalDevices");
    let infos = devices.map(|ds| ds.into_iter().map(|pd| device_info(&instance, pd)).collect());
    unsafe { instance.destroy_instance(None) };
    infos
}

impl Context {
    /// Creates a headless context on the chosen device.
    pub fn new(options: &ContextOptions) -> Result<Context> {
        Context::with_extensions(options, &ContextExtensions::default())
    }

    /// Creates a context as [`Context::new`] does, with `extensions` enabled on top of strahl's
    /// own (the viewer passes its surface and swapchain extensions here).
    pub fn with_extensions(options: &ContextOptions, extensions: &ContextExtensions) -> Result<Context> {
        Context::with_features(options, extensions, &ContextFeatures::default())
    }

    /// [`Context::with_extensions`] with optional `features` on top (the driver's ray tracing
    /// for `crate::rtpipeline`). A feature the device lacks is left off, not an error:
    /// [`Context::ray_tracing`] says what was enabled.
    pub fn with_features(options: &ContextOptions, extensions: &ContextExtensions, features: &ContextFeatures) -> Result<Context> {
        let entry = load_entry()?;
        let validation = validation_requested(options);
        let (instance, validation, debug_utils) = create_instance(&entry, validation, &extensions.instance)?;
        // From here on, a failure must destroy what was created: `Partial` does that on drop.
        let mut partial = Partial { instance: Some(instance.clone()), device: None, debug: None };

        let mut debug_instance = None;
        let mut messenger = vk::DebugUtilsMessengerEXT::null();
        let mut counter = None;
        if debug_utils {
            let di = ash::ext::debug_utils::Instance::new(&entry, &instance);
            if validation {
                let (m, c) = create_messenger(&di)?;
                messenger = m;
                partial.debug = Some((di.clone(), messenger));
                counter = Some(c);
            }
            debug_instance = Some(di);
        }

        let physical_devices = unsafe { instance.enumerate_physical_devices() }.vk("vkEnumeratePhysicalDevices")?;
        if physical_devices.is_empty() {
            return Err(Error::NoDevice("the Vulkan loader reports no physical device (is a driver, e.g. mesa-vulkan-drivers, installed?)".into()));
        }
        let physical_device = match options.device_index {
            Some(i) => *physical_devices.get(i).ok_or_else(|| {
                Error::NoDevice(format!("--device {i}: only {} device(s) present (see `strahl info`)", physical_devices.len()))
            })?,
            None => {
                let discrete = physical_devices.iter().copied().find(|&pd| {
                    unsafe { instance.get_physical_device_properties(pd) }.device_type == vk::PhysicalDeviceType::DISCRETE_GPU
                });
                discrete.unwrap_or(physical_devices[0])
            }
        };
        let mut info = device_info(&instance, physical_device);
        if info.api_version < vk::API_VERSION_1_2 {
            return Err(Error::NoDevice(format!("{} supports Vulkan {}.{}; strahl needs 1.2", info.name,
                vk::api_version_major(info.api_version), vk::api_version_minor(info.api_version))));
        }
        let families = unsafe { instance.get_physical_device_queue_family_properties(physical_device) };
        let queue_family = families
            .iter()
            .position(|q| q.queue_flags.contains(vk::QueueFlags::COMPUTE))
            .ok_or_else(|| Error::NoDevice(format!("{} has no compute queue", info.name)))? as u32;

        let required = required_features(&instance, physical_device, &info)?;
        let available = unsafe { instance.enumerate_device_extension_properties(physical_device) }.vk("vkEnumerateDeviceExtensionProperties")?;
        for &name in &extensions.device {
            if !available.iter().any(|e| e.extension_name_as_c_str() == Ok(name)) {
                return Err(Error::NoDevice(format!("{} lacks {}", info.name, name.to_string_lossy())));
            }
        }
        let mut device_ext_ptrs: Vec<*const i8> = extensions.device.iter().map(|n| n.as_ptr()).collect();
        // Optional extensions for profiling and device-loss reports, enabled where offered
        // (enabling them changes nothing until they are used).
        let offered = |name: &CStr| available.iter().any(|e| e.extension_name_as_c_str() == Ok(name));
        let mut exec_features = vk::PhysicalDevicePipelineExecutablePropertiesFeaturesKHR::default();
        let executable_properties = offered(ash::khr::pipeline_executable_properties::NAME) && {
            let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut exec_features);
            unsafe { instance.get_physical_device_features2(physical_device, &mut f2) };
            exec_features.pipeline_executable_info == vk::TRUE
        };
        let checkpoints = offered(ash::nv::device_diagnostic_checkpoints::NAME);
        // The driver's ray tracing, only when asked for and only where all of it is offered.
        let ray_tracing = if features.ray_tracing {
            let missing = ray_tracing_missing(&instance, physical_device, &available);
            if missing.is_empty() { RayTracing::Enabled } else { RayTracing::Missing(missing) }
        } else {
            RayTracing::NotRequested
        };
        let rt_on = ray_tracing == RayTracing::Enabled;
        for name in [ash::khr::acceleration_structure::NAME, ash::khr::ray_tracing_pipeline::NAME, ash::khr::deferred_host_operations::NAME] {
            if rt_on && !extensions.device.contains(&name) {
                device_ext_ptrs.push(name.as_ptr());
            }
        }
        let mut accel_features = vk::PhysicalDeviceAccelerationStructureFeaturesKHR::default().acceleration_structure(true);
        let mut rt_features = vk::PhysicalDeviceRayTracingPipelineFeaturesKHR::default().ray_tracing_pipeline(true);
        // Subgroup size control, where the device has the feature: required subgroup sizes for
        // the render and sort kernels (`pipeline::subgroup_request`), full subgroups with it.
        let size_control = info.subgroup_size_control.is_some_and(|c| c.size_control);
        let clock = info.shader_subgroup_clock;
        for (on, name) in [(executable_properties, ash::khr::pipeline_executable_properties::NAME), (checkpoints, ash::nv::device_diagnostic_checkpoints::NAME),
            (size_control, ash::ext::subgroup_size_control::NAME), (clock, ash::khr::shader_clock::NAME)] {
            if on && !extensions.device.contains(&name) {
                device_ext_ptrs.push(name.as_ptr());
            }
        }
        let mut exec_features = vk::PhysicalDevicePipelineExecutablePropertiesFeaturesKHR::default().pipeline_executable_info(true);
        let priorities = [1.0f32];
        let queue_info = [vk::DeviceQueueCreateInfo::default().queue_family_index(queue_family).queue_priorities(&priorities)];
        let mut features12 = vk::PhysicalDeviceVulkan12Features::default()
            .buffer_device_address(rt_on)
            .scalar_block_layout(true)
            .host_query_reset(required.host_query_reset);
        let features = vk::PhysicalDeviceFeatures::default()
            .shader_float64(info.shader_float64)
            .pipeline_statistics_query(required.pipeline_statistics)
            .shader_storage_image_write_without_format(required.storage_image_write_without_format);
        let device_info_ci = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queue_info)
            .enabled_extension_names(&device_ext_ptrs)
            .enabled_features(&features)
            .push_next(&mut features12);
        let device_info_ci = if executable_properties { device_info_ci.push_next(&mut exec_features) } else { device_info_ci };
        let mut size_features = vk::PhysicalDeviceSubgroupSizeControlFeatures::default()
            .subgroup_size_control(true)
            .compute_full_subgroups(info.subgroup_size_control.is_some_and(|c| c.full_subgroups));
        let device_info_ci = if size_control { device_info_ci.push_next(&mut size_features) } else { device_info_ci };
        let mut clock_features = vk::PhysicalDeviceShaderClockFeaturesKHR::default().shader_subgroup_clock(true);
        let device_info_ci = if clock { device_info_ci.push_next(&mut clock_features) } else { device_info_ci };
        let device_info_ci = if rt_on { device_info_ci.push_next(&mut accel_features).push_next(&mut rt_features) } else { device_info_ci };
        // From here `info` says what is enabled: without the extension, no full subgroups either.
        if let (false, Some(c)) = (size_control, info.subgroup_size_control.as_mut()) {
            c.full_subgroups = false;
        }
        let device = unsafe { instance.create_device(physical_device, &device_info_ci, None) }.vk("vkCreateDevice")?;
        partial.device = Some(device.clone());
        let queue = unsafe { device.get_device_queue(queue_family, 0) };

        let allocator = create_allocator(&instance, &device, physical_device, rt_on)?;
        let command_pool = create_command_pool(&device, queue_family)?;

        std::mem::forget(partial);
        let debug_device = debug_instance.as_ref().map(|_| ash::ext::debug_utils::Device::new(&instance, &device));
        let executable_properties = executable_properties.then(|| ash::khr::pipeline_executable_properties::Device::new(&instance, &device));
        let checkpoints = checkpoints.then(|| ash::nv::device_diagnostic_checkpoints::Device::new(&instance, &device));
        let ctx = Context {
            entry,
            instance,
            physical_device,
            device,
            queue_family,
            queue,
            info,
            allocator: Some(Arc::new(Mutex::new(allocator))),
            owns_allocator: true,
            debug_instance,
            debug_device,
            messenger,
            validation: counter,
            command_pool,
            spare_submissions: Mutex::default(),
            owns_device: true,
            pipeline_statistics: required.pipeline_statistics,
            executable_properties,
            checkpoints,
            passes: Default::default(),
            ray_tracing,
        };
        ctx.name(ctx.command_pool, "strahl command pool");
        ctx.name(ctx.queue, "strahl compute queue");
        Ok(ctx)
    }

    /// Wraps a host engine's instance, device, queue and (optionally) allocator.
    ///
    /// strahl creates only a command pool (for its uploads), a debug messenger (when
    /// `raw.validation && raw.debug_utils`) and, when `raw.allocator` is `None`, an allocator;
    /// dropping the context destroys exactly those. The host's objects stay the host's.
    ///
    /// # Errors
    /// [`Error::NoDevice`] when the physical device is older than Vulkan 1.2 or lacks a feature
    /// of [`crate::embed::required_features`]; Vulkan errors of strahl's own object creation.
    ///
    /// # Safety
    /// - Every handle in `raw` must be valid, and `device` must have been created from
    ///   `instance` on `physical_device` with (at least) the features `raw.features` says
    ///   enabled (strahl can query what the device supports, not what the host enabled).
    /// - `queue` must be a queue of `queue_family` on `device`, and that family must support
    ///   compute. Vulkan requires queue submissions to be externally synchronised: while strahl
    ///   submits (in `Renderer::new`, `render`, `trace`, uploads and scene updates), no other
    ///   thread may submit to `queue`.
    /// - `raw.debug_utils` may be true only if `VK_EXT_debug_utils` is enabled on `instance`.
    /// - A shared `raw.allocator` must have been created for this same instance, device and
    ///   physical device.
    /// - The host must keep `instance` and `device` alive until this context (and every renderer
    ///   on it) has been dropped, and destroy them itself afterwards.
    pub unsafe fn from_raw(raw: RawContext) -> Result<Context> {
        let RawContext { entry, instance, physical_device, device, features, queue_family, queue, allocator, debug_utils, validation } = raw;
        let mut info = device_info(&instance, physical_device);
        // What the device supports is not what the host enabled: only enabled features count.
        info.shader_float64 = features.shader_float64;
        info.shader_subgroup_clock = features.shader_subgroup_clock;
        // Likewise subgroup size control: the properties stay (for reports), the features are
        // what the host says it enabled (both or neither, see `DeviceFeatures`).
        if let Some(c) = info.subgroup_size_control.as_mut() {
            c.size_control &= features.subgroup_size_control;
            c.full_subgroups &= features.subgroup_size_control;
        }
        if !crate::embed::required_features().is_subset_of(&features) {
            return Err(Error::NoDevice(format!("the host's device lacks features strahl needs: {:?} are required, {features:?} are enabled",
                crate::embed::required_features())));
        }
        if info.api_version < vk::API_VERSION_1_2 {
            return Err(Error::NoDevice(format!("{} supports Vulkan {}.{}; strahl needs 1.2", info.name,
                vk::api_version_major(info.api_version), vk::api_version_minor(info.api_version))));
        }
        required_features(&instance, physical_device, &info)?;
        let families = unsafe { instance.get_physical_device_queue_family_properties(physical_device) };
        let compute = families.get(queue_family as usize).is_some_and(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE));
        if !compute {
            return Err(Error::NoDevice(format!("queue family {queue_family} of {} has no compute support", info.name)));
        }

        let (allocator, owns_allocator) = match allocator {
            Some(shared) => (shared, false),
            None => (Arc::new(Mutex::new(create_allocator(&instance, &device, physical_device, false)?)), true),
        };
        let (debug_instance, debug_device) = if debug_utils {
            (Some(ash::ext::debug_utils::Instance::new(&entry, &instance)), Some(ash::ext::debug_utils::Device::new(&instance, &device)))
        } else {
            (None, None)
        };
        let (messenger, counter) = match (&debug_instance, validation) {
            (Some(di), true) => {
                let (m, c) = create_messenger(di)?;
                (m, Some(c))
            }
            _ => (vk::DebugUtilsMessengerEXT::null(), None),
        };
        let command_pool = match create_command_pool(&device, queue_family) {
            Ok(p) => p,
            Err(e) => {
                if let Some(di) = &debug_instance {
                    if messenger != vk::DebugUtilsMessengerEXT::null() {
                        unsafe { di.destroy_debug_utils_messenger(messenger, None) };
                    }
                }
                return Err(e);
            }
        };
        let ctx = Context {
            entry,
            instance,
            physical_device,
            device,
            queue_family,
            queue,
            info,
            allocator: Some(allocator),
            owns_allocator,
            debug_instance,
            debug_device,
            messenger,
            validation: counter,
            command_pool,
            spare_submissions: Mutex::default(),
            owns_device: false,
            // strahl cannot know which optional extensions a host enabled, so it uses none.
            pipeline_statistics: features.pipeline_statistics_query,
            executable_properties: None,
            checkpoints: None,
            passes: Default::default(),
            ray_tracing: RayTracing::NotRequested,
        };
        ctx.name(ctx.command_pool, "strahl command pool (embedded)");
        Ok(ctx)
    }

    /// Whether strahl created (and so destroys) the instance and device.
    pub fn owns_device(&self) -> bool {
        self.owns_device
    }

    /// Whether strahl created (and so drops) the allocator; false for a host-shared allocator.
    pub fn owns_allocator(&self) -> bool {
        self.owns_allocator
    }

    /// Names a Vulkan object for validation messages, RenderDoc and Nsight (no-op without debug utils).
    pub fn name<H: vk::Handle>(&self, handle: H, name: &str) {
        if let Some(d) = &self.debug_device {
            let name = CString::new(name.replace('\0', " ")).unwrap_or_default();
            let info = vk::DebugUtilsObjectNameInfoEXT::default().object_handle(handle).object_name(&name);
            // SAFETY: `handle` belongs to this device; naming has no other effect.
            let _ = unsafe { d.set_debug_utils_object_name(&info) };
        }
    }

    /// Opens a debug label region on `cmd` (visible in RenderDoc and Nsight Graphics). In a
    /// command buffer of [`Context::submit_and_wait`] the region is also a pass scope: named on
    /// device loss, and timed and counted while a [`crate::profile::Profiler`] is attached.
    pub fn begin_label(&self, cmd: vk::CommandBuffer, label: &str) {
        if let Some(d) = &self.debug_device {
            let name = CString::new(label).unwrap_or_default();
            unsafe { d.cmd_begin_debug_utils_label(cmd, &vk::DebugUtilsLabelEXT::default().label_name(&name)) };
        }
        self.passes.begin(self, cmd, label);
    }

    /// Closes the innermost label region opened by [`Context::begin_label`] on `cmd`.
    pub fn end_label(&self, cmd: vk::CommandBuffer) {
        self.passes.end(self, cmd);
        if let Some(d) = &self.debug_device {
            unsafe { d.cmd_end_debug_utils_label(cmd) };
        }
    }

    /// Whether compute pipelines may require a subgroup size on this device: VK_EXT_subgroup_size_control's
    /// `subgroupSizeControl` is enabled (strahl's device: where offered; a host's: as its
    /// [`crate::embed::DeviceFeatures::subgroup_size_control`] says) and covers compute.
    pub fn subgroup_size_control_enabled(&self) -> bool {
        self.info.subgroup_size_control.is_some_and(|c| c.compute())
    }

    /// Whether `pipelineStatisticsQuery` is enabled on the device (profiling counts invocations).
    pub fn pipeline_statistics_enabled(&self) -> bool {
        self.pipeline_statistics
    }

    /// Whether VK_KHR_pipeline_executable_properties is enabled (shader statistics when profiling).
    pub fn executable_properties_enabled(&self) -> bool {
        self.executable_properties.is_some()
    }

    /// Whether VK_NV_device_diagnostic_checkpoints is enabled (device-loss reports name the pass reached).
    pub fn checkpoints_enabled(&self) -> bool {
        self.checkpoints.is_some()
    }

    /// Whether the driver's ray tracing is enabled ([`ContextFeatures::ray_tracing`]), or why not.
    pub fn ray_tracing(&self) -> &RayTracing {
        &self.ray_tracing
    }

    /// Tells an attached profiler about a pipeline strahl just created from `spirv` with
    /// `specialization` and `subgroup` on `layout` (for its shader statistics); a no-op otherwise.
    pub(crate) fn pipeline_created(
        &self, name: &str, spirv: &[u8], specialization: &[(u32, u32)], layout: vk::PipelineLayout, subgroup: Option<super::pipeline::SubgroupRequest>,
    ) {
        self.passes.pipeline_created(self, name, spirv, specialization, layout, subgroup);
    }

    /// Locks the allocator (strahl's own or the host's shared one).
    pub fn allocator(&self) -> std::sync::MutexGuard<'_, Allocator> {
        let allocator = self.allocator.as_ref().expect("the allocator lives until Drop");
        allocator.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Validation messages so far as (errors, warnings), or `None` when the layer is not enabled.
    pub fn validation_messages(&self) -> Option<(u32, u32)> {
        self.validation.as_ref().map(|c| (c.errors.load(Ordering::Relaxed), c.warnings.load(Ordering::Relaxed)))
    }

    /// The validation message counter, which outlives the context (so a test can read the
    /// messages teardown produced, e.g. leaked objects).
    pub fn validation_counter(&self) -> Option<Arc<ValidationCounter>> {
        self.validation.clone()
    }

    /// Records commands into a command buffer, submits them and waits for completion.
    ///
    /// Command buffers and their fences are kept and reused (a nested call takes another), not
    /// allocated and freed per submission. Besides saving the churn, this keeps
    /// `vkFreeCommandBuffers` out of the steady state: the Khronos validation layer before
    /// 1.3.243 (Debian 12 ships 1.3.239) erased a freed command buffer's debug labels without
    /// its lock, racing its own queue thread, and now and then crashed a later
    /// `vkCmdEndDebugUtilsLabelEXT` (Vulkan-ValidationLayers issue 5172, fixed by PR 5312).
    pub fn submit_and_wait(&self, label: &str, record: impl FnOnce(vk::CommandBuffer)) -> Result<()> {
        let Submission { cmd, fence } = self.take_submission()?;
        self.name(cmd, label);
        self.name(fence, label);
        let result = (|| unsafe {
            self.device
                .begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default().flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT))
                .vk("vkBeginCommandBuffer")?;
            self.passes.start(cmd, label);
            self.begin_label(cmd, label);
            record(cmd);
            self.end_label(cmd);
            self.passes.finish_recording(self, cmd);
            // Every failure from here on goes through `passes.failure`, which forgets the
            // submission's labels and turns a lost device into an error naming its pass.
            self.device.end_command_buffer(cmd).map_err(|r| self.passes.failure(self, cmd, "vkEndCommandBuffer", r))?;
            let cmds = [cmd];
            let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
            let submitted = std::time::Instant::now();
            self.device.queue_submit(self.queue, &submit, fence).map_err(|r| self.passes.failure(self, cmd, "vkQueueSubmit", r))?;
            self.device.wait_for_fences(&[fence], true, u64::MAX).map_err(|r| self.passes.failure(self, cmd, "vkWaitForFences", r))?;
            self.device.reset_fences(&[fence]).vk("vkResetFences")?;
            self.passes.complete(self, cmd, submitted)
        })();
        // A submission that failed may leave its fence pending or its buffer unfinished: it is
        // not reused. (Beginning a reused buffer resets it: the pool has RESET_COMMAND_BUFFER.)
        if result.is_ok() {
            self.spare_submissions().push(Submission { cmd, fence });
        } else {
            unsafe {
                let _ = self.device.device_wait_idle();
                self.device.destroy_fence(fence, None);
                self.device.free_command_buffers(self.command_pool, &[cmd]);
            }
        }
        result
    }

    fn spare_submissions(&self) -> std::sync::MutexGuard<'_, Vec<Submission>> {
        self.spare_submissions.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A spare command buffer and unsignalled fence, or new ones.
    fn take_submission(&self) -> Result<Submission> {
        if let Some(s) = self.spare_submissions().pop() {
            return Ok(s);
        }
        let alloc = vk::CommandBufferAllocateInfo::default()
            .command_pool(self.command_pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        let cmd = unsafe { self.device.allocate_command_buffers(&alloc) }.vk("vkAllocateCommandBuffers")?[0];
        match unsafe { self.device.create_fence(&vk::FenceCreateInfo::default(), None) }.vk("vkCreateFence") {
            Ok(fence) => Ok(Submission { cmd, fence }),
            Err(e) => {
                unsafe { self.device.free_command_buffers(self.command_pool, &[cmd]) };
                Err(e)
            }
        }
    }
}

#[cfg(test)]
mod submission_tests {
    use super::*;

    /// Sequential submissions reuse one command buffer; a nested one takes a second; all stay
    /// validation clean.
    #[test]
    fn submissions_reuse_their_command_buffers() {
        let ctx = Context::new(&ContextOptions { device_index: None, validation: true }).expect("a Vulkan device (lavapipe)");
        let mut seen = Vec::new();
        for i in 0..50 {
            ctx.submit_and_wait(&format!("submission {i}"), |cmd| seen.push(cmd)).unwrap();
        }
        assert!(seen.iter().all(|&c| c == seen[0]), "50 sequential submissions recorded into one command buffer");
        assert_eq!(ctx.spare_submissions().len(), 1);
        let (mut outer, mut inner) = (vk::CommandBuffer::null(), vk::CommandBuffer::null());
        ctx.submit_and_wait("outer", |cmd| {
            outer = cmd;
            ctx.submit_and_wait("nested", |cmd| inner = cmd).unwrap();
        })
        .unwrap();
        assert_eq!(outer, seen[0]);
        assert_ne!(inner, outer, "a nested submission records into a buffer of its own");
        assert_eq!(ctx.spare_submissions().len(), 2);
        if let Some((errors, _)) = ctx.validation_messages() {
            assert_eq!(errors, 0);
        }
    }
}

/// A primary command buffer of the context's pool and the fence its submission signals.
struct Submission {
    cmd: vk::CommandBuffer,
    fence: vk::Fence,
}

struct RequiredFeatures {
    host_query_reset: bool,
    pipeline_statistics: bool,
    storage_image_write_without_format: bool,
}

/// The allocator strahl creates when the host gives none (leaks are logged by name on drop).
/// With `buffer_device_address` (only where the feature is enabled) every allocation gets
/// `VK_MEMORY_ALLOCATE_DEVICE_ADDRESS_BIT`, which acceleration structures and their inputs need.
fn create_allocator(instance: &ash::Instance, device: &ash::Device, physical_device: vk::PhysicalDevice, buffer_device_address: bool) -> Result<Allocator> {
    let mut debug_settings = gpu_allocator::AllocatorDebugSettings::default();
    debug_settings.log_leaks_on_shutdown = true;
    Allocator::new(&AllocatorCreateDesc {
        instance: instance.clone(),
        device: device.clone(),
        physical_device,
        debug_settings,
        buffer_device_address,
        allocation_sizes: Default::default(),
    })
    .map_err(|e| Error::Allocation { name: "allocator".into(), message: e.to_string() })
}

fn create_command_pool(device: &ash::Device, queue_family: u32) -> Result<vk::CommandPool> {
    let pool_info = vk::CommandPoolCreateInfo::default()
        .queue_family_index(queue_family)
        .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
    unsafe { device.create_command_pool(&pool_info, None) }.vk("vkCreateCommandPool")
}

/// A messenger that counts validation errors and warnings into a fresh counter.
fn create_messenger(di: &ash::ext::debug_utils::Instance) -> Result<(vk::DebugUtilsMessengerEXT, Arc<ValidationCounter>)> {
    let c = Arc::new(ValidationCounter::default());
    let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
        .message_severity(
            vk::DebugUtilsMessageSeverityFlagsEXT::ERROR
                | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                | vk::DebugUtilsMessageSeverityFlagsEXT::INFO,
        )
        .message_type(
            vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
        )
        .pfn_user_callback(Some(debug_callback))
        .user_data(Arc::as_ptr(&c) as *mut c_void);
    // SAFETY: the counter outlives the messenger (both are torn down in Drop, messenger first).
    let messenger = unsafe { di.create_debug_utils_messenger(&info, None) }.vk("vkCreateDebugUtilsMessengerEXT")?;
    Ok((messenger, c))
}

fn required_features(instance: &ash::Instance, pd: vk::PhysicalDevice, info: &DeviceInfo) -> Result<RequiredFeatures> {
    let mut f12 = vk::PhysicalDeviceVulkan12Features::default();
    let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut f12);
    unsafe { instance.get_physical_device_features2(pd, &mut f2) };
    let pipeline_statistics = f2.features.pipeline_statistics_query == vk::TRUE;
    let storage_image_write_without_format = f2.features.shader_storage_image_write_without_format == vk::TRUE;
    if f12.scalar_block_layout != vk::TRUE {
        return Err(Error::NoDevice(format!("{} lacks scalarBlockLayout, which strahl's buffer layouts need", info.name)));
    }
    Ok(RequiredFeatures {
        host_query_reset: f12.host_query_reset == vk::TRUE,
        pipeline_statistics,
        storage_image_write_without_format,
    })
}

/// Destroys a half-built context when `Context::new` fails part way.
struct Partial {
    instance: Option<ash::Instance>,
    device: Option<ash::Device>,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
}

impl Drop for Partial {
    fn drop(&mut self) {
        unsafe {
            if let Some(d) = self.device.take() {
                d.destroy_device(None);
            }
            if let Some((di, m)) = self.debug.take() {
                di.destroy_debug_utils_messenger(m, None);
            }
            if let Some(i) = self.instance.take() {
                i.destroy_instance(None);
            }
        }
    }
}

impl Drop for Context {
    fn drop(&mut self) {
        unsafe {
            let _ = self.device.device_wait_idle();
            // A profiler still attached (one leaked with mem::forget) loses its query pools here.
            self.passes.detach(self);
            for s in self.spare_submissions.get_mut().unwrap_or_else(|e| e.into_inner()).drain(..) {
                self.device.destroy_fence(s.fence, None);
            }
            // Frees the spare command buffers with it.
            self.device.destroy_command_pool(self.command_pool, None);
            // An owned allocator frees its memory blocks here (and logs any leaked allocation by
            // name); a host-shared one only loses strahl's reference.
            drop(self.allocator.take());
            if self.owns_device {
                self.device.destroy_device(None);
            }
            if let Some(di) = &self.debug_instance {
                if self.messenger != vk::DebugUtilsMessengerEXT::null() {
                    di.destroy_debug_utils_messenger(self.messenger, None);
                }
            }
            if self.owns_device {
                self.instance.destroy_instance(None);
            }
        }
        // The counter the messenger pointed to may go now; the entry (libvulkan) goes last.
        self.validation.take();
    }
}
