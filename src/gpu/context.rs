//! The GPU context: instance, device, queue, allocator and debug state, either owned by
//! esvo (standalone) or borrowed from a host engine.

use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};
use std::ffi::{CStr, CString};
use std::mem::ManuallyDrop;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::debug::{lock, DebugMessenger, DeviceDebug, ValidationLog};
use super::device_select::{self, AdapterSummary};
use super::error::{GpuError, GpuResult};
use super::features::{DeviceInfo, OptionalFeatures};
use super::loader::{self, LoaderInfo};
use crate::shaders::ShaderLibrary;

/// Environment variable switching validation on (`1`) or off (`0`); the default is on in
/// debug builds and off in release builds.
pub const VALIDATION_ENV: &str = "ESVO_VALIDATION";

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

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
    pub entry: ash::Entry,
    pub instance: ash::Instance,
    pub physical_device: vk::PhysicalDevice,
    pub device: ash::Device,
    pub queue_family_index: u32,
    pub queue: vk::Queue,
    /// The instance was created with `VK_EXT_debug_utils`: esvo then names its objects,
    /// labels its passes and registers its own messenger for validation messages.
    pub debug_utils: bool,
    /// The optional features the host enabled on the device (esvo uses no others).
    pub enabled_features: OptionalFeatures,
}

