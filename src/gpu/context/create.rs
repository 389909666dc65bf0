//! Creating a context: esvo's own instance and device, or a host's borrowed ones, and
//! the allocator and debug state common to both.

use super::teardown::Partial;
use super::*;

const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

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
        Self::finish(parts, HostResources::default())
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
        Self::borrowed_with(borrowed, options, HostResources::default())
    }

    /// [`GpuContext::borrowed`] that also shares the host's allocator, pipeline cache and
    /// descriptor pool policy (`host`). The same contract holds for everything in `host`:
    /// it belongs to the lent device and stays valid until this context and every object
    /// made from it have dropped; esvo destroys none of it.
    pub fn borrowed_with(
        borrowed: BorrowedDevice,
        options: &ContextOptions,
        host: HostResources,
    ) -> GpuResult<Self> {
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
        Self::finish(
            Parts {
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
            },
            host,
        )
    }

    fn finish(p: Parts, host: HostResources) -> GpuResult<Self> {
        let host_allocator = host.allocator.is_some();
        let allocator = match host.allocator {
            Some(a) => a,
            None => {
                let allocator = Allocator::new(&AllocatorCreateDesc {
                    instance: p.instance.clone(),
                    device: p.device.clone(),
                    physical_device: p.physical_device,
                    debug_settings: Default::default(),
                    buffer_device_address: p.info.enabled.buffer_device_address,
                    allocation_sizes: gpu_allocator::AllocationSizes::new(64 << 20, 64 << 20),
                });
                match allocator {
                    Ok(a) => Arc::new(Mutex::new(a)),
                    Err(e) => {
                        p.destroy_owned();
                        return Err(GpuError::Allocation { name: "allocator".into(), reason: e.to_string() });
                    }
                }
            }
        };
        let (pipeline_cache, pipeline_cache_owned, pipeline_cache_file) = match host.pipeline_cache {
            PipelineCacheSource::Host(cache) => (cache, false, None),
            source => {
                let file = match source {
                    PipelineCacheSource::File(path) => Some(path),
                    _ => None,
                };
                // SAFETY: the physical device belongs to the live instance.
                let props = unsafe { p.instance.get_physical_device_properties(p.physical_device) };
                let initial = file
                    .as_deref()
                    .map(|f| pipeline_cache::load_cache_file(f, &CacheIdentity::of(&props)))
                    .unwrap_or_default();
                let info = vk::PipelineCacheCreateInfo::default().initial_data(&initial);
                // SAFETY: the initial data is empty or came from this device's driver (its
                // envelope checksum and Vulkan header matched this device).
                match unsafe { p.device.create_pipeline_cache(&info, None) } {
                    Ok(c) => (c, true, file),
                    Err(r) => {
                        drop(allocator);
                        p.destroy_owned();
                        return Err(GpuError::vk("vkCreatePipelineCache", r, None));
                    }
                }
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
            allocator: ManuallyDrop::new(allocator),
            host_allocator,
            pipeline_cache,
            pipeline_cache_owned,
            pipeline_cache_file,
            descriptor_pool: host.descriptor_pool,
            debug,
            submit_timeout: p.submit_timeout,
            abandoned: Mutex::new(Vec::new()),
            deferred: Mutex::new(Vec::new()),
            messenger: p.messenger,
            owned: p.owned,
            validation: p.validation,
            info: p.info,
            required_subgroup_size: std::sync::atomic::AtomicU32::new(0),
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
}

/// Everything a finished context is made of.
pub(super) struct Parts {
    pub(super) entry: ash::Entry,
    pub(super) instance: ash::Instance,
    pub(super) physical_device: vk::PhysicalDevice,
    pub(super) device: ash::Device,
    pub(super) queue: vk::Queue,
    pub(super) debug_utils: bool,
    pub(super) messenger: Option<DebugMessenger>,
    pub(super) owned: bool,
    pub(super) validation: bool,
    pub(super) info: DeviceInfo,
    pub(super) loader: LoaderInfo,
    pub(super) adapters: Vec<AdapterSummary>,
    pub(super) shaders: ShaderLibrary,
    pub(super) log: ValidationLog,
    pub(super) submit_timeout: Duration,
}
