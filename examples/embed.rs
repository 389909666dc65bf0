//! Embedding esvo in a host engine: the host owns the instance, the device, the queue, the
//! command buffer and the output image; esvo borrows the device, records its frame into the
//! host's command buffer and writes the host's image. `tests/embedding.rs` compiles and runs
//! this file (validation and synchronization validation on) and checks the pixels.
//!
//! Run it alone with `cargo run --example embed` (writes `embed.png`).
//!
//! Every host-side Vulkan call is `unsafe` by nature; each states why it is sound.

// Plays the host application: its own Vulkan instance and device, in raw `ash`.
#![allow(unsafe_code)]

use esvo::format::{build, BuildOptions};
use esvo::gpu::ash::{self, vk};
use esvo::gpu::{BorrowedDevice, ContextOptions, GpuContext, OptionalFeatures, Recorder};
use esvo::render::{FrameSettings, GpuScene, RenderTarget, Renderer};
use std::ffi::{c_void, CStr};
use std::sync::Mutex;

/// Collects the messages of the host's own messenger into the list `user` points to.
unsafe extern "system" fn host_callback(
    _severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _kind: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: the layer passes valid callback data whose message lives during the call.
    let text = unsafe { data.as_ref().and_then(|d| d.message_as_c_str()) }
        .map(|m| m.to_string_lossy().into_owned())
        .unwrap_or_default();
    // SAFETY: `user` is the boxed list of the `HostVulkan` that owns the messenger, which
    // is destroyed before the list.
    if let Some(list) = unsafe { (user as *const Mutex<Vec<String>>).as_ref() } {
        if let Ok(mut list) = list.lock() {
            list.push(text);
        }
    }
    vk::FALSE
}

/// The host's own Vulkan: an instance with a messenger, one device with one compute queue.
/// Its messenger outlives esvo's, so it also sees what happens at vkDestroyDevice (such as
/// leaked esvo objects).
pub struct HostVulkan {
    /// The loader entry points.
    pub entry: ash::Entry,
    /// The host's instance.
    pub instance: ash::Instance,
    debug: ash::ext::debug_utils::Instance,
    messenger: vk::DebugUtilsMessengerEXT,
    messages: Box<Mutex<Vec<String>>>,
    /// The physical device (the first one enumerated).
    pub physical: vk::PhysicalDevice,
    /// The compute queue's family.
    pub family: u32,
    /// The host's logical device.
    pub device: ash::Device,
    /// The host's compute queue (family `family`, index 0).
    pub queue: vk::Queue,
    /// The optional features enabled on the device (`shader_int64` and
    /// `buffer_device_address` are the ones this host knows how to enable).
    pub features: OptionalFeatures,
}