pub(crate) struct Shared {
    pub(crate) entry: ash::Entry,
    pub(crate) instance: ash::Instance,
    pub(crate) physical_device: vk::PhysicalDevice,
    pub(crate) device: ash::Device,
    pub(crate) queue: vk::Queue,
    pub(crate) queue_lock: Mutex<()>,
    pub(crate) allocator: ManuallyDrop<Mutex<Allocator>>,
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
    loader: LoaderInfo,
    adapters: Vec<AdapterSummary>,
    shaders: ShaderLibrary,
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

fn c_strings(list: &[vk::ExtensionProperties]) -> Vec<CString> {
    list.iter().filter_map(|e| e.extension_name_as_c_str().ok().map(CStr::to_owned)).collect()
}

impl GpuContext {
    /// Creates an instance and device owned by esvo (destroyed when the last handle drops).
    pub fn new(options: &ContextOptions) -> GpuResult<Self> {
        let shaders = match &options.shaders {
            Some(s) => s.clone(),
            None => ShaderLibrary::embedded()?,
        };
        let (entry, library) = loader::load_entry()?;
        let loader_info = LoaderInfo::query(&entry, library)?;
        if loader_info.api_version < vk::API_VERSION_1_1 {
            return Err(GpuError::MissingFeature {
                device: "Vulkan loader".into(),
                what: format!("Vulkan 1.1 (it has {})", loader::version_string(loader_info.api_version)),
            });
        }
        let api_version = loader_info.api_version.min(vk::API_VERSION_1_3);

        // SAFETY: global queries on a loaded entry.
        let instance_exts = c_strings(
            &unsafe { entry.enumerate_instance_extension_properties(None) }
                .map_err(|r| GpuError::vk("vkEnumerateInstanceExtensionProperties", r, None))?,
        );
        let has_instance_ext = |n: &CStr| instance_exts.iter().any(|e| e.as_c_str() == n);
        // SAFETY: as above.
        let layers = unsafe { entry.enumerate_instance_layer_properties() }
            .map_err(|r| GpuError::vk("vkEnumerateInstanceLayerProperties", r, None))?;

        let want_validation = options.validation.unwrap_or_else(validation_default);
        let layer_present = layers.iter().any(|l| l.layer_name_as_c_str().ok() == Some(VALIDATION_LAYER));
        let validation = want_validation && layer_present;
        if want_validation && !layer_present {
            log::warn!("validation requested but VK_LAYER_KHRONOS_validation is not installed; continuing without it");
        }
        let mut layer_names: Vec<*const std::ffi::c_char> = Vec::new();
        let mut ext_names: Vec<*const std::ffi::c_char> = Vec::new();
        let mut validation_features_ext = false;
        if validation {
            layer_names.push(VALIDATION_LAYER.as_ptr());
            // SAFETY: global query naming a layer that is present.
            let layer_exts = unsafe { entry.enumerate_instance_extension_properties(Some(VALIDATION_LAYER)) }
                .map(|v| c_strings(&v))
                .unwrap_or_default();
            if layer_exts.iter().any(|e| e.as_c_str() == ash::ext::validation_features::NAME) {
                validation_features_ext = true;
                ext_names.push(ash::ext::validation_features::NAME.as_ptr());
            }
        }
        let debug_utils = has_instance_ext(ash::ext::debug_utils::NAME);
        if debug_utils {
            ext_names.push(ash::ext::debug_utils::NAME.as_ptr());
        }
        let mut flags = vk::InstanceCreateFlags::empty();
        if has_instance_ext(ash::khr::portability_enumeration::NAME) {
            ext_names.push(ash::khr::portability_enumeration::NAME.as_ptr());
            flags |= vk::InstanceCreateFlags::ENUMERATE_PORTABILITY_KHR;
        }

        let app_name = CString::new(options.app_name.replace('\0', " ")).unwrap_or_default();
        let app = vk::ApplicationInfo::default()
            .application_name(&app_name)
            .engine_name(c"esvo")
            .api_version(api_version);
        let log = ValidationLog::default();
        let enables = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
        let mut validation_features =
            vk::ValidationFeaturesEXT::default().enabled_validation_features(&enables);
        let mut messenger_info = DebugMessenger::create_info(&log);
        let mut create = vk::InstanceCreateInfo::default()
            .application_info(&app)
            .enabled_layer_names(&layer_names)
            .enabled_extension_names(&ext_names)
            .flags(flags);
        if validation_features_ext {
            create = create.push_next(&mut validation_features);
        }
        if debug_utils {
            // Also catches messages from vkCreateInstance/vkDestroyInstance themselves.
            create = create.push_next(&mut messenger_info);
        }
        // SAFETY: every pointer in `create` refers to locals alive until this returns; the
        // messenger user data is the log's Arc, which `log` keeps alive past the call.
        let instance = unsafe { entry.create_instance(&create, None) }
            .map_err(|r| GpuError::vk("vkCreateInstance", r, None))?;

        // From here on, failures must destroy what was created: `Partial` does that.
        let mut partial = Partial { instance: Some(instance.clone()), messenger: None, device: None };
        if debug_utils {
            partial.messenger = Some(DebugMessenger::new(&entry, &instance, &log)?);
        }

        let enumerated = device_select::enumerate(&instance)?;
        let adapters: Vec<AdapterSummary> = enumerated.iter().map(|(_, a)| a.clone()).collect();
        let chosen = device_select::select(&adapters, options.device.as_deref())?;
        let physical_device = enumerated[chosen].0;
        let adapter = &adapters[chosen];
        let queue_family_index = adapter.compute_queue_family.unwrap_or(0);

        let enabled = OptionalFeatures::supported(&instance, physical_device)?;
        let ext_list = enabled.extension_names(adapter.api_version);
        let ext_ptrs: Vec<*const std::ffi::c_char> = ext_list.iter().map(|n| n.as_ptr()).collect();
        let priorities = [1.0f32];
        let queue_info = [vk::DeviceQueueCreateInfo::default()
            .queue_family_index(queue_family_index)
            .queue_priorities(&priorities)];
        let base = vk::PhysicalDeviceFeatures::default()
            .shader_int64(enabled.shader_int64)
            .pipeline_statistics_query(enabled.pipeline_statistics_query);
        let mut v12 = vk::PhysicalDeviceVulkan12Features::default()
            .shader_int8(enabled.shader_int8)
            .storage_buffer8_bit_access(enabled.storage_buffer_8bit)
            .scalar_block_layout(enabled.scalar_block_layout)
            .buffer_device_address(enabled.buffer_device_address);
        let api13 = adapter.api_version >= vk::API_VERSION_1_3;
        let mut v13 = vk::PhysicalDeviceVulkan13Features::default()
            .subgroup_size_control(enabled.subgroup_size_control);
        let mut clock = vk::PhysicalDeviceShaderClockFeaturesKHR::default()
            .shader_subgroup_clock(true)
            .shader_device_clock(true);
        let mut size_ext =
            vk::PhysicalDeviceSubgroupSizeControlFeaturesEXT::default().subgroup_size_control(true);
        let mut features2 = vk::PhysicalDeviceFeatures2::default().features(base).push_next(&mut v12);
        if api13 {
            features2 = features2.push_next(&mut v13);
        }
        if enabled.shader_clock {
            features2 = features2.push_next(&mut clock);
        }
        if enabled.subgroup_size_control && !api13 {
            features2 = features2.push_next(&mut size_ext);
        }
        let device_info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queue_info)
            .enabled_extension_names(&ext_ptrs)
            .push_next(&mut features2);
        // SAFETY: the feature chain only holds features reported as supported, structs valid
        // for the device's API version, and extensions it lists; all locals outlive the call.
        let device = unsafe { instance.create_device(physical_device, &device_info, None) }
            .map_err(|r| GpuError::vk("vkCreateDevice", r, None))?;
        partial.device = Some(device.clone());
        // SAFETY: family and index 0 were requested in `queue_info`.
        let queue = unsafe { device.get_device_queue(queue_family_index, 0) };

