//! The optional device features esvo uses, how to probe them and how to enable them, and
//! the [`DeviceInfo`] summary of the selected device.

use ash::vk;
use std::ffi::CStr;

use super::device_select::DeviceType;
use super::error::{GpuError, GpuResult};

/// Optional features esvo enables when present. For a borrowed device the host states
/// which of them it enabled.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OptionalFeatures {
    /// `shaderInt64` (64-bit integers in shaders).
    pub shader_int64: bool,
    /// `shaderInt8` (Vulkan 1.2 core feature).
    pub shader_int8: bool,
    /// `storageBuffer8BitAccess` (8-bit loads/stores from storage buffers).
    pub storage_buffer_8bit: bool,
    /// `scalarBlockLayout`.
    pub scalar_block_layout: bool,
    /// `bufferDeviceAddress`.
    pub buffer_device_address: bool,
    /// `VK_KHR_shader_clock` with subgroup and device clocks.
    pub shader_clock: bool,
    /// `subgroupSizeControl` (Vulkan 1.3 core, or `VK_EXT_subgroup_size_control`).
    pub subgroup_size_control: bool,
    /// `pipelineStatisticsQuery`.
    pub pipeline_statistics_query: bool,
}

impl OptionalFeatures {
    /// Everything this device supports.
    pub fn supported(instance: &ash::Instance, pd: vk::PhysicalDevice) -> GpuResult<Self> {
        // SAFETY: `pd` belongs to `instance`, both live.
        let props = unsafe { instance.get_physical_device_properties(pd) };
        let exts = device_extensions(instance, pd)?;
        let has_ext = |name: &CStr| exts.iter().any(|e| e.as_c_str() == name);
        let api13 = props.api_version >= vk::API_VERSION_1_3;
        let clock_ext = has_ext(ash::khr::shader_clock::NAME);
        let size_ext = !api13 && has_ext(ash::ext::subgroup_size_control::NAME);

        let mut v12 = vk::PhysicalDeviceVulkan12Features::default();
        let mut v13 = vk::PhysicalDeviceVulkan13Features::default();
        let mut clock = vk::PhysicalDeviceShaderClockFeaturesKHR::default();
        let mut size = vk::PhysicalDeviceSubgroupSizeControlFeaturesEXT::default();
        let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut v12);
        if api13 {
            f2 = f2.push_next(&mut v13);
        }
        if clock_ext {
            f2 = f2.push_next(&mut clock);
        }
        if size_ext {
            f2 = f2.push_next(&mut size);
        }
        // SAFETY: every struct in the chain is valid for this device's API version and
        // extensions (checked above), and lives until the call returns.
        unsafe { instance.get_physical_device_features2(pd, &mut f2) };
        let base = f2.features;
        Ok(OptionalFeatures {
            shader_int64: base.shader_int64 == vk::TRUE,
            shader_int8: v12.shader_int8 == vk::TRUE,
            storage_buffer_8bit: v12.storage_buffer8_bit_access == vk::TRUE,
            scalar_block_layout: v12.scalar_block_layout == vk::TRUE,
            buffer_device_address: v12.buffer_device_address == vk::TRUE,
            shader_clock: clock_ext
                && clock.shader_subgroup_clock == vk::TRUE
                && clock.shader_device_clock == vk::TRUE,
            subgroup_size_control: if api13 {
                v13.subgroup_size_control == vk::TRUE
            } else {
                size_ext && size.subgroup_size_control == vk::TRUE
            },
            pipeline_statistics_query: base.pipeline_statistics_query == vk::TRUE,
        })
    }

    /// `(Vulkan name, enabled)` for each feature, in a fixed order.
    pub fn list(&self) -> Vec<(&'static str, bool)> {
        vec![
            ("shaderInt64", self.shader_int64),
            ("shaderInt8", self.shader_int8),
            ("storageBuffer8BitAccess", self.storage_buffer_8bit),
            ("scalarBlockLayout", self.scalar_block_layout),
            ("bufferDeviceAddress", self.buffer_device_address),
            ("VK_KHR_shader_clock", self.shader_clock),
            ("subgroupSizeControl", self.subgroup_size_control),
            ("pipelineStatisticsQuery", self.pipeline_statistics_query),
        ]
    }

    /// Only the features present in both.
    pub fn intersect(&self, other: &OptionalFeatures) -> OptionalFeatures {
        OptionalFeatures {
            shader_int64: self.shader_int64 && other.shader_int64,
            shader_int8: self.shader_int8 && other.shader_int8,
            storage_buffer_8bit: self.storage_buffer_8bit && other.storage_buffer_8bit,
            scalar_block_layout: self.scalar_block_layout && other.scalar_block_layout,
            buffer_device_address: self.buffer_device_address && other.buffer_device_address,
            shader_clock: self.shader_clock && other.shader_clock,
            subgroup_size_control: self.subgroup_size_control && other.subgroup_size_control,
            pipeline_statistics_query: self.pipeline_statistics_query && other.pipeline_statistics_query,
        }
    }

    /// Device extensions these features need on a device of `api_version`.
    pub fn extension_names(&self, api_version: u32) -> Vec<&'static CStr> {
        let mut names = Vec::new();
        if self.shader_clock {
            names.push(ash::khr::shader_clock::NAME);
        }
        if self.subgroup_size_control && api_version < vk::API_VERSION_1_3 {
            names.push(ash::ext::subgroup_size_control::NAME);
        }
        names
    }
}

