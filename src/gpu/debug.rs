//! Debug utils: the validation message log, object names and per-pass labels.

use ash::vk;
use std::ffi::{c_void, CStr, CString};
use std::sync::{Arc, Mutex, MutexGuard};

use super::error::{GpuError, GpuResult};

/// Locks a mutex even if a panicking thread poisoned it (the data stays usable: every
/// critical section here leaves it consistent).
pub(crate) fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// Every validation and performance warning and error the debug messenger received, in
/// order (messages of type GENERAL alone, the loader's notices, are logged, not kept).
/// Cloning shares the log, so it can outlive the context that fills it.
#[derive(Clone, Default, Debug)]
pub struct ValidationLog(Arc<Mutex<Vec<String>>>);

impl ValidationLog {
    /// Removes and returns the messages collected so far.
    pub fn take(&self) -> Vec<String> {
        std::mem::take(&mut *lock(&self.0))
    }
}

/// Receives validation messages; `user` is the `Mutex<Vec<String>>` of a [`ValidationLog`]
/// kept alive by the [`DebugMessenger`] that registered this callback.
unsafe extern "system" fn on_message(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    kind: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    let level =
        if severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR) { "error" } else { "warning" };
    // SAFETY: Vulkan passes a valid callback-data pointer (or null) whose strings live for
    // the duration of the call; we copy them before returning.
    let text = unsafe {
        data.as_ref()
            .and_then(|d| if d.p_message.is_null() { None } else { Some(CStr::from_ptr(d.p_message)) })
            .map(|m| m.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let message = format!("[{level} {kind:?}] {text}");
    // GENERAL-only messages are the loader's and the layers' own notices (e.g. "loader:
    // ... layer enabled by environment variable"), not findings about esvo's API use.
    if kind == vk::DebugUtilsMessageTypeFlagsEXT::GENERAL {
        log::info!("vulkan: {message}");
        return vk::FALSE;
    }
    log::debug!("vulkan: {message}");
    // SAFETY: `user` is `Arc::as_ptr` of the log's mutex; the messenger holds a clone of
    // that Arc until after vkDestroyDebugUtilsMessengerEXT, so the pointer is live here.
    if let Some(log) = unsafe { (user as *const Mutex<Vec<String>>).as_ref() } {
        lock(log).push(message);
    }
    vk::FALSE
}

/// A debug messenger on an instance, filling a [`ValidationLog`]. Destroyed explicitly
/// (before the instance) by its owner.
pub(crate) struct DebugMessenger {
    loader: ash::ext::debug_utils::Instance,
    messenger: vk::DebugUtilsMessengerEXT,
    _log: ValidationLog,
}

impl DebugMessenger {
    pub(crate) fn create_info(log: &ValidationLog) -> vk::DebugUtilsMessengerCreateInfoEXT<'static> {
        vk::DebugUtilsMessengerCreateInfoEXT::default()
            .message_severity(
                vk::DebugUtilsMessageSeverityFlagsEXT::WARNING | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
            )
            .message_type(
                vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                    | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                    | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
            )
            .pfn_user_callback(Some(on_message))
            .user_data(Arc::as_ptr(&log.0) as *mut c_void)
    }

    /// Registers a messenger; the instance must have `VK_EXT_debug_utils` enabled.
    pub(crate) fn new(entry: &ash::Entry, instance: &ash::Instance, log: &ValidationLog) -> GpuResult<Self> {
        let loader = ash::ext::debug_utils::Instance::new(entry, instance);
        let info = Self::create_info(log);
        // SAFETY: the instance is live and has VK_EXT_debug_utils; the user-data pointer
        // stays valid because `_log` keeps the Arc alive for the messenger's lifetime.
        let messenger = unsafe { loader.create_debug_utils_messenger(&info, None) }
            .map_err(|r| GpuError::vk("vkCreateDebugUtilsMessengerEXT", r, None))?;
        Ok(DebugMessenger { loader, messenger, _log: log.clone() })
    }

    /// # Safety
    /// Call once, before the instance is destroyed.
    pub(crate) unsafe fn destroy(&self) {
        // SAFETY: the caller guarantees the instance is live and this runs once.
        unsafe { self.loader.destroy_debug_utils_messenger(self.messenger, None) };
    }
}

/// Device-level debug utils: object names and command-buffer labels. Without
/// `VK_EXT_debug_utils` the calls do nothing except remember the last label.
pub(crate) struct DeviceDebug {
    fns: Option<ash::ext::debug_utils::Device>,
    last_label: Mutex<Option<String>>,
    pub(crate) log: ValidationLog,
}

impl DeviceDebug {
    pub(crate) fn new(
        instance: &ash::Instance,
        device: &ash::Device,
        enabled: bool,
        log: ValidationLog,
    ) -> Self {
        let fns = enabled.then(|| ash::ext::debug_utils::Device::new(instance, device));
        DeviceDebug { fns, last_label: Mutex::new(None), log }
    }

    pub(crate) fn enabled(&self) -> bool {
        self.fns.is_some()
    }

    /// Names a Vulkan object esvo created (shown by validation messages and debuggers).
    pub(crate) fn name<H: vk::Handle>(&self, handle: H, name: &str) {
        let Some(fns) = &self.fns else { return };
        let Ok(name) = CString::new(name.replace('\0', " ")) else { return };
        let info = vk::DebugUtilsObjectNameInfoEXT::default().object_handle(handle).object_name(&name);
        // SAFETY: `handle` is a live object of this device (callers name what they just
        // created); naming is externally synchronised by the object's single owner.
        if let Err(e) = unsafe { fns.set_debug_utils_object_name(&info) } {
            log::debug!("vkSetDebugUtilsObjectNameEXT({name:?}) failed: {e}");
        }
    }

    /// Opens a label in a recording command buffer and remembers it for device-loss errors.
    ///
    /// # Safety
    /// `cmd` must be a command buffer of this device in the recording state.
    pub(crate) unsafe fn begin_label(&self, cmd: vk::CommandBuffer, label: &str) {
        *lock(&self.last_label) = Some(label.to_string());
        let Some(fns) = &self.fns else { return };
        let Ok(name) = CString::new(label.replace('\0', " ")) else { return };
        let info = vk::DebugUtilsLabelEXT::default().label_name(&name);
        // SAFETY: the caller guarantees `cmd` is recording on this device.
        unsafe { fns.cmd_begin_debug_utils_label(cmd, &info) };
    }

    /// # Safety
    /// `cmd` must be recording and have an open label.
    pub(crate) unsafe fn end_label(&self, cmd: vk::CommandBuffer) {
        if let Some(fns) = &self.fns {
            // SAFETY: the caller guarantees `cmd` is recording with an open label.
            unsafe { fns.cmd_end_debug_utils_label(cmd) };
        }
    }

    pub(crate) fn last_label(&self) -> Option<String> {
        lock(&self.last_label).clone()
    }
}
