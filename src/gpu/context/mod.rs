//! The GPU context: instance, device, queue, allocator and debug state, either owned by
//! esvo (standalone) or borrowed from a host engine. Creation (own instance and device,
//! or a host's) is in [`create`], every destruction in [`teardown`].

use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use std::ffi::{CStr, CString};
use std::mem::ManuallyDrop;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::debug::{lock, DebugMessenger, DeviceDebug, ValidationLog};
use super::device_select::{self, AdapterSummary};
use super::error::{GpuError, GpuResult};
use super::features::{DeviceInfo, OptionalFeatures};
use super::loader::{self, LoaderInfo};
use super::pipeline_cache::{self, CacheIdentity, PipelineCacheSource};
use crate::shaders::ShaderLibrary;

mod create;
mod teardown;

pub(crate) use teardown::Retired;

/// Environment variable switching validation on (`1`) or off (`0`); the default is on in
/// debug builds and off in release builds.
pub const VALIDATION_ENV: &str = "ESVO_VALIDATION";

/// Default limit for one-shot submissions.
pub const DEFAULT_SUBMIT_TIMEOUT: Duration = Duration::from_secs(60);

/// How to create a context.
#[derive(Debug, Clone)]
pub struct ContextOptions {
    /// Device selector: an index or a case-insensitive name substring (`--device`).
    pub device: Option<String>,
    /// `Some(on)` forces validation; `None` follows `ESVO_VALIDATION`, then the build type.
    pub validation: Option<bool>,
    /// Longest wait for a one-shot submission before [`GpuError::Timeout`].
    pub submit_timeout: Duration,
    /// Kernels; `None` uses the embedded SPIR-V.
    pub shaders: Option<ShaderLibrary>,
    /// Application name given to the Vulkan instance.
    pub app_name: String,
}

impl Default for ContextOptions {
    fn default() -> Self {
        ContextOptions {
            device: None,
            validation: None,
            submit_timeout: DEFAULT_SUBMIT_TIMEOUT,
            shaders: None,
            app_name: "esvo".into(),
        }
    }
}

impl ContextOptions {
    /// Defaults plus the environment: `ESVO_DEVICE` selects the device and
    /// `ESVO_SHADER_DIR` compiles the kernels from a folder (the CLI reads the same
    /// variables through its options).
    pub fn from_env() -> GpuResult<Self> {
        let device = std::env::var(super::device_select::DEVICE_ENV).ok().filter(|d| !d.trim().is_empty());
        Ok(ContextOptions { device, shaders: Some(ShaderLibrary::from_env()?), ..Default::default() })
    }
}

/// Whether validation is wanted when the caller did not say.
pub fn validation_default() -> bool {
    match std::env::var(VALIDATION_ENV).ok().as_deref().map(str::trim) {
        Some("0") | Some("false") | Some("off") => false,
        Some("1") | Some("true") | Some("on") => true,
        _ => cfg!(debug_assertions),
    }
}

/// Handles a host engine lends to esvo. See [`GpuContext::borrowed`] for the contract.
pub struct BorrowedDevice {
    /// The host's loader entry points.
    pub entry: ash::Entry,
    /// The host's instance.
    pub instance: ash::Instance,
    /// The physical device of `device`.
    pub physical_device: vk::PhysicalDevice,
    /// The host's logical device.
    pub device: ash::Device,
    /// Queue family of `queue` (compute capable).
    pub queue_family_index: u32,
    /// The queue esvo submits its own one-shot work to.
    pub queue: vk::Queue,
    /// The instance was created with `VK_EXT_debug_utils`: esvo then names its objects,
    /// labels its passes and registers its own messenger for validation messages.
    pub debug_utils: bool,
    /// The optional features the host enabled on the device (esvo uses no others).
    pub enabled_features: OptionalFeatures,
}

/// Resources a host may share with esvo besides its device (all optional; the default
/// shares none). See [`GpuContext::borrowed_with`].
#[derive(Clone, Default)]
pub struct HostResources {
    /// The host's memory allocator for the lent device: esvo's buffers and images are
    /// then sub-allocated from it (and appear in its reports) instead of esvo's own
    /// 64 MiB blocks. It must have been created for the lent device with
    /// `buffer_device_address: true` (esvo's node pools are reached by address). esvo
    /// locks it only while it allocates or frees, never while recording.
    pub allocator: Option<Arc<Mutex<gpu_allocator::vulkan::Allocator>>>,
    /// The pipeline cache esvo creates its pipelines through.
    pub pipeline_cache: PipelineCacheSource,
    /// Where esvo's descriptor sets come from.
    pub descriptor_pool: DescriptorPoolPolicy,
}