fn device_extensions(instance: &ash::Instance, pd: vk::PhysicalDevice) -> GpuResult<Vec<std::ffi::CString>> {
    // SAFETY: `pd` belongs to the live `instance`.
    let exts = unsafe { instance.enumerate_device_extension_properties(pd) }
        .map_err(|r| GpuError::vk("vkEnumerateDeviceExtensionProperties", r, None))?;
    Ok(exts.iter().filter_map(|e| e.extension_name_as_c_str().ok().map(CStr::to_owned)).collect())
}

/// What esvo knows about the device it runs on.
#[derive(Debug, Clone)]
pub struct DeviceInfo {
    /// Device name as the driver reports it.
    pub name: String,
    /// Driver name.
    pub driver_name: String,
    /// Driver version text.
    pub driver_info: String,
    /// Packed Vulkan version (see [`super::version_string`]).
    pub api_version: u32,
    /// Packed driver version.
    pub driver_version: u32,
    /// PCI vendor id.
    pub vendor_id: u32,
    /// PCI device id.
    pub device_id: u32,
    /// Device type.
    pub device_type: DeviceType,
    /// Default subgroup width of compute shaders.
    pub subgroup_size: u32,
    /// Smallest subgroup width a pipeline may require (`minSubgroupSize`; without subgroup
    /// size control, or where compute shaders cannot require one, `subgroup_size`).
    pub min_subgroup_size: u32,
    /// Largest subgroup width a pipeline may require (`maxSubgroupSize`, same rule).
    pub max_subgroup_size: u32,
    /// `maxStorageBufferRange`: the largest storage binding in bytes.
    pub max_storage_buffer_range: u32,
    /// `maxPushConstantsSize` in bytes.
    pub max_push_constants_size: u32,
    /// `maxComputeWorkGroupSize`.
    pub max_compute_work_group_size: [u32; 3],
    /// `maxComputeWorkGroupCount`.
    pub max_compute_work_group_count: [u32; 3],
    /// `maxComputeWorkGroupInvocations`.
    pub max_compute_work_group_invocations: u32,
    /// `maxImageDimension2D`.
    pub max_image_dimension_2d: u32,
    /// Nanoseconds per timestamp tick.
    pub timestamp_period: f32,
    /// Valid bits of timestamps on the compute queue (0: no timestamps).
    pub timestamp_valid_bits: u32,
    /// Family of the compute queue esvo uses.
    pub queue_family_index: u32,
    /// The optional features esvo may use on this device (enabled ones only).
    pub enabled: OptionalFeatures,
    /// `(feature, present)` for everything esvo uses: subgroup operations, timestamps and
    /// the optional features.
    pub features: Vec<(&'static str, bool)>,
}

impl DeviceInfo {
    /// Whether a feature named as in [`DeviceInfo::features`] is present.
    pub fn has(&self, feature: &str) -> bool {
        self.features.iter().any(|(n, p)| *n == feature && *p)
    }

