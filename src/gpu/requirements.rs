//! What esvo needs from a host's instance and device, queryable before the host creates
//! its device ([`requirements`]) and checkable against a physical device
//! ([`Requirements::missing`]), so an engine can enable it all in one `vkCreateDevice`.

use ash::vk;
use std::ffi::CStr;

use super::device_select::MIN_API_VERSION;

/// What kind of thing a [`Requirement`] names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequirementKind {
    /// An instance extension (`ppEnabledExtensionNames` of `VkInstanceCreateInfo`).
    InstanceExtension,
    /// A device extension (`ppEnabledExtensionNames` of `VkDeviceCreateInfo`).
    DeviceExtension,
    /// A device feature (a `VkBool32` of a `VkPhysicalDevice*Features` struct).
    Feature,
}

/// One thing esvo uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Requirement {
    /// The Vulkan name (`bufferDeviceAddress`, `VK_EXT_debug_utils`, ...).
    pub name: &'static str,
    /// The extension name as the create infos take it (extensions only).
    pub extension: Option<&'static CStr>,
    /// Instance extension, device extension or feature.
    pub kind: RequirementKind,
    /// `true`: esvo does not work without it. `false`: used when present (list the
    /// features you enabled in [`BorrowedDevice::enabled_features`](super::BorrowedDevice)).
    pub required: bool,
    /// The struct that holds a feature, or the Vulkan version that made it core.
    pub where_: &'static str,
    /// What esvo does with it.
    pub purpose: &'static str,
}

/// Everything esvo needs and can use; see [`requirements`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Requirements {
    /// Lowest Vulkan version of the instance and device (`VK_API_VERSION_1_2`).
    pub api_version: u32,
    /// Capabilities of the queue family esvo records for and submits to.
    pub queue_flags: vk::QueueFlags,
    /// Extensions and features, required first.
    pub items: Vec<Requirement>,
    /// Colour formats esvo writes as storage images (`STORAGE_IMAGE` format feature).
    pub target_formats: Vec<vk::Format>,
    /// Depth format esvo composites into (copied to and from: `TRANSFER_SRC` / `TRANSFER_DST`).
    pub depth_format: vk::Format,
}

/// What esvo needs from the host: no instance or device is needed to ask.
pub fn requirements() -> Requirements {
    use RequirementKind::*;
    let item = |name, extension, kind, required, where_, purpose| Requirement {
        name,
        extension,
        kind,
        required,
        where_,
        purpose,
    };
    Requirements {
        api_version: MIN_API_VERSION,
        queue_flags: vk::QueueFlags::COMPUTE,
        items: vec![
            item(
                "bufferDeviceAddress",
                None,
                Feature,
                true,
                "VkPhysicalDeviceVulkan12Features (core 1.2)",
                "the ray cast reads the node pool and attributes by device address",
            ),
            item(
                "VK_EXT_debug_utils",
                Some(ash::ext::debug_utils::NAME),
                InstanceExtension,
                false,
                "instance",
                "object names, pass labels and esvo's own validation messenger",
            ),
            item(
                "shaderInt64",
                None,
                Feature,
                false,
                "VkPhysicalDeviceFeatures",
                "reported by `esvo doctor`; no kernel requires it",
            ),
            item("shaderInt8", None, Feature, false, "VkPhysicalDeviceVulkan12Features", "reported only"),
            item(
                "storageBuffer8BitAccess",
                None,
                Feature,
                false,
                "VkPhysicalDeviceVulkan12Features",
                "reported only",
            ),
            item(
                "scalarBlockLayout",
                None,
                Feature,
                false,
                "VkPhysicalDeviceVulkan12Features",
                "reported only",
            ),
            item(
                "VK_KHR_shader_clock",
                Some(ash::khr::shader_clock::NAME),
                DeviceExtension,
                false,
                "VkPhysicalDeviceShaderClockFeaturesKHR (shaderSubgroupClock, shaderDeviceClock)",
                "per-ray clock counters of `esvo profile`",
            ),
            item(
                "subgroupSizeControl",
                Some(ash::ext::subgroup_size_control::NAME),
                Feature,
                false,
                "VkPhysicalDeviceVulkan13Features (core 1.3; VK_EXT_subgroup_size_control before)",
                "fixed subgroup sizes of the profiling kernels",
            ),
            item(
                "pipelineStatisticsQuery",
                None,
                Feature,
                false,
                "VkPhysicalDeviceFeatures",
                "compute-invocation counts of `esvo profile`",
            ),
        ],
        target_formats: vec![vk::Format::R8G8B8A8_UNORM, vk::Format::R16G16B16A16_SFLOAT],
        depth_format: vk::Format::D32_SFLOAT,
    }
}