impl std::fmt::Debug for HostResources {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HostResources")
            .field("allocator", &self.allocator.as_ref().map(|_| "host"))
            .field("pipeline_cache", &self.pipeline_cache)
            .field("descriptor_pool", &self.descriptor_pool)
            .finish()
    }
}

/// Where esvo allocates its descriptor sets.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum DescriptorPoolPolicy {
    /// esvo creates a small pool for each set it needs, owned by the object (renderer,
    /// tracer, ...) that uses the set and destroyed with it (the default).
    #[default]
    Owned,
    /// Every set comes from the host's pool, which must have room for them (a full pool is
    /// an error naming the set). esvo never frees or resets sets in it, and never destroys
    /// it: the host resets or destroys it after every esvo object has dropped.
    Host(vk::DescriptorPool),
}

pub(crate) struct Shared {
    pub(crate) entry: ash::Entry,
    pub(crate) instance: ash::Instance,
    pub(crate) physical_device: vk::PhysicalDevice,
    pub(crate) device: ash::Device,
    pub(crate) queue: vk::Queue,
    pub(crate) queue_lock: Mutex<()>,
    /// esvo's own allocator or the host's; esvo's reference drops before the device.
    pub(crate) allocator: ManuallyDrop<Arc<Mutex<Allocator>>>,
    pub(crate) host_allocator: bool,
    pub(crate) pipeline_cache: vk::PipelineCache,
    /// esvo created the cache (`File` or none given): destroyed at drop.
    pipeline_cache_owned: bool,
    pipeline_cache_file: Option<PathBuf>,
    pub(crate) descriptor_pool: DescriptorPoolPolicy,
    pub(crate) debug: DeviceDebug,
    pub(crate) submit_timeout: Duration,
    /// Fences and pools of submissions that timed out: still in use by the device, so
    /// they are destroyed only after the device is idle.
    pub(crate) abandoned: Mutex<Vec<(vk::Fence, vk::CommandPool)>>,
    /// Objects dropped while abandoned work may still use them: destroyed once it is done.
    deferred: Mutex<Vec<Retired>>,
    messenger: Option<DebugMessenger>,
    owned: bool,
    validation: bool,
    info: DeviceInfo,
    /// Subgroup width every pipeline created from now on requires (0: the default).
    pub(crate) required_subgroup_size: std::sync::atomic::AtomicU32,
    loader: LoaderInfo,
    adapters: Vec<AdapterSummary>,
    shaders: ShaderLibrary,
}

impl Shared {
    pub(crate) fn save_pipeline_cache(&self) -> GpuResult<Option<PathBuf>> {
        let Some(path) = &self.pipeline_cache_file else { return Ok(None) };
        // SAFETY: the cache is live (destroyed only at drop, after this) and caches are
        // internally synchronised.
        let data = unsafe { self.device.get_pipeline_cache_data(self.pipeline_cache) }
            .map_err(|r| GpuError::vk("vkGetPipelineCacheData", r, None))?;
        pipeline_cache::save_cache_file(path, &data).map_err(|e| {
            GpuError::InvalidArgument(format!("{}: writing the pipeline cache: {e}", path.display()))
        })?;
        Ok(Some(path.clone()))
    }
}

/// A handle to esvo's GPU state. Cloning is cheap and shares it; every buffer, image and
/// pipeline keeps it alive, so the device outlives all of them.
#[derive(Clone)]
pub struct GpuContext {
    pub(crate) shared: Arc<Shared>,
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuContext")
            .field("device", &self.shared.info.name)
            .field("owned", &self.shared.owned)
            .finish()
    }
}

impl GpuContext {
    /// The device in use.
    pub fn info(&self) -> &DeviceInfo {
        &self.shared.info
    }

    /// Makes every pipeline created from now on run with subgroups of `size` lanes
    /// (`VkPipelineShaderStageRequiredSubgroupSizeCreateInfo`), or with the device's
    /// default width (`None`). Pipelines created before keep theirs. `size` must be a power
    /// of two in [`DeviceInfo::min_subgroup_size`]..=[`DeviceInfo::max_subgroup_size`].
    pub fn require_subgroup_size(&self, size: Option<u32>) -> GpuResult<()> {
        let info = self.info();
        if let Some(n) = size {
            if !n.is_power_of_two() || n < info.min_subgroup_size || n > info.max_subgroup_size {
                return Err(GpuError::InvalidArgument(format!(
                    "subgroup size {n}: device '{}' runs compute shaders at {}..={} lanes{}",
                    info.name,
                    info.min_subgroup_size,
                    info.max_subgroup_size,
                    if info.enabled.subgroup_size_control { "" } else { " (no subgroup size control)" }
                )));
            }
        }
        self.shared.required_subgroup_size.store(size.unwrap_or(0), std::sync::atomic::Ordering::Relaxed);
        Ok(())
    }