    pub(crate) fn query(
        instance: &ash::Instance,
        pd: vk::PhysicalDevice,
        queue_family_index: u32,
        enabled: OptionalFeatures,
    ) -> GpuResult<Self> {
        let mut v11 = vk::PhysicalDeviceVulkan11Properties::default();
        let mut v12 = vk::PhysicalDeviceVulkan12Properties::default();
        let mut sizes = vk::PhysicalDeviceSubgroupSizeControlProperties::default();
        let mut p2 = vk::PhysicalDeviceProperties2::default().push_next(&mut v11).push_next(&mut v12);
        if enabled.subgroup_size_control {
            p2 = p2.push_next(&mut sizes);
        }
        // SAFETY: the device is Vulkan 1.2+ (checked at selection), so both 1.1 and 1.2
        // property structs are valid in the chain; the size-control properties only where
        // the feature is enabled (core 1.3 or its extension); they outlive the call.
        unsafe { instance.get_physical_device_properties2(pd, &mut p2) };
        let props = p2.properties;
        // SAFETY: `pd` belongs to the live instance.
        let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
        let timestamp_valid_bits =
            families.get(queue_family_index as usize).map(|f| f.timestamp_valid_bits).unwrap_or(0);
        let name = props.device_name_as_c_str().map(|c| c.to_string_lossy().into_owned()).unwrap_or_default();
        let compute = v11.subgroup_supported_stages.contains(vk::ShaderStageFlags::COMPUTE);
        let ops = v11.subgroup_supported_operations;
        let op = |flag: vk::SubgroupFeatureFlags| compute && ops.contains(flag);
        let mut features = vec![
            ("subgroup basic", op(vk::SubgroupFeatureFlags::BASIC)),
            ("subgroup vote", op(vk::SubgroupFeatureFlags::VOTE)),
            ("subgroup arithmetic", op(vk::SubgroupFeatureFlags::ARITHMETIC)),
            ("subgroup ballot", op(vk::SubgroupFeatureFlags::BALLOT)),
            ("subgroup shuffle", op(vk::SubgroupFeatureFlags::SHUFFLE)),
            ("timestamps", timestamp_valid_bits > 0 && props.limits.timestamp_period > 0.0),
        ];
        features.extend(enabled.list());
        let l = &props.limits;
        let controlled = enabled.subgroup_size_control
            && sizes.required_subgroup_size_stages.contains(vk::ShaderStageFlags::COMPUTE)
            && sizes.min_subgroup_size > 0;
        let (min_subgroup_size, max_subgroup_size) = if controlled {
            (sizes.min_subgroup_size, sizes.max_subgroup_size.max(sizes.min_subgroup_size))
        } else {
            (v11.subgroup_size, v11.subgroup_size)
        };
        Ok(DeviceInfo {
            name,
            driver_name: v12
                .driver_name_as_c_str()
                .map(|c| c.to_string_lossy().into_owned())
                .unwrap_or_default(),
            driver_info: v12
                .driver_info_as_c_str()
                .map(|c| c.to_string_lossy().into_owned())
                .unwrap_or_default(),
            api_version: props.api_version,
            driver_version: props.driver_version,
            vendor_id: props.vendor_id,
            device_id: props.device_id,
            device_type: DeviceType::from_vk(props.device_type),
            subgroup_size: v11.subgroup_size,
            min_subgroup_size,
            max_subgroup_size,
            max_storage_buffer_range: l.max_storage_buffer_range,
            max_push_constants_size: l.max_push_constants_size,
            max_compute_work_group_size: l.max_compute_work_group_size,
            max_compute_work_group_count: l.max_compute_work_group_count,
            max_compute_work_group_invocations: l.max_compute_work_group_invocations,
            max_image_dimension_2d: l.max_image_dimension2_d,
            timestamp_period: l.timestamp_period,
            timestamp_valid_bits,
            queue_family_index,
            enabled,
            features,
        })
    }
}