        let info = DeviceInfo::query(&instance, physical_device, queue_family_index, enabled)?;
        let parts = Parts {
            entry,
            instance,
            physical_device,
            device,
            queue,
            debug_utils,
            messenger: partial.messenger.take(),
            owned: true,
            validation,
            info,
            loader: loader_info,
            adapters,
            shaders,
            log,
            submit_timeout: options.submit_timeout,
        };
        partial.instance = None;
        partial.device = None;
        Self::finish(parts)
    }

    /// Wraps a host's instance and device. esvo creates its own command pools, pipelines,
    /// buffers, allocator and (with `debug_utils`) a debug messenger, and destroys them
    /// when the last handle to this context drops; it never destroys anything borrowed.
    ///
    /// The host must guarantee:
    /// - every handle in `borrowed` stays valid until this context *and every object made
    ///   from it* (buffers, images, pipelines, queries) have been dropped;
    /// - the device is Vulkan 1.2+ with a compute-capable `queue` of `queue_family_index`,
    ///   and `enabled_features` lists only features it really enabled;
    /// - external synchronisation of `queue`: while esvo submits (one-shot helpers), the
    ///   host does not use that queue from another thread;
    /// - work the host records with esvo's helpers into its own command buffers has
    ///   completed before the objects it uses are dropped.
    pub fn borrowed(borrowed: BorrowedDevice, options: &ContextOptions) -> GpuResult<Self> {
        let shaders = match &options.shaders {
            Some(s) => s.clone(),
            None => ShaderLibrary::embedded()?,
        };
        let loader_info = LoaderInfo::query(&borrowed.entry, None)?;
        // SAFETY: the host guarantees the physical device belongs to the live instance.
        let props = unsafe { borrowed.instance.get_physical_device_properties(borrowed.physical_device) };
        let name = props.device_name_as_c_str().map(|c| c.to_string_lossy().into_owned()).unwrap_or_default();
        if props.api_version < device_select::MIN_API_VERSION {
            return Err(GpuError::MissingFeature { device: name, what: "Vulkan 1.2".into() });
        }
        let adapters = device_select::enumerate(&borrowed.instance)?.into_iter().map(|(_, a)| a).collect();
        let supported = OptionalFeatures::supported(&borrowed.instance, borrowed.physical_device)?;
        let enabled = borrowed.enabled_features.intersect(&supported);
        let info = DeviceInfo::query(
            &borrowed.instance,
            borrowed.physical_device,
            borrowed.queue_family_index,
            enabled,
        )?;
        let log = ValidationLog::default();
        let messenger = if borrowed.debug_utils {
            Some(DebugMessenger::new(&borrowed.entry, &borrowed.instance, &log)?)
        } else {
            None
        };
        Self::finish(Parts {
            entry: borrowed.entry,
            instance: borrowed.instance,
            physical_device: borrowed.physical_device,
            device: borrowed.device,
            queue: borrowed.queue,
            debug_utils: borrowed.debug_utils,
            messenger,
            owned: false,
            validation: borrowed.debug_utils,
            info,
            loader: loader_info,
            adapters,
            shaders,
            log,
            submit_timeout: options.submit_timeout,
        })
    }