    /// The subgroup width of pipelines created now: the required one, else the default.
    pub fn subgroup_size(&self) -> u32 {
        match self.shared.required_subgroup_size.load(std::sync::atomic::Ordering::Relaxed) {
            0 => self.info().subgroup_size,
            n => n,
        }
    }
    /// The loader in use.
    pub fn loader(&self) -> &LoaderInfo {
        &self.shared.loader
    }
    /// Every physical device of the instance, in enumeration order.
    pub fn adapters(&self) -> &[AdapterSummary] {
        &self.shared.adapters
    }
    /// The kernels this context builds pipelines from.
    pub fn shaders(&self) -> &ShaderLibrary {
        &self.shared.shaders
    }
    /// The loader entry points.
    pub fn entry(&self) -> &ash::Entry {
        &self.shared.entry
    }
    /// The Vulkan instance.
    pub fn instance(&self) -> &ash::Instance {
        &self.shared.instance
    }
    /// The logical device.
    pub fn device(&self) -> &ash::Device {
        &self.shared.device
    }
    /// The physical device.
    pub fn physical_device(&self) -> vk::PhysicalDevice {
        self.shared.physical_device
    }
    /// The compute queue.
    pub fn queue(&self) -> vk::Queue {
        self.shared.queue
    }
    /// Family of the compute queue.
    pub fn queue_family_index(&self) -> u32 {
        self.shared.info.queue_family_index
    }
    /// Whether esvo created (and will destroy) the instance and device.
    pub fn is_owned(&self) -> bool {
        self.shared.owned
    }
    /// Whether the validation layer is active (owned) or a messenger is registered (borrowed).
    pub fn validation_enabled(&self) -> bool {
        self.shared.validation
    }
    /// Whether objects are named and passes labelled (`VK_EXT_debug_utils`).
    pub fn debug_utils_enabled(&self) -> bool {
        self.shared.debug.enabled()
    }
    /// Removes and returns the validation warnings and errors collected so far.
    pub fn take_validation_messages(&self) -> Vec<String> {
        self.shared.debug.log.take()
    }
    /// The message log itself, which stays usable after the context is dropped (to see
    /// messages from object and device destruction).
    pub fn validation_log(&self) -> ValidationLog {
        self.shared.debug.log.clone()
    }
    /// `Ok` when `feature` (as named in [`DeviceInfo::features`]) is present, else
    /// [`GpuError::MissingFeature`] naming it.
    pub fn require(&self, feature: &str) -> GpuResult<()> {
        if self.shared.info.has(feature) {
            Ok(())
        } else {
            Err(GpuError::MissingFeature { device: self.shared.info.name.clone(), what: feature.to_string() })
        }
    }
    /// The label of the last pass recorded through esvo's helpers.
    pub fn last_label(&self) -> Option<String> {
        self.shared.debug.last_label()
    }
    /// Longest wait of one-shot submissions.
    pub fn submit_timeout(&self) -> Duration {
        self.shared.submit_timeout
    }
    /// Whether esvo's memory comes from the host's allocator ([`HostResources::allocator`]).
    pub fn uses_host_allocator(&self) -> bool {
        self.shared.host_allocator
    }
    /// The pipeline cache esvo's pipelines are created through (esvo's own, possibly
    /// empty, unless the host lent one).
    pub fn pipeline_cache(&self) -> vk::PipelineCache {
        self.shared.pipeline_cache
    }
    /// Where esvo's descriptor sets come from.
    pub fn descriptor_pool_policy(&self) -> DescriptorPoolPolicy {
        self.shared.descriptor_pool
    }
    /// Writes the pipeline cache to its file ([`PipelineCacheSource::File`]); returns the
    /// file, or `None` when the cache has no file (host cache, or none). Also done, best
    /// effort, when the context drops.
    pub fn save_pipeline_cache(&self) -> GpuResult<Option<PathBuf>> {
        self.shared.save_pipeline_cache()
    }

    pub(crate) fn name_object<H: vk::Handle>(&self, handle: H, name: &str) {
        self.shared.debug.name(handle, name);
    }

    /// Maps a Vulkan failure of `call`, naming the last pass on device loss.
    pub(crate) fn vk_err(&self, call: &'static str, result: vk::Result) -> GpuError {
        GpuError::vk(call, result, self.last_label())
    }

    pub(crate) fn same_device(&self, other: &GpuContext) -> GpuResult<()> {
        if Arc::ptr_eq(&self.shared, &other.shared) {
            Ok(())
        } else {
            Err(GpuError::InvalidArgument("object belongs to another esvo context".into()))
        }
    }
}
