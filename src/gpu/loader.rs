//! Loading the Vulkan loader library (`libvulkan.so.1`), or another one named by
//! `ESVO_VULKAN_LIBRARY`.

use std::path::PathBuf;

use super::error::{GpuError, GpuResult};

/// Environment variable naming the Vulkan loader library to open instead of the system one.
pub const LIBRARY_ENV: &str = "ESVO_VULKAN_LIBRARY";

/// What is known about the loader in use.
#[derive(Debug, Clone)]
pub struct LoaderInfo {
    /// The library opened when it was named explicitly; `None` for the system default.
    pub library: Option<PathBuf>,
    /// Instance-level API version the loader supports.
    pub api_version: u32,
}

impl LoaderInfo {
    pub(crate) fn query(entry: &ash::Entry, library: Option<PathBuf>) -> GpuResult<Self> {
        // SAFETY: `entry` holds a loaded loader; this global query has no preconditions.
        let version = unsafe { entry.try_enumerate_instance_version() }
            .map_err(|r| GpuError::vk("vkEnumerateInstanceVersion", r, None))?;
        Ok(LoaderInfo { library, api_version: version.unwrap_or(ash::vk::API_VERSION_1_0) })
    }

    /// How to print the library: the path, or the system default name.
    pub fn library_display(&self) -> String {
        match &self.library {
            Some(p) => p.display().to_string(),
            None => "system default (libvulkan.so.1)".to_string(),
        }
    }
}

/// `major.minor.patch` of a packed Vulkan version.
pub fn version_string(v: u32) -> String {
    format!(
        "{}.{}.{}",
        ash::vk::api_version_major(v),
        ash::vk::api_version_minor(v),
        ash::vk::api_version_patch(v)
    )
}

/// Opens the loader named by `ESVO_VULKAN_LIBRARY`, or the system one.
pub(crate) fn load_entry() -> GpuResult<(ash::Entry, Option<PathBuf>)> {
    match std::env::var_os(LIBRARY_ENV).filter(|v| !v.is_empty()) {
        Some(path) => {
            let path = PathBuf::from(path);
            // SAFETY: opening a shared library runs its initialisers; the user named this
            // file as their Vulkan loader, which is the trust ash::Entry::load_from needs.
            let entry = unsafe { ash::Entry::load_from(&path) }.map_err(|e| GpuError::NoLoader {
                library: path.display().to_string(),
                reason: e.to_string(),
            })?;
            Ok((entry, Some(path)))
        }
        None => {
            // SAFETY: as above, for the system's Vulkan loader.
            let entry = unsafe { ash::Entry::load() }.map_err(|e| GpuError::NoLoader {
                library: "libvulkan.so.1".to_string(),
                reason: e.to_string(),
            })?;
            Ok((entry, None))
        }
    }
}