impl HostVulkan {
    /// Instance (Vulkan 1.3; the validation layer with synchronization validation when
    /// `validation`), the first device and a compute queue, with `shaderInt64` and
    /// `bufferDeviceAddress` as `features` asks.
    pub fn new(validation: bool, features: OptionalFeatures) -> Self {
        // SAFETY: loading the system Vulkan loader.
        let entry = unsafe { ash::Entry::load() }.expect("Vulkan loader");
        let layer: &CStr = c"VK_LAYER_KHRONOS_validation";
        let layers = [layer.as_ptr()];
        let exts = [ash::ext::debug_utils::NAME.as_ptr(), ash::ext::validation_features::NAME.as_ptr()];
        let enables = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
        let mut vfeatures = vk::ValidationFeaturesEXT::default().enabled_validation_features(&enables);
        let app = vk::ApplicationInfo::default().api_version(vk::API_VERSION_1_3);
        let mut info =
            vk::InstanceCreateInfo::default().application_info(&app).enabled_extension_names(&exts[..1]);
        if validation {
            info = info.enabled_layer_names(&layers).enabled_extension_names(&exts).push_next(&mut vfeatures);
        }
        // SAFETY: valid create info; all pointers outlive the call.
        let instance = unsafe { entry.create_instance(&info, None) }.expect("host instance");
        let debug = ash::ext::debug_utils::Instance::new(&entry, &instance);
        let messages = Box::new(Mutex::new(Vec::new()));
        let messenger_info = vk::DebugUtilsMessengerCreateInfoEXT::default()
            .message_severity(
                vk::DebugUtilsMessageSeverityFlagsEXT::WARNING | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
            )
            .message_type(
                vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                    | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
            )
            .pfn_user_callback(Some(host_callback))
            .user_data(&*messages as *const Mutex<Vec<String>> as *mut c_void);
        // SAFETY: the instance has VK_EXT_debug_utils; the user data outlives the messenger.
        let messenger =
            unsafe { debug.create_debug_utils_messenger(&messenger_info, None) }.expect("messenger");
        // SAFETY: live instance.
        let physical = unsafe { instance.enumerate_physical_devices() }.expect("devices")[0];
        // SAFETY: `physical` belongs to the instance.
        let families = unsafe { instance.get_physical_device_queue_family_properties(physical) };
        // A graphics + compute family when there is one (an engine's main queue), else compute.
        let both = vk::QueueFlags::GRAPHICS | vk::QueueFlags::COMPUTE;
        let family = families
            .iter()
            .position(|f| f.queue_flags.contains(both))
            .or_else(|| families.iter().position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE)))
            .expect("compute") as u32;
        let priorities = [1.0f32];
        let queues =
            [vk::DeviceQueueCreateInfo::default().queue_family_index(family).queue_priorities(&priorities)];
        let base = vk::PhysicalDeviceFeatures::default().shader_int64(features.shader_int64);
        let mut v12 = vk::PhysicalDeviceVulkan12Features::default()
            .buffer_device_address(features.buffer_device_address);
        let device_info = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queues)
            .enabled_features(&base)
            .push_next(&mut v12);
        // SAFETY: valid create info; lavapipe supports both features (bufferDeviceAddress is
        // Vulkan 1.2 core).
        let device = unsafe { instance.create_device(physical, &device_info, None) }.expect("host device");
        // SAFETY: family/index 0 were requested.
        let queue = unsafe { device.get_device_queue(family, 0) };
        let features = OptionalFeatures {
            shader_int64: features.shader_int64,
            buffer_device_address: features.buffer_device_address,
            ..Default::default()
        };
        HostVulkan { entry, instance, debug, messenger, messages, physical, family, device, queue, features }
    }

    /// What esvo borrows: the host's handles and the features it enabled.
    pub fn lend(&self) -> BorrowedDevice {
        BorrowedDevice {
            entry: self.entry.clone(),
            instance: self.instance.clone(),
            physical_device: self.physical,
            device: self.device.clone(),
            queue_family_index: self.family,
            queue: self.queue,
            debug_utils: true,
            enabled_features: self.features,
        }
    }

    /// A 2D image of `format` and `usage` with its memory and a view of `aspect`.
    pub fn create_image(
        &self,
        width: u32,
        height: u32,
        format: vk::Format,
        usage: vk::ImageUsageFlags,
        aspect: vk::ImageAspectFlags,
    ) -> (vk::Image, vk::DeviceMemory, vk::ImageView) {
        let info = vk::ImageCreateInfo::default()
            .image_type(vk::ImageType::TYPE_2D)
            .format(format)
            .extent(vk::Extent3D { width, height, depth: 1 })
            .mip_levels(1)
            .array_layers(1)
            .samples(vk::SampleCountFlags::TYPE_1)
            .tiling(vk::ImageTiling::OPTIMAL)
            .usage(usage)
            .initial_layout(vk::ImageLayout::UNDEFINED);
        let d = &self.device;
        // SAFETY: valid create info on the host's device.
        let image = unsafe { d.create_image(&info, None) }.expect("image");
        // SAFETY: the physical device belongs to the instance; the image is live.
        let (props, req) = unsafe {
            (
                self.instance.get_physical_device_memory_properties(self.physical),
                d.get_image_memory_requirements(image),
            )
        };
        let alloc = vk::MemoryAllocateInfo::default().allocation_size(req.size).memory_type_index(
            find_memory(&props, req.memory_type_bits, vk::MemoryPropertyFlags::DEVICE_LOCAL),
        );
        // SAFETY: a memory type the image accepts, bound once.
        let memory = unsafe { d.allocate_memory(&alloc, None) }.expect("image memory");
        // SAFETY: unbound image, fresh memory of a matching type and size.
        unsafe { d.bind_image_memory(image, memory, 0) }.expect("bind image");
        let range = vk::ImageSubresourceRange::default().aspect_mask(aspect).level_count(1).layer_count(1);
        let view_info = vk::ImageViewCreateInfo::default()
            .image(image)
            .view_type(vk::ImageViewType::TYPE_2D)
            .format(format)
            .subresource_range(range);
        // SAFETY: the image is bound; the view matches its format.
        let view = unsafe { d.create_image_view(&view_info, None) }.expect("view");
        (image, memory, view)
    }

    /// A host-visible, coherent buffer of `bytes` for copies into it.
    pub fn create_readback(&self, bytes: u64) -> (vk::Buffer, vk::DeviceMemory) {
        let d = &self.device;
        let info = vk::BufferCreateInfo::default().size(bytes).usage(vk::BufferUsageFlags::TRANSFER_DST);
        // SAFETY: valid create info.
        let buffer = unsafe { d.create_buffer(&info, None) }.expect("readback");
        // SAFETY: live objects of this instance and device.
        let (props, req) = unsafe {
            (
                self.instance.get_physical_device_memory_properties(self.physical),
                d.get_buffer_memory_requirements(buffer),
            )
        };
        let flags = vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
        let alloc = vk::MemoryAllocateInfo::default()
            .allocation_size(req.size)
            .memory_type_index(find_memory(&props, req.memory_type_bits, flags));
        // SAFETY: a host-visible type the buffer accepts.
        let memory = unsafe { d.allocate_memory(&alloc, None) }.expect("readback memory");
        // SAFETY: unbound buffer, fresh memory.
        unsafe { d.bind_buffer_memory(buffer, memory, 0) }.expect("bind buffer");
        (buffer, memory)
    }

    /// Records the host's side after an esvo frame: the colour `image` (left in `GENERAL` by
    /// the frame's compute writes) goes to `TRANSFER_SRC_OPTIMAL`, is copied whole into
    /// `readback`, and the copy is made visible to host reads once the submission completes.
    pub fn record_color_readback(
        &self,
        cmd: vk::CommandBuffer,
        image: vk::Image,
        readback: vk::Buffer,
        width: u32,
        height: u32,
    ) {
        let range = vk::ImageSubresourceRange::default()
            .aspect_mask(vk::ImageAspectFlags::COLOR)
            .level_count(1)
            .layer_count(1);
        let to_copy = vk::ImageMemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE)
            .dst_access_mask(vk::AccessFlags::TRANSFER_READ)
            .old_layout(vk::ImageLayout::GENERAL)
            .new_layout(vk::ImageLayout::TRANSFER_SRC_OPTIMAL)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(image)
            .subresource_range(range);
        let region = vk::BufferImageCopy::default()
            .image_subresource(
                vk::ImageSubresourceLayers::default().aspect_mask(vk::ImageAspectFlags::COLOR).layer_count(1),
            )
            .image_extent(vk::Extent3D { width, height, depth: 1 });
        let to_host = vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(vk::AccessFlags::HOST_READ);
        let d = &self.device;
        // SAFETY: `cmd` is recording on this device; the image and buffer are live host
        // objects of this device, and the buffer holds `width · height` texels.
        unsafe {
            d.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::PipelineStageFlags::TRANSFER,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &[to_copy],
            );
            d.cmd_copy_image_to_buffer(
                cmd,
                image,
                vk::ImageLayout::TRANSFER_SRC_OPTIMAL,
                readback,
                &[region],
            );
            d.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::TRANSFER,
                vk::PipelineStageFlags::HOST,
                vk::DependencyFlags::empty(),
                &[to_host],
                &[],
                &[],
            );
        }
    }

    /// The first `bytes` of host-visible coherent `memory` (the GPU is done writing it).
    pub fn read_memory(&self, memory: vk::DeviceMemory, bytes: u64) -> Vec<u8> {
        // SAFETY: host-visible coherent memory not mapped elsewhere; the writes completed
        // (the caller waited for their fence).
        unsafe {
            let ptr = self.device.map_memory(memory, 0, bytes, vk::MemoryMapFlags::empty()).expect("map");
            let v = std::slice::from_raw_parts(ptr as *const u8, bytes as usize).to_vec();
            self.device.unmap_memory(memory);
            v
        }
    }

    /// Destroys the device, the messenger and the instance (after every object made on
    /// them, esvo's included) and returns what the host's messenger collected.
    pub fn destroy(self) -> Vec<String> {
        // SAFETY: nothing uses the device any more; children before parents, each once.
        unsafe {
            self.device.destroy_device(None);
            self.debug.destroy_debug_utils_messenger(self.messenger, None);
            self.instance.destroy_instance(None);
        }
        self.messages.lock().map(|m| m.clone()).unwrap_or_default()
    }
}