impl Requirements {
    /// The required items only.
    pub fn required(&self) -> impl Iterator<Item = &Requirement> {
        self.items.iter().filter(|r| r.required)
    }

    /// Why `physical_device` (of the live `instance`) cannot run esvo: one line per missing
    /// requirement, empty when it can. Needs no logical device.
    pub fn missing(&self, instance: &ash::Instance, physical_device: vk::PhysicalDevice) -> Vec<String> {
        let mut out = Vec::new();
        // SAFETY: the caller passes a physical device of the live instance.
        let props = unsafe { instance.get_physical_device_properties(physical_device) };
        if props.api_version < self.api_version {
            out.push(format!(
                "Vulkan {}.{} (the device has {}.{})",
                vk::api_version_major(self.api_version),
                vk::api_version_minor(self.api_version),
                vk::api_version_major(props.api_version),
                vk::api_version_minor(props.api_version)
            ));
            return out;
        }
        // SAFETY: as above.
        let families = unsafe { instance.get_physical_device_queue_family_properties(physical_device) };
        if !families.iter().any(|f| f.queue_flags.contains(self.queue_flags)) {
            out.push(format!("a queue family with {:?}", self.queue_flags));
        }
        let mut v12 = vk::PhysicalDeviceVulkan12Features::default();
        let mut f2 = vk::PhysicalDeviceFeatures2::default().push_next(&mut v12);
        // SAFETY: a Vulkan 1.2 device (checked above) knows the 1.2 feature struct.
        unsafe { instance.get_physical_device_features2(physical_device, &mut f2) };
        if v12.buffer_device_address != vk::TRUE {
            out.push("the bufferDeviceAddress feature".into());
        }
        let format_features = |f: vk::Format| {
            // SAFETY: as above.
            unsafe { instance.get_physical_device_format_properties(physical_device, f) }
                .optimal_tiling_features
        };
        for &f in &self.target_formats {
            if !format_features(f).contains(vk::FormatFeatureFlags::STORAGE_IMAGE) {
                out.push(format!("{f:?} storage images"));
            }
        }
        let copy = vk::FormatFeatureFlags::TRANSFER_SRC | vk::FormatFeatureFlags::TRANSFER_DST;
        if !format_features(self.depth_format).contains(copy) {
            out.push(format!("{:?} images as copy source and destination", self.depth_format));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_list_names_the_one_required_feature_and_every_optional_one() {
        let r = requirements();
        let required: Vec<&str> = r.required().map(|i| i.name).collect();
        assert_eq!(required, ["bufferDeviceAddress"]);
        // Every optional feature esvo can be told about is listed.
        for (name, _) in super::super::OptionalFeatures::default().list() {
            assert!(r.items.iter().any(|i| i.name == name), "{name} is not listed");
        }
        for i in &r.items {
            if i.kind != RequirementKind::Feature || i.extension.is_some() {
                let ext = i.extension.map(|e| e.to_string_lossy().into_owned());
                assert!(ext.is_some(), "{} has no extension name", i.name);
            }
        }
        assert_eq!(r.api_version, vk::API_VERSION_1_2);
    }
}