    fn finish(p: Parts) -> GpuResult<Self> {
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: p.instance.clone(),
            device: p.device.clone(),
            physical_device: p.physical_device,
            debug_settings: Default::default(),
            buffer_device_address: p.info.enabled.buffer_device_address,
            allocation_sizes: gpu_allocator::AllocationSizes::new(64 << 20, 64 << 20),
        });
        let allocator = match allocator {
            Ok(a) => a,
            Err(e) => {
                p.destroy_owned();
                return Err(GpuError::Allocation { name: "allocator".into(), reason: e.to_string() });
            }
        };
        let debug = DeviceDebug::new(&p.instance, &p.device, p.debug_utils, p.log.clone());
        let shared = Shared {
            entry: p.entry,
            instance: p.instance,
            physical_device: p.physical_device,
            device: p.device,
            queue: p.queue,
            queue_lock: Mutex::new(()),
            allocator: ManuallyDrop::new(Mutex::new(allocator)),
            debug,
            submit_timeout: p.submit_timeout,
            abandoned: Mutex::new(Vec::new()),
            deferred: Mutex::new(Vec::new()),
            messenger: p.messenger,
            owned: p.owned,
            validation: p.validation,
            info: p.info,
            loader: p.loader,
            adapters: p.adapters,
            shaders: p.shaders,
        };
        if shared.owned {
            shared.debug.name(shared.device.handle(), "esvo device");
            shared.debug.name(shared.queue, "esvo compute queue");
        }
        Ok(GpuContext { shared: Arc::new(shared) })
    }

    /// The device in use.
    pub fn info(&self) -> &DeviceInfo {
        &self.shared.info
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
    pub fn entry(&self) -> &ash::Entry {
        &self.shared.entry
    }
    pub fn instance(&self) -> &ash::Instance {
        &self.shared.instance
    }
    pub fn device(&self) -> &ash::Device {
        &self.shared.device
    }
    pub fn physical_device(&self) -> vk::PhysicalDevice {
        self.shared.physical_device
    }
    pub fn queue(&self) -> vk::Queue {
        self.shared.queue
    }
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

/// A Vulkan object (or memory) esvo created and no longer needs.
pub(crate) enum Retired {
    Buffer(vk::Buffer),
    Image(vk::Image),
    ImageView(vk::ImageView),
    Pipeline(vk::Pipeline),
    PipelineLayout(vk::PipelineLayout),
    DescriptorPool(vk::DescriptorPool),
    DescriptorSetLayout(vk::DescriptorSetLayout),
    QueryPool(vk::QueryPool),
    Memory(gpu_allocator::vulkan::Allocation),
}

impl Shared {
    /// Destroys `items` now, or later if a timed-out submission may still use them.
    pub(crate) fn release(&self, items: impl IntoIterator<Item = Retired>) {
        if self.abandoned_work_running() {
            lock(&self.deferred).extend(items);
            return;
        }
        let earlier = std::mem::take(&mut *lock(&self.deferred));
        for item in earlier.into_iter().chain(items) {
            // SAFETY: no submission esvo made is still running (checked above), and by the
            // ownership contract neither is host work using these objects.
            unsafe { self.destroy(item) };
        }
    }

    /// Polls timed-out submissions, cleaning up those that finished since.
    fn abandoned_work_running(&self) -> bool {
        let mut list = lock(&self.abandoned);
        list.retain(|&(fence, pool)| {
            // SAFETY: the fence is live (destroyed only here or at drop).
            match unsafe { self.device.get_fence_status(fence) } {
                Ok(true) => {
                    // SAFETY: the work finished, so its fence and pool are unused.
                    unsafe {
                        self.device.destroy_fence(fence, None);
                        self.device.destroy_command_pool(pool, None);
                    }
                    false
                }
                _ => true,
            }
        });
        !list.is_empty()
    }

    /// # Safety
    /// The GPU must no longer use `item`.
    unsafe fn destroy(&self, item: Retired) {
        let d = &self.device;
        // SAFETY: the caller guarantees the object is unused; esvo created it on `d`.
        unsafe {
            match item {
                Retired::Buffer(b) => d.destroy_buffer(b, None),
                Retired::Image(i) => d.destroy_image(i, None),
                Retired::ImageView(v) => d.destroy_image_view(v, None),
                Retired::Pipeline(p) => d.destroy_pipeline(p, None),
                Retired::PipelineLayout(l) => d.destroy_pipeline_layout(l, None),
                Retired::DescriptorPool(p) => d.destroy_descriptor_pool(p, None),
                Retired::DescriptorSetLayout(l) => d.destroy_descriptor_set_layout(l, None),
                Retired::QueryPool(q) => d.destroy_query_pool(q, None),
                Retired::Memory(a) => {
                    if let Err(e) = lock(&self.allocator).free(a) {
                        log::warn!("freeing GPU memory: {e}");
                    }
                }
            }
        }
    }
}

/// Everything a finished context is made of.
struct Parts {
    entry: ash::Entry,
    instance: ash::Instance,
    physical_device: vk::PhysicalDevice,
    device: ash::Device,
    queue: vk::Queue,
    debug_utils: bool,
    messenger: Option<DebugMessenger>,
    owned: bool,
    validation: bool,
    info: DeviceInfo,
    loader: LoaderInfo,
    adapters: Vec<AdapterSummary>,
    shaders: ShaderLibrary,
    log: ValidationLog,
    submit_timeout: Duration,
}

impl Parts {
    /// Cleans up after a failed `finish`: only what esvo created.
    fn destroy_owned(self) {
        // SAFETY: nothing else uses these handles yet; order: device, messenger, instance.
        unsafe {
            if self.owned {
                self.device.destroy_device(None);
            }
            if let Some(m) = &self.messenger {
                m.destroy();
            }
            if self.owned {
                self.instance.destroy_instance(None);
            }
        }
    }
}

/// Owned handles of a context under construction, destroyed if construction fails.
struct Partial {
    instance: Option<ash::Instance>,
    messenger: Option<DebugMessenger>,
    device: Option<ash::Device>,
}

impl Drop for Partial {
    fn drop(&mut self) {
        // SAFETY: these were created by `GpuContext::new` and not handed on (handed-on
        // handles are taken out first); children are destroyed before parents.
        unsafe {
            if let Some(d) = self.device.take() {
                d.destroy_device(None);
            }
            if let Some(m) = self.messenger.take() {
                m.destroy();
            }
            if let Some(i) = self.instance.take() {
                i.destroy_instance(None);
            }
        }
    }
}

impl Drop for Shared {
    fn drop(&mut self) {
        let abandoned = std::mem::take(&mut *lock(&self.abandoned));
        // SAFETY: this is the last reference: no esvo object or recording is alive. Timed-out
        // work is waited for before its fence/pool go (owned: the whole device idles).
        unsafe {
            if self.owned {
                if let Err(e) = self.device.device_wait_idle() {
                    log::warn!("vkDeviceWaitIdle at shutdown: {e}");
                }
            }
            for (fence, pool) in abandoned {
                if self.owned || self.device.wait_for_fences(&[fence], true, u64::MAX).is_ok() {
                    self.device.destroy_fence(fence, None);
                    self.device.destroy_command_pool(pool, None);
                }
            }
            for item in std::mem::take(&mut *lock(&self.deferred)) {
                self.destroy(item);
            }
            // The allocator frees its memory blocks on drop; it must go before the device.
            ManuallyDrop::drop(&mut self.allocator);
            if self.owned {
                self.device.destroy_device(None);
            }
            if let Some(m) = &self.messenger {
                m.destroy();
            }
            if self.owned {
                self.instance.destroy_instance(None);
            }
        }
    }
}