/// What the host got back.
pub struct HostFrame {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// The host image read back, RGBA8, row 0 at the top.
    pub rgba: Vec<u8>,
    /// Validation messages esvo's own messenger collected while it lived.
    pub esvo_messages: Vec<String>,
    /// Messages of the host's messenger, which outlived esvo (vkDestroyDevice included).
    pub host_messages: Vec<String>,
}

fn find_memory(props: &vk::PhysicalDeviceMemoryProperties, bits: u32, flags: vk::MemoryPropertyFlags) -> u32 {
    (0..props.memory_type_count)
        .find(|&i| bits & (1 << i) != 0 && props.memory_types[i as usize].property_flags.contains(flags))
        .expect("a matching memory type")
}

/// The whole host: create, lend, record, submit, read back, tear down.
pub fn run_host(width: u32, height: u32, validation: bool) -> HostFrame {
    // ---- The host's instance and device (Vulkan 1.2+, bufferDeviceAddress enabled). ----
    let host =
        HostVulkan::new(validation, OptionalFeatures { buffer_device_address: true, ..Default::default() });
    let (device, queue, family) = (host.device.clone(), host.queue, host.family);
    // SAFETY: `physical` belongs to the instance.
    let mem_props = unsafe { host.instance.get_physical_device_memory_properties(host.physical) };

    // ---- The host's output image (RGBA8, STORAGE usage) and a readback buffer. ----
    let image_info = vk::ImageCreateInfo::default()
        .image_type(vk::ImageType::TYPE_2D)
        .format(vk::Format::R8G8B8A8_UNORM)
        .extent(vk::Extent3D { width, height, depth: 1 })
        .mip_levels(1)
        .array_layers(1)
        .samples(vk::SampleCountFlags::TYPE_1)
        .tiling(vk::ImageTiling::OPTIMAL)
        .usage(vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC)
        .initial_layout(vk::ImageLayout::UNDEFINED);
    // SAFETY: valid create info.
    let image = unsafe { device.create_image(&image_info, None) }.expect("image");
    // SAFETY: live image.
    let req = unsafe { device.get_image_memory_requirements(image) };
    let alloc = vk::MemoryAllocateInfo::default().allocation_size(req.size).memory_type_index(find_memory(
        &mem_props,
        req.memory_type_bits,
        vk::MemoryPropertyFlags::DEVICE_LOCAL,
    ));
    // SAFETY: a memory type the image accepts; bound once below.
    let image_memory = unsafe { device.allocate_memory(&alloc, None) }.expect("image memory");
    // SAFETY: unbound image, fresh memory of a matching type and size.
    unsafe { device.bind_image_memory(image, image_memory, 0) }.expect("bind image");
    let range = vk::ImageSubresourceRange::default()
        .aspect_mask(vk::ImageAspectFlags::COLOR)
        .level_count(1)
        .layer_count(1);
    let view_info = vk::ImageViewCreateInfo::default()
        .image(image)
        .view_type(vk::ImageViewType::TYPE_2D)
        .format(vk::Format::R8G8B8A8_UNORM)
        .subresource_range(range);
    // SAFETY: the image is bound; the view matches its format.
    let view = unsafe { device.create_image_view(&view_info, None) }.expect("view");
    let bytes = width as u64 * height as u64 * 4;
    let buf_info = vk::BufferCreateInfo::default().size(bytes).usage(vk::BufferUsageFlags::TRANSFER_DST);
    // SAFETY: valid create info.
    let readback = unsafe { device.create_buffer(&buf_info, None) }.expect("readback");
    // SAFETY: live buffer.
    let breq = unsafe { device.get_buffer_memory_requirements(readback) };
    let host_flags = vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
    let balloc = vk::MemoryAllocateInfo::default().allocation_size(breq.size).memory_type_index(find_memory(
        &mem_props,
        breq.memory_type_bits,
        host_flags,
    ));
    // SAFETY: a host-visible type the buffer accepts.
    let readback_memory = unsafe { device.allocate_memory(&balloc, None) }.expect("readback memory");
    // SAFETY: unbound buffer, fresh memory.
    unsafe { device.bind_buffer_memory(readback, readback_memory, 0) }.expect("bind buffer");

    // ---- The host's command pool, command buffer and fence. ----
    let pool_info = vk::CommandPoolCreateInfo::default().queue_family_index(family);
    // SAFETY: valid create info.
    let pool = unsafe { device.create_command_pool(&pool_info, None) }.expect("pool");
    let cmd_alloc = vk::CommandBufferAllocateInfo::default().command_pool(pool).command_buffer_count(1);
    // SAFETY: live pool.
    let cmd = unsafe { device.allocate_command_buffers(&cmd_alloc) }.expect("cmd")[0];
    // SAFETY: plain fence.
    let fence = unsafe { device.create_fence(&vk::FenceCreateInfo::default(), None) }.expect("fence");

    let esvo_messages;
    {
        // ---- Lend the device to esvo. ----
        let ctx = GpuContext::borrowed(host.lend(), &ContextOptions::default()).expect("borrow");

        // esvo objects: the scene (uploaded with esvo's own one-shot submissions on the
        // borrowed queue) and a renderer for the host image's size.
        let source = esvo::scene::by_name("default", 6).expect("scene");
        let octree = build(source.as_ref(), &BuildOptions { cube: source.cube(), ..Default::default() })
            .expect("build");
        let scene = GpuScene::upload(&ctx, &octree).expect("upload");
        let mut renderer = Renderer::new(&ctx, &scene, width, height, 4).expect("renderer");
        let settings = FrameSettings::new(source.camera());

        // ---- Record: host barrier, esvo's frame, host barrier, host copy. ----
        // SAFETY: fresh command buffer.
        unsafe { device.begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default()) }.expect("begin");
        let to_general = vk::ImageMemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::empty())
            .dst_access_mask(vk::AccessFlags::SHADER_WRITE)
            .old_layout(vk::ImageLayout::UNDEFINED)
            .new_layout(vk::ImageLayout::GENERAL)
            .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
            .image(image)
            .subresource_range(range);
        // SAFETY: recording; a barrier on the host's live image.
        unsafe {
            device.cmd_pipeline_barrier(
                cmd,
                vk::PipelineStageFlags::TOP_OF_PIPE,
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::DependencyFlags::empty(),
                &[],
                &[],
                &[to_general],
            )
        };
        {
            // SAFETY: `cmd` comes from the host's pool on the lent device and family, is
            // recording, and nothing else records into it while `rec` lives.
            let mut rec = unsafe { Recorder::from_raw(&ctx, cmd) };
            renderer
                .record(&mut rec, &scene, &settings, RenderTarget::HostView { view, width, height })
                .expect("record the esvo frame");
        }
        host.record_color_readback(cmd, image, readback, width, height);
        // SAFETY: the command buffer is recording.
        unsafe { device.end_command_buffer(cmd) }.expect("end");
        let cmds = [cmd];
        let submit = [vk::SubmitInfo::default().command_buffers(&cmds)];
        // SAFETY: the host owns the queue; esvo submits nothing concurrently.
        unsafe { device.queue_submit(queue, &submit, fence) }.expect("submit");
        // SAFETY: live fence.
        unsafe { device.wait_for_fences(&[fence], true, 60_000_000_000) }.expect("wait");

        esvo_messages = ctx.take_validation_messages();
        // esvo's objects go before the host device (the frame has finished: fence waited).
        drop(renderer);
        drop(scene);
        drop(ctx);
    }

    // ---- Read back, then the host destroys what it created, children first. ----
    // SAFETY: host-visible coherent memory, the copy finished (fence), mapped once.
    let rgba = unsafe {
        let ptr = device.map_memory(readback_memory, 0, bytes, vk::MemoryMapFlags::empty()).expect("map");
        let v = std::slice::from_raw_parts(ptr as *const u8, bytes as usize).to_vec();
        device.unmap_memory(readback_memory);
        v
    };
    // SAFETY: nothing uses these objects any more; each is destroyed once.
    unsafe {
        device.destroy_fence(fence, None);
        device.destroy_command_pool(pool, None);
        device.destroy_buffer(readback, None);
        device.free_memory(readback_memory, None);
        device.destroy_image_view(view, None);
        device.destroy_image(image, None);
        device.free_memory(image_memory, None);
    }
    let host_messages = host.destroy();
    HostFrame { width, height, rgba, esvo_messages, host_messages }
}

#[allow(dead_code)]
fn main() {
    let frame = run_host(320, 240, false);
    let img = image::RgbaImage::from_raw(frame.width, frame.height, frame.rgba).expect("pixels");
    img.save("embed.png").expect("write embed.png");
    println!("wrote embed.png ({}x{})", frame.width, frame.height);
}
