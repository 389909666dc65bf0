//! Embedding: the test plays a host engine that creates its own instance and device (with
//! validation), lends them to esvo, records esvo's first-light pass into its own command
//! buffer, drops esvo, then destroys its device and instance itself, validation-clean.
//!
//! Host-side Vulkan calls are `unsafe` by nature; each states why it is sound.

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(feature = "vulkan")]
// Plays the host application: its own Vulkan instance and device, in raw `ash`.
#![allow(unsafe_code)]

use esvo::gpu::ash::{self, vk};
use esvo::gpu::{BorrowedDevice, ContextOptions, FirstLightPass, GpuContext, OptionalFeatures, Recorder};
use std::ffi::{c_void, CStr};
use std::sync::Mutex;

/// The host's own messenger: catches what happens after esvo's messenger is gone
/// (leak reports at vkDestroyDevice).
static HOST_MESSAGES: Mutex<Vec<String>> = Mutex::new(Vec::new());

unsafe extern "system" fn host_callback(
    _severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _kind: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    _user: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: the layer passes valid callback data whose message lives during the call.
    let text = unsafe { data.as_ref().and_then(|d| d.message_as_c_str()) }
        .map(|m| m.to_string_lossy().into_owned())
        .unwrap_or_default();
    if let Ok(mut list) = HOST_MESSAGES.lock() {
        list.push(text);
    }
    vk::FALSE
}

#[test]
fn host_lends_its_device_to_esvo() {
    // SAFETY: loading the system Vulkan loader.
    let entry = unsafe { ash::Entry::load() }.expect("Vulkan loader");
    let layer: &CStr = c"VK_LAYER_KHRONOS_validation";
    let layers = [layer.as_ptr()];
    let exts = [ash::ext::debug_utils::NAME.as_ptr(), ash::ext::validation_features::NAME.as_ptr()];
    let enables = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
    let mut features = vk::ValidationFeaturesEXT::default().enabled_validation_features(&enables);
    let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_3);
    let info = vk::InstanceCreateInfo::default()
        .application_info(&app)
        .enabled_layer_names(&layers)
        .enabled_extension_names(&exts)
        .push_next(&mut features);
    // SAFETY: valid create info; all pointers outlive the call.
    let instance = unsafe { entry.create_instance(&info, None) }.expect("host instance");
    let debug = ash::ext::debug_utils::Instance::new(&entry, &instance);
    let messenger_info = vk::DebugUtilsMessengerCreateInfoEXT::default()
        .message_severity(
            vk::DebugUtilsMessageSeverityFlagsEXT::WARNING | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
        )
        .message_type(
            vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
        )
        .pfn_user_callback(Some(host_callback));
    // SAFETY: the instance has VK_EXT_debug_utils; the callback uses only a static.
    let messenger = unsafe { debug.create_debug_utils_messenger(&messenger_info, None) }.expect("messenger");

    // SAFETY: live instance.
    let physical = unsafe { instance.enumerate_physical_devices() }.expect("devices")[0];
    // SAFETY: `physical` belongs to the instance.
    let families = unsafe { instance.get_physical_device_queue_family_properties(physical) };
    let family =
        families.iter().position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE)).expect("compute")
            as u32;
    let priorities = [1.0f32];
    let queues =
        [vk::DeviceQueueCreateInfo::default().queue_family_index(family).queue_priorities(&priorities)];
    let base = vk::PhysicalDeviceFeatures::default().shader_int64(true);
    let device_info = vk::DeviceCreateInfo::default().queue_create_infos(&queues).enabled_features(&base);
    // SAFETY: lavapipe supports shaderInt64; valid create info.
    let device = unsafe { instance.create_device(physical, &device_info, None) }.expect("host device");
    // SAFETY: family/index 0 were requested.
    let queue = unsafe { device.get_device_queue(family, 0) };

    {
        let lent = BorrowedDevice {
            entry: entry.clone(),
            instance: instance.clone(),
            physical_device: physical,
            device: device.clone(),
            queue_family_index: family,
            queue,
            debug_utils: true,
            enabled_features: OptionalFeatures { shader_int64: true, ..Default::default() },
        };
        let ctx = GpuContext::borrowed(lent, &ContextOptions::default()).expect("borrow");
        assert!(!ctx.is_owned());
        assert!(ctx.info().name.contains("llvmpipe"));
        assert!(ctx.info().has("shaderInt64"));
        assert!(!ctx.info().has("bufferDeviceAddress"), "the host did not enable it");

        // 1. esvo's own one-shot submission on the borrowed queue.
        let light = esvo::gpu::first_light(&ctx, 48, 20).expect("first light (one-shot)");
        assert_eq!(light.mismatches, 0);

        // 2. The host records esvo's pass into its own command buffer and submits it.
        let pass = FirstLightPass::new(&ctx, 37, 29).expect("pass");
        let pool_info = vk::CommandPoolCreateInfo::default().queue_family_index(family);
        // SAFETY: valid create info on the host's device.
        let pool = unsafe { device.create_command_pool(&pool_info, None) }.expect("pool");
        let alloc = vk::CommandBufferAllocateInfo::default().command_pool(pool).command_buffer_count(1);
        // SAFETY: live pool.
        let cmd = unsafe { device.allocate_command_buffers(&alloc) }.expect("cmd")[0];
        // SAFETY: fresh command buffer.
        unsafe { device.begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default()) }.expect("begin");
        {
            // SAFETY: `cmd` comes from the host's pool on the context's device and family,
            // is recording, and nothing else touches it while `rec` lives.
            let mut rec = unsafe { Recorder::from_raw(&ctx, cmd) };
            rec.begin_label("host frame");
            pass.record(&mut rec).expect("record");
            rec.end_label();
        }
        // SAFETY: recording command buffer.
        unsafe { device.end_command_buffer(cmd) }.expect("end");
        // SAFETY: plain fence.
        let fence = unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) }.expect("fence");
        let cmds = [cmd];
        let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
        // SAFETY: the host owns the queue and no esvo submission runs concurrently.
        unsafe { device.queue_submit(queue, &submit, fence) }.expect("submit");
        // SAFETY: live fence.
        unsafe { device.wait_for_fences(&[fence], true, 10_000_000_000) }.expect("wait");
        let light = pass.finish().expect("read back");
        assert_eq!((light.width, light.height), (37, 29));
        assert_eq!(light.mismatches, 0);
        assert_eq!(&light.pixels[..4], &esvo::gpu::first_light_pixel(0, 0));
        assert_eq!(ctx.last_label().as_deref(), Some("first_light"));

        let messages = ctx.take_validation_messages();
        assert!(messages.is_empty(), "{messages:#?}");
        // SAFETY: the work finished (fence waited); the host's objects are destroyed once.
        unsafe {
            device.destroy_fence(fence, None);
            device.destroy_command_pool(pool, None);
        }
        drop(pass);
        drop(ctx);
    }

    // esvo is gone; the host destroys its own device and instance. Validation would report
    // any esvo object still alive at vkDestroyDevice.
    // SAFETY: nothing uses the device any more; children before parents.
    unsafe {
        device.destroy_device(None);
        debug.destroy_debug_utils_messenger(messenger, None);
        instance.destroy_instance(None);
    }
    let messages = HOST_MESSAGES.lock().map(|m| m.clone()).unwrap_or_default();
    assert!(messages.is_empty(), "{messages:#?}");
}
