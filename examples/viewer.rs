//! An interactive viewer built only on esvo's public embedding API: an X11 window with a
//! Vulkan swapchain (`VK_KHR_xlib_surface`), owned by this program; esvo borrows the
//! device, records each frame into the viewer's command buffer and writes the viewer's
//! RGBA8 image, which the viewer blits into the swapchain image and presents.
//!
//! ```text
//! cargo run --release --example viewer -- [FILE.esvo | --scene NAME[:DEPTH]] [--size WxH]
//!     [--camera SPEC] [--frames N] [--screenshot PATH.png] [--display NAME]
//! ```
//!
//! Keys: W/A/S/D fly, Q/E down/up, Shift faster, drag with the left button (or the arrow
//! keys) to look, 1-5 shading (full, albedo, normal, depth, iterations), B binning (none,
//! octant, direction, sort, tile), R the scene's camera again, Esc quits. The title bar is
//! the HUD: Mrays/s, mean iterations per primary ray, GPU frame time, modes.
//!
//! `--frames N` quits after N frames; `--screenshot PATH` writes the first frame as the
//! swapchain image holds it (copied before it is presented). `tests/it/viewer.rs` runs it
//! under Xvfb and compares that frame with esvo's headless render of the same camera.

// Plays the host application: raw Xlib and Vulkan calls are `unsafe` by nature; each
// states why it is sound.
#![allow(unsafe_code)]

use esvo::format::{self, BuildOptions};
use esvo::gpu::ash::{self, vk};
use esvo::gpu::{BorrowedDevice, ContextOptions, GpuContext, OptionalFeatures, QueryKind, Recorder};
use esvo::render::binning::{BinningConfig, BinningMode};
use esvo::render::{Camera, FrameSettings, FrameTimings, GpuScene, RenderTarget, Renderer, ShadingMode};
use std::ffi::{c_void, CString};
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::{Duration, Instant};
use x11_dl::xlib;

type Error = Box<dyn std::error::Error>;

/// Where the octree comes from.
#[derive(Clone, Debug)]
pub enum SceneChoice {
    /// An `.esvo` file.
    File(PathBuf),
    /// A built-in scene at a depth (0: its default).
    Builtin(String, u32),
}

/// What to show and for how long.
#[derive(Clone, Debug)]
pub struct Options {
    /// The X display (`None`: `$DISPLAY`).
    pub display: Option<String>,
    /// Window size in pixels.
    pub width: u32,
    /// Window height in pixels.
    pub height: u32,
    /// The scene.
    pub scene: SceneChoice,
    /// The camera (`None`: the scene's own, as `esvo render` picks it).
    pub camera: Option<Camera>,
    /// Quit after this many frames (`None`: when the window closes or Esc).
    pub frames: Option<u32>,
    /// Write the first frame (read from the swapchain image) to this PNG.
    pub screenshot: Option<PathBuf>,
    /// The Khronos validation layer (with synchronization validation) and a messenger.
    pub validation: bool,
}

/// What a run produced.
pub struct Report {
    /// The swapchain's size.
    pub width: u32,
    /// The swapchain's height.
    pub height: u32,
    /// The first frame as the swapchain image held it, RGBA8, row 0 at the top.
    pub first_frame: Vec<u8>,
    /// The settings of the first frame.
    pub first_settings: FrameSettings,
    /// Frames presented.
    pub frames: u32,
    /// The last HUD line.
    pub hud: String,
    /// Validation messages (the viewer's messenger, which outlives esvo's, and esvo's).
    pub messages: Vec<String>,
}

// ---------------------------------------------------------------------------------------
// The window (Xlib).

struct Window {
    x: xlib::Xlib,
    display: *mut xlib::Display,
    window: xlib::Window,
    wm_delete: xlib::Atom,
}

impl Window {
    fn open(display: Option<&str>, width: u32, height: u32) -> Result<Self, Error> {
        let x = xlib::Xlib::open().map_err(|e| format!("cannot load libX11: {e}"))?;
        let name = display.map(CString::new).transpose()?;
        // SAFETY: NULL or a NUL-terminated display name.
        let dpy = unsafe { (x.XOpenDisplay)(name.as_ref().map_or(std::ptr::null(), |n| n.as_ptr())) };
        if dpy.is_null() {
            let shown = display.map(str::to_string).or_else(|| std::env::var("DISPLAY").ok());
            return Err(format!(
                "cannot open the X display {}",
                shown.as_deref().unwrap_or("(DISPLAY unset)")
            )
            .into());
        }
        // SAFETY: a live display; the window is a child of its root.
        unsafe {
            let root = (x.XDefaultRootWindow)(dpy);
            let window = (x.XCreateSimpleWindow)(dpy, root, 0, 0, width, height, 0, 0, 0);
            let mask = xlib::KeyPressMask
                | xlib::KeyReleaseMask
                | xlib::ButtonPressMask
                | xlib::ButtonReleaseMask
                | xlib::PointerMotionMask
                | xlib::StructureNotifyMask;
            (x.XSelectInput)(dpy, window, mask);
            let mut wm_delete = (x.XInternAtom)(dpy, c"WM_DELETE_WINDOW".as_ptr(), xlib::False);
            (x.XSetWMProtocols)(dpy, window, &mut wm_delete, 1);
            (x.XStoreName)(dpy, window, c"esvo viewer".as_ptr());
            (x.XMapWindow)(dpy, window);
            (x.XSync)(dpy, xlib::False);
            Ok(Window { x, display: dpy, window, wm_delete })
        }
    }

    fn set_title(&self, title: &str) {
        if let Ok(t) = CString::new(title) {
            // SAFETY: live display and window; the string outlives the call.
            unsafe {
                (self.x.XStoreName)(self.display, self.window, t.as_ptr());
                (self.x.XFlush)(self.display);
            }
        }
    }

    /// Every pending event, applied to `input`.
    fn poll(&self, input: &mut Input) {
        // SAFETY: live display; XNextEvent fills the event it is given.
        unsafe {
            while (self.x.XPending)(self.display) > 0 {
                let mut ev: xlib::XEvent = std::mem::zeroed();
                (self.x.XNextEvent)(self.display, &mut ev);
                match ev.get_type() {
                    xlib::KeyPress | xlib::KeyRelease => {
                        let sym = (self.x.XLookupKeysym)(&mut ev.key, 0) as u32;
                        input.key(sym, ev.get_type() == xlib::KeyPress);
                    }
                    xlib::ButtonPress | xlib::ButtonRelease if ev.button.button == 1 => {
                        input.dragging = ev.get_type() == xlib::ButtonPress;
                        input.last_mouse = Some((ev.button.x, ev.button.y));
                    }
                    xlib::MotionNotify => {
                        let (mx, my) = (ev.motion.x, ev.motion.y);
                        if input.dragging {
                            if let Some((lx, ly)) = input.last_mouse {
                                input.look.0 += (mx - lx) as f32;
                                input.look.1 += (my - ly) as f32;
                            }
                        }
                        input.last_mouse = Some((mx, my));
                    }
                    xlib::ClientMessage
                        if ev.client_message.data.get_long(0) as xlib::Atom == self.wm_delete =>
                    {
                        input.quit = true;
                    }
                    _ => {}
                }
            }
        }
    }
}

impl Drop for Window {
    fn drop(&mut self) {
        // SAFETY: created in `open`, destroyed once, after the surface that used it.
        unsafe {
            (self.x.XDestroyWindow)(self.display, self.window);
            (self.x.XCloseDisplay)(self.display);
        }
    }
}

// ---------------------------------------------------------------------------------------
// Input and the fly camera.

/// Keys held and pressed, mouse movement, and whether to quit.
#[derive(Default)]
pub struct Input {
    held: std::collections::HashSet<u32>,
    dragging: bool,
    last_mouse: Option<(i32, i32)>,
    /// Mouse movement (pixels) since the last frame.
    pub look: (f32, f32),
    /// Keys pressed since the last frame.
    pressed: Vec<u32>,
    quit: bool,
}

impl Input {
    /// A key (an Xlib key symbol) went down or up.
    pub fn key(&mut self, sym: u32, down: bool) {
        if down {
            if self.held.insert(sym) {
                self.pressed.push(sym);
            }
        } else {
            self.held.remove(&sym);
        }
    }
    fn holds(&self, sym: u32) -> bool {
        self.held.contains(&sym)
    }
}

/// Moves `camera` by the held keys and the mouse: eye and target move together; looking
/// turns the target about the eye. The camera is untouched while there is no input, so the
/// first frame is exactly the requested camera.
pub fn fly(camera: &mut Camera, input: &mut Input, dt: f32, scale: f32) {
    use glam::Vec3;
    use x11_dl::keysym::*;
    let mut look = std::mem::take(&mut input.look);
    let turn = 90.0 * dt; // degrees per second on the arrow keys
    for (sym, dx, dy) in [(XK_Left, -1.0, 0.0), (XK_Right, 1.0, 0.0), (XK_Up, 0.0, -1.0), (XK_Down, 0.0, 1.0)]
    {
        if input.holds(sym) {
            look.0 += dx * turn / 0.2;
            look.1 += dy * turn / 0.2;
        }
    }
    let fwd = (camera.target - camera.eye).normalize_or_zero();
    let up = camera.up.normalize_or_zero();
    let right = fwd.cross(up).normalize_or_zero();
    let mut moved = Vec3::ZERO;
    for (sym, dir) in [(XK_w, fwd), (XK_s, -fwd), (XK_d, right), (XK_a, -right), (XK_e, up), (XK_q, -up)] {
        if input.holds(sym) {
            moved += dir;
        }
    }
    let fast = if input.holds(XK_Shift_L) || input.holds(XK_Shift_R) { 4.0 } else { 1.0 };
    let step = moved * (0.5 * scale * fast * dt);
    if look != (0.0, 0.0) {
        let dist = (camera.target - camera.eye).length();
        // 0.2 degrees per pixel of mouse movement.
        let yaw = glam::Quat::from_axis_angle(up, (-look.0 * 0.2).to_radians());
        let pitched = glam::Quat::from_axis_angle(right, (-look.1 * 0.2).to_radians()) * fwd;
        // Keep away from the poles, where `up` and the view would be parallel.
        let dir = if pitched.dot(up).abs() < 0.99 { pitched } else { fwd };
        camera.target = camera.eye + (yaw * dir).normalize() * dist;
    }
    if step != Vec3::ZERO {
        camera.eye += step;
        camera.target += step;
    }
}

// ---------------------------------------------------------------------------------------
// The host's Vulkan: instance, surface, device, swapchain.

unsafe extern "system" fn on_message(
    _severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    _kind: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: the layer passes valid callback data for the duration of the call.
    let text = unsafe { data.as_ref().and_then(|d| d.message_as_c_str()) }
        .map(|m| m.to_string_lossy().into_owned())
        .unwrap_or_default();
    // SAFETY: `user` is the boxed list owned by `Host`, which outlives the messenger.
    if let Some(list) = unsafe { (user as *const Mutex<Vec<String>>).as_ref() } {
        if let Ok(mut l) = list.lock() {
            l.push(text);
        }
    }
    vk::FALSE
}

struct Host {
    entry: ash::Entry,
    instance: ash::Instance,
    debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    messages: Box<Mutex<Vec<String>>>,
    surface_fn: ash::khr::surface::Instance,
    surface: vk::SurfaceKHR,
    physical: vk::PhysicalDevice,
    family: u32,
    device: ash::Device,
    queue: vk::Queue,
    swapchain_fn: ash::khr::swapchain::Device,
    mem: vk::PhysicalDeviceMemoryProperties,
}

impl Host {
    fn new(window: &Window, validation: bool) -> Result<Self, Error> {
        // SAFETY: loading the system's Vulkan loader.
        let entry = unsafe { ash::Entry::load() }?;
        let mut exts = vec![
            ash::khr::surface::NAME.as_ptr(),
            ash::khr::xlib_surface::NAME.as_ptr(),
            ash::ext::debug_utils::NAME.as_ptr(),
        ];
        let layers = [c"VK_LAYER_KHRONOS_validation".as_ptr()];
        let enables = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
        let mut vfeatures = vk::ValidationFeaturesEXT::default().enabled_validation_features(&enables);
        let app =
            vk::ApplicationInfo::default().application_name(c"esvo viewer").api_version(vk::API_VERSION_1_3);
        let mut info = vk::InstanceCreateInfo::default().application_info(&app);
        if validation {
            exts.push(ash::ext::validation_features::NAME.as_ptr());
            info = info.enabled_layer_names(&layers).push_next(&mut vfeatures);
        }
        info = info.enabled_extension_names(&exts);
        // SAFETY: valid create info; every pointer outlives the call.
        let instance = unsafe { entry.create_instance(&info, None) }?;
        let messages = Box::new(Mutex::new(Vec::new()));
        let debug = if validation {
            let d = ash::ext::debug_utils::Instance::new(&entry, &instance);
            let mi = vk::DebugUtilsMessengerCreateInfoEXT::default()
                .message_severity(
                    vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                        | vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
                )
                .message_type(vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION)
                .pfn_user_callback(Some(on_message))
                .user_data(&*messages as *const Mutex<Vec<String>> as *mut c_void);
            // SAFETY: the instance has VK_EXT_debug_utils; the list outlives the messenger.
            let m = unsafe { d.create_debug_utils_messenger(&mi, None) }?;
            Some((d, m))
        } else {
            None
        };
        let surface_fn = ash::khr::surface::Instance::new(&entry, &instance);
        let xlib_fn = ash::khr::xlib_surface::Instance::new(&entry, &instance);
        let si = vk::XlibSurfaceCreateInfoKHR::default().dpy(window.display.cast()).window(window.window);
        // SAFETY: a live display and window, destroyed after the surface.
        let surface = unsafe { xlib_fn.create_xlib_surface(&si, None) }?;
        // The first device with a queue that computes, blits (graphics) and presents.
        // SAFETY: live instance.
        let physicals = unsafe { instance.enumerate_physical_devices() }?;
        let mut pick = None;
        for &pd in &physicals {
            // SAFETY: `pd` belongs to the instance.
            let families = unsafe { instance.get_physical_device_queue_family_properties(pd) };
            for (i, f) in families.iter().enumerate() {
                let flags = vk::QueueFlags::COMPUTE | vk::QueueFlags::GRAPHICS;
                // SAFETY: live device, family and surface.
                let present =
                    unsafe { surface_fn.get_physical_device_surface_support(pd, i as u32, surface) }
                        .unwrap_or(false);
                if pick.is_none() && f.queue_flags.contains(flags) && present {
                    pick = Some((pd, i as u32));
                }
            }
        }
        let (physical, family) = pick.ok_or("no Vulkan device can compute and present to this window")?;
        let priorities = [1.0f32];
        let queues =
            [vk::DeviceQueueCreateInfo::default().queue_family_index(family).queue_priorities(&priorities)];
        let dev_exts = [ash::khr::swapchain::NAME.as_ptr()];
        let mut v12 = vk::PhysicalDeviceVulkan12Features::default().buffer_device_address(true);
        let di = vk::DeviceCreateInfo::default()
            .queue_create_infos(&queues)
            .enabled_extension_names(&dev_exts)
            .push_next(&mut v12);
        // SAFETY: valid create info (bufferDeviceAddress is Vulkan 1.2 core).
        let device = unsafe { instance.create_device(physical, &di, None) }?;
        // SAFETY: family/index 0 was requested.
        let queue = unsafe { device.get_device_queue(family, 0) };
        let swapchain_fn = ash::khr::swapchain::Device::new(&instance, &device);
        // SAFETY: live physical device.
        let mem = unsafe { instance.get_physical_device_memory_properties(physical) };
        Ok(Host {
            entry,
            instance,
            debug,
            messages,
            surface_fn,
            surface,
            physical,
            family,
            device,
            queue,
            swapchain_fn,
            mem,
        })
    }

    fn lend(&self) -> BorrowedDevice {
        BorrowedDevice {
            entry: self.entry.clone(),
            instance: self.instance.clone(),
            physical_device: self.physical,
            device: self.device.clone(),
            queue_family_index: self.family,
            queue: self.queue,
            debug_utils: true,
            enabled_features: OptionalFeatures { buffer_device_address: true, ..Default::default() },
        }
    }

    fn memory_type(&self, bits: u32, flags: vk::MemoryPropertyFlags) -> Result<u32, Error> {
        (0..self.mem.memory_type_count)
            .find(|&i| {
                bits & (1 << i) != 0 && self.mem.memory_types[i as usize].property_flags.contains(flags)
            })
            .ok_or_else(|| "no matching memory type".into())
    }

    /// Destroys the device, surface, messenger and instance; returns the messages.
    fn destroy(self) -> Vec<String> {
        // SAFETY: everything made on the device is gone (the caller waited for idle and
        // dropped esvo's objects and the swapchain); parents after children, each once.
        unsafe {
            self.device.destroy_device(None);
            self.surface_fn.destroy_surface(self.surface, None);
            if let Some((d, m)) = &self.debug {
                d.destroy_debug_utils_messenger(*m, None);
            }
            self.instance.destroy_instance(None);
        }
        self.messages.lock().map(|m| m.clone()).unwrap_or_default()
    }
}

/// The swapchain and the RGBA8 storage image esvo writes, of one size.
struct Frames {
    swapchain: vk::SwapchainKHR,
    images: Vec<vk::Image>,
    format: vk::Format,
    width: u32,
    height: u32,
    target: vk::Image,
    target_memory: vk::DeviceMemory,
    target_view: vk::ImageView,
    /// Signalled by each image's last submission, waited for by its present.
    rendered: Vec<vk::Semaphore>,
}

const COLOR: vk::ImageSubresourceRange = vk::ImageSubresourceRange {
    aspect_mask: vk::ImageAspectFlags::COLOR,
    base_mip_level: 0,
    level_count: 1,
    base_array_layer: 0,
    layer_count: 1,
};

impl Frames {
    fn new(host: &Host, want: (u32, u32)) -> Result<Self, Error> {
        let (sf, dev) = (&host.surface_fn, &host.device);
        // SAFETY: live physical device and surface.
        let caps = unsafe { sf.get_physical_device_surface_capabilities(host.physical, host.surface) }?;
        // SAFETY: as above.
        let formats = unsafe { sf.get_physical_device_surface_formats(host.physical, host.surface) }?;
        // A UNORM format, so that the blit copies esvo's bytes unchanged (an sRGB one
        // would encode them a second time).
        let format = formats
            .iter()
            .find(|f| matches!(f.format, vk::Format::B8G8R8A8_UNORM | vk::Format::R8G8B8A8_UNORM))
            .copied()
            .ok_or("the surface offers no B8G8R8A8_UNORM or R8G8B8A8_UNORM format")?;
        let extent = if caps.current_extent.width != u32::MAX {
            caps.current_extent
        } else {
            vk::Extent2D { width: want.0, height: want.1 }
        };
        let usage = vk::ImageUsageFlags::TRANSFER_DST | vk::ImageUsageFlags::TRANSFER_SRC;
        if !caps.supported_usage_flags.contains(usage) {
            return Err("the swapchain images cannot be blitted to and copied from".into());
        }
        let mut count = caps.min_image_count + 1;
        if caps.max_image_count != 0 {
            count = count.min(caps.max_image_count);
        }
        let info = vk::SwapchainCreateInfoKHR::default()
            .surface(host.surface)
            .min_image_count(count)
            .image_format(format.format)
            .image_color_space(format.color_space)
            .image_extent(extent)
            .image_array_layers(1)
            .image_usage(usage)
            .image_sharing_mode(vk::SharingMode::EXCLUSIVE)
            .pre_transform(caps.current_transform)
            .composite_alpha(vk::CompositeAlphaFlagsKHR::OPAQUE)
            .present_mode(vk::PresentModeKHR::FIFO)
            .clipped(true);
        // SAFETY: valid create info for this surface.
        let swapchain = unsafe { host.swapchain_fn.create_swapchain(&info, None) }?;
        // SAFETY: live swapchain.
        let images = unsafe { host.swapchain_fn.get_swapchain_images(swapchain) }?;
        let (width, height) = (extent.width, extent.height);
        let ii = vk::ImageCreateInfo::default()
            .image_type(vk::ImageType::TYPE_2D)
            .format(vk::Format::R8G8B8A8_UNORM)
            .extent(vk::Extent3D { width, height, depth: 1 })
            .mip_levels(1)
            .array_layers(1)
            .samples(vk::SampleCountFlags::TYPE_1)
            .tiling(vk::ImageTiling::OPTIMAL)
            .usage(vk::ImageUsageFlags::STORAGE | vk::ImageUsageFlags::TRANSFER_SRC);
        // SAFETY: valid create info.
        let target = unsafe { dev.create_image(&ii, None) }?;
        // SAFETY: live image.
        let req = unsafe { dev.get_image_memory_requirements(target) };
        let ai = vk::MemoryAllocateInfo::default().allocation_size(req.size).memory_type_index(
            host.memory_type(req.memory_type_bits, vk::MemoryPropertyFlags::DEVICE_LOCAL)?,
        );
        // SAFETY: a type the image accepts; bound once.
        let target_memory = unsafe { dev.allocate_memory(&ai, None) }?;
        // SAFETY: fresh image and memory.
        unsafe { dev.bind_image_memory(target, target_memory, 0) }?;
        let vi = vk::ImageViewCreateInfo::default()
            .image(target)
            .view_type(vk::ImageViewType::TYPE_2D)
            .format(vk::Format::R8G8B8A8_UNORM)
            .subresource_range(COLOR);
        // SAFETY: bound image of that format.
        let target_view = unsafe { dev.create_image_view(&vi, None) }?;
        let mut rendered = Vec::new();
        for _ in &images {
            // SAFETY: plain semaphore.
            rendered.push(unsafe { dev.create_semaphore(&vk::SemaphoreCreateInfo::default(), None) }?);
        }
        Ok(Frames {
            swapchain,
            images,
            format: format.format,
            width,
            height,
            target,
            target_memory,
            target_view,
            rendered,
        })
    }

    fn destroy(&self, host: &Host) {
        // SAFETY: the device is idle; each object is destroyed once.
        unsafe {
            for s in &self.rendered {
                host.device.destroy_semaphore(*s, None);
            }
            host.device.destroy_image_view(self.target_view, None);
            host.device.destroy_image(self.target, None);
            host.device.free_memory(self.target_memory, None);
            host.swapchain_fn.destroy_swapchain(self.swapchain, None);
        }
    }
}

/// A host-visible buffer the screenshot is copied into.
struct Readback {
    buffer: vk::Buffer,
    memory: vk::DeviceMemory,
    bytes: u64,
}

impl Readback {
    fn new(host: &Host, bytes: u64) -> Result<Self, Error> {
        let bi = vk::BufferCreateInfo::default().size(bytes).usage(vk::BufferUsageFlags::TRANSFER_DST);
        // SAFETY: valid create info.
        let buffer = unsafe { host.device.create_buffer(&bi, None) }?;
        // SAFETY: live buffer.
        let req = unsafe { host.device.get_buffer_memory_requirements(buffer) };
        let flags = vk::MemoryPropertyFlags::HOST_VISIBLE | vk::MemoryPropertyFlags::HOST_COHERENT;
        let ai = vk::MemoryAllocateInfo::default()
            .allocation_size(req.size)
            .memory_type_index(host.memory_type(req.memory_type_bits, flags)?);
        // SAFETY: a host-visible type the buffer accepts.
        let memory = unsafe { host.device.allocate_memory(&ai, None) }?;
        // SAFETY: fresh buffer and memory.
        unsafe { host.device.bind_buffer_memory(buffer, memory, 0) }?;
        Ok(Readback { buffer, memory, bytes })
    }

    /// The bytes, once the copy's submission has finished.
    fn read(&self, host: &Host) -> Result<Vec<u8>, Error> {
        // SAFETY: host-coherent memory, not in use by the device (fence waited).
        unsafe {
            let p = host.device.map_memory(self.memory, 0, self.bytes, vk::MemoryMapFlags::empty())?;
            let v = std::slice::from_raw_parts(p as *const u8, self.bytes as usize).to_vec();
            host.device.unmap_memory(self.memory);
            Ok(v)
        }
    }

    fn destroy(&self, host: &Host) {
        // SAFETY: idle; destroyed once.
        unsafe {
            host.device.destroy_buffer(self.buffer, None);
            host.device.free_memory(self.memory, None);
        }
    }
}

fn image_barrier(
    dev: &ash::Device,
    cmd: vk::CommandBuffer,
    image: vk::Image,
    (src_stage, src_access, old): (vk::PipelineStageFlags, vk::AccessFlags, vk::ImageLayout),
    (dst_stage, dst_access, new): (vk::PipelineStageFlags, vk::AccessFlags, vk::ImageLayout),
) {
    let b = vk::ImageMemoryBarrier::default()
        .src_access_mask(src_access)
        .dst_access_mask(dst_access)
        .old_layout(old)
        .new_layout(new)
        .src_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
        .dst_queue_family_index(vk::QUEUE_FAMILY_IGNORED)
        .image(image)
        .subresource_range(COLOR);
    // SAFETY: `cmd` is recording; `image` is live.
    unsafe {
        dev.cmd_pipeline_barrier(cmd, src_stage, dst_stage, vk::DependencyFlags::empty(), &[], &[], &[b])
    };
}

// ---------------------------------------------------------------------------------------
// The viewer.

const SHADINGS: [(ShadingMode, &str); 5] = [
    (ShadingMode::Full, "full"),
    (ShadingMode::Albedo, "albedo"),
    (ShadingMode::Normal, "normal"),
    (ShadingMode::Depth, "depth"),
    (ShadingMode::Iterations, "iterations"),
];

/// The octree of `choice` and the camera `esvo render` would use for it.
fn load(choice: &SceneChoice) -> Result<(format::ValidOctree, Camera), Error> {
    match choice {
        SceneChoice::File(path) => {
            let octree = format::file::load(path)?;
            let cam = match esvo::scene::by_name(&octree.source, octree.depth) {
                Ok(s) if s.cube() == octree.cube => s.camera(),
                _ => Camera::overview(octree.cube),
            };
            Ok((octree, cam))
        }
        SceneChoice::Builtin(name, depth) => {
            let entry = esvo::scene::entry(name)?;
            let depth = if *depth == 0 { entry.default_depth } else { *depth };
            let source = esvo::scene::by_name(name, depth)?;
            let options =
                BuildOptions { cube: source.cube(), source_name: name.clone(), ..Default::default() };
            let octree = format::build(source.as_ref(), &options)?.into_valid()?;
            Ok((octree, source.camera()))
        }
    }
}

/// Rays one frame traces (primary, and with full shading a shadow ray and the AO rays per
/// hit) and the mean iterations of its primary rays, from a standalone frame's G-buffer.
fn frame_stats(
    renderer: &mut Renderer,
    scene: &GpuScene,
    settings: &FrameSettings,
) -> Result<(f64, f64), Error> {
    let out = renderer.render(scene, settings)?;
    let hits = out.hits.iter().filter(|h| h.hit()).count() as f64;
    let primary = out.iterations.len() as f64;
    let secondary = if settings.shading == ShadingMode::Full {
        hits * (1.0 + settings.lighting.ao_rays as f64)
    } else {
        0.0
    };
    let iterations = out.iterations.iter().map(|&i| i as f64).sum::<f64>() / primary.max(1.0);
    Ok((primary + secondary, iterations))
}

/// Opens the window, renders until `options.frames` or the user quits, and tears everything
/// down in order (esvo's objects before the device they borrow).
pub fn run(options: &Options) -> Result<Report, Error> {
    let window = Window::open(options.display.as_deref(), options.width, options.height)?;
    let host = Host::new(&window, options.validation)?;
    let result = run_frames(&window, &host, options);
    // SAFETY: nothing of the run is executing any more.
    unsafe { host.device.device_wait_idle() }?;
    let mut messages = host.destroy();
    let mut report = result?;
    messages.append(&mut report.messages);
    report.messages = messages;
    Ok(report)
}

// Key symbols are Xlib's lower-case constants.
#[allow(non_upper_case_globals)]
fn run_frames(window: &Window, host: &Host, options: &Options) -> Result<Report, Error> {
    let (octree, scene_camera) = load(&options.scene)?;
    let ctx = GpuContext::borrowed(host.lend(), &ContextOptions::default())?;
    let scene = GpuScene::upload(&ctx, &octree)?;
    let scale = octree.cube.size;
    let dev = &host.device;

    let mut frames = Frames::new(host, (options.width, options.height))?;
    let mut renderer = Renderer::new(&ctx, &scene, frames.width, frames.height, 4)?;
    let timestamps = ctx.create_query_pool("viewer timestamps", QueryKind::Timestamp, 8)?;
    let pool_info = vk::CommandPoolCreateInfo::default()
        .queue_family_index(host.family)
        .flags(vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER);
    // SAFETY: valid create info.
    let pool = unsafe { dev.create_command_pool(&pool_info, None) }?;
    let ca = vk::CommandBufferAllocateInfo::default().command_pool(pool).command_buffer_count(1);
    // SAFETY: live pool.
    let cmd = unsafe { dev.allocate_command_buffers(&ca) }?[0];
    // SAFETY: plain objects; the fence starts signalled so that the first wait passes.
    let (acquired, fence) = unsafe {
        (
            dev.create_semaphore(&vk::SemaphoreCreateInfo::default(), None)?,
            dev.create_fence(&vk::FenceCreateInfo::default().flags(vk::FenceCreateFlags::SIGNALED), None)?,
        )
    };
    let mut readback = None;
    if options.screenshot.is_some() || options.frames.is_some() {
        readback = Some(Readback::new(host, frames.width as u64 * frames.height as u64 * 4)?);
    }

    let mut camera = options.camera.unwrap_or(scene_camera);
    let mut settings = FrameSettings::new(camera);
    let mut binning_index = 0usize;
    let mut input = Input::default();
    let mut frame = 0u32;
    let mut first: Option<(Vec<u8>, FrameSettings)> = None;
    let mut hud = String::new();
    let mut last_stats = Instant::now() - Duration::from_secs(10);
    let (mut rays, mut iterations) = (0.0, 0.0);
    let mut last = Instant::now();
    let mut pending_timestamps = false;
    let mut gpu_ms = 0.0;
    let result: Result<(), Error> = (|| loop {
        // The previous frame is done: its timestamps can be read, the command buffer
        // reused, and the renderer's buffers rewritten.
        // SAFETY: live fence.
        unsafe { dev.wait_for_fences(&[fence], true, 60_000_000_000) }?;
        if pending_timestamps {
            gpu_ms = FrameTimings::from_ns(&timestamps.read_timestamps_ns()?).total_ms;
        }
        if frame == 1 {
            if let Some(rb) = &readback {
                let bytes = rb.read(host)?;
                first = Some((to_rgba(&bytes, frames.format), settings));
            }
        }
        if options.frames.is_some_and(|n| frame >= n) || input.quit {
            return Ok(());
        }
        window.poll(&mut input);
        for sym in std::mem::take(&mut input.pressed) {
            use x11_dl::keysym::*;
            match sym {
                XK_Escape => input.quit = true,
                XK_1..=XK_5 => settings.shading = SHADINGS[(sym - XK_1) as usize].0,
                XK_b => {
                    binning_index = (binning_index + 1) % BinningMode::ALL.len();
                    let mode = BinningMode::ALL[binning_index];
                    settings.binning =
                        (mode != BinningMode::None).then(|| BinningConfig::new(mode, 8)).transpose()?;
                }
                XK_r => camera = options.camera.unwrap_or(scene_camera),
                _ => {}
            }
        }
        let now = Instant::now();
        fly(&mut camera, &mut input, (now - last).as_secs_f32().min(0.1), scale);
        last = now;
        settings.camera = camera;
        if now - last_stats > Duration::from_millis(500) {
            (rays, iterations) = frame_stats(&mut renderer, &scene, &settings)?;
            last_stats = now;
        }
        let shading = SHADINGS.iter().find(|s| s.0 == settings.shading).map_or("?", |s| s.1);
        let binning = BinningMode::ALL[binning_index].name();
        let mrays = if gpu_ms > 0.0 { rays / (gpu_ms * 1e3) } else { 0.0 };
        hud = format!(
            "esvo viewer | {mrays:.1} Mrays/s | {iterations:.1} iterations/ray | {gpu_ms:.1} ms | shading {shading} (1-5) | binning {binning} (B) | WASD QE + drag"
        );
        window.set_title(&hud);

        // SAFETY: live swapchain and semaphore.
        let acquire = unsafe {
            host.swapchain_fn.acquire_next_image(frames.swapchain, u64::MAX, acquired, vk::Fence::null())
        };
        let index = match acquire {
            Ok((i, _)) => i,
            Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => {
                // The window changed size: a new swapchain, target and renderer.
                // SAFETY: nothing of ours is executing (fence waited).
                unsafe { dev.device_wait_idle() }?;
                renderer.forget_target(frames.target_view);
                frames.destroy(host);
                frames = Frames::new(host, (frames.width, frames.height))?;
                renderer = Renderer::new(&ctx, &scene, frames.width, frames.height, 4)?;
                continue;
            }
            Err(e) => return Err(e.into()),
        };
        let swap_image = frames.images[index as usize];
        let capture = frame == 0 && readback.is_some();
        // SAFETY: the fence was waited, so `cmd` is not executing; reset and record it.
        unsafe {
            dev.reset_fences(&[fence])?;
            dev.reset_command_buffer(cmd, vk::CommandBufferResetFlags::empty())?;
            dev.begin_command_buffer(cmd, &vk::CommandBufferBeginInfo::default())?;
        }
        use vk::{AccessFlags as A, ImageLayout as L, PipelineStageFlags as S};
        image_barrier(
            dev,
            cmd,
            frames.target,
            (S::TOP_OF_PIPE, A::empty(), L::UNDEFINED),
            (S::COMPUTE_SHADER, A::SHADER_WRITE, L::GENERAL),
        );
        {
            // SAFETY: `cmd` comes from the viewer's pool on the lent device and family, is
            // recording, and nothing else records into it while `rec` lives.
            let mut rec = unsafe { Recorder::from_raw(&ctx, cmd) };
            rec.reset_queries(&timestamps)?;
            let target = RenderTarget::HostView {
                view: frames.target_view,
                width: frames.width,
                height: frames.height,
            };
            renderer.record_timed(&mut rec, &scene, &settings, target, Some((&timestamps, 0)))?;
        }
        image_barrier(
            dev,
            cmd,
            frames.target,
            (S::COMPUTE_SHADER, A::SHADER_WRITE, L::GENERAL),
            (S::TRANSFER, A::TRANSFER_READ, L::TRANSFER_SRC_OPTIMAL),
        );
        image_barrier(
            dev,
            cmd,
            swap_image,
            (S::TRANSFER, A::empty(), L::UNDEFINED),
            (S::TRANSFER, A::TRANSFER_WRITE, L::TRANSFER_DST_OPTIMAL),
        );
        let (w, h) = (frames.width as i32, frames.height as i32);
        let layers =
            vk::ImageSubresourceLayers::default().aspect_mask(vk::ImageAspectFlags::COLOR).layer_count(1);
        let blit = vk::ImageBlit::default()
            .src_subresource(layers)
            .src_offsets([vk::Offset3D::default(), vk::Offset3D { x: w, y: h, z: 1 }])
            .dst_subresource(layers)
            .dst_offsets([vk::Offset3D::default(), vk::Offset3D { x: w, y: h, z: 1 }]);
        // SAFETY: recording; both images live and in the layouts named.
        unsafe {
            dev.cmd_blit_image(
                cmd,
                frames.target,
                L::TRANSFER_SRC_OPTIMAL,
                swap_image,
                L::TRANSFER_DST_OPTIMAL,
                &[blit],
                vk::Filter::NEAREST,
            )
        };
        if let (true, Some(rb)) = (capture, &readback) {
            // The screenshot: the swapchain image itself, copied before it is presented.
            image_barrier(
                dev,
                cmd,
                swap_image,
                (S::TRANSFER, A::TRANSFER_WRITE, L::TRANSFER_DST_OPTIMAL),
                (S::TRANSFER, A::TRANSFER_READ, L::TRANSFER_SRC_OPTIMAL),
            );
            let region = vk::BufferImageCopy::default()
                .image_subresource(layers)
                .image_extent(vk::Extent3D { width: frames.width, height: frames.height, depth: 1 });
            // SAFETY: recording; the buffer holds width * height * 4 bytes.
            unsafe {
                dev.cmd_copy_image_to_buffer(cmd, swap_image, L::TRANSFER_SRC_OPTIMAL, rb.buffer, &[region])
            };
            let to_host =
                vk::MemoryBarrier::default().src_access_mask(A::TRANSFER_WRITE).dst_access_mask(A::HOST_READ);
            // SAFETY: recording.
            unsafe {
                dev.cmd_pipeline_barrier(
                    cmd,
                    S::TRANSFER,
                    S::HOST,
                    vk::DependencyFlags::empty(),
                    &[to_host],
                    &[],
                    &[],
                )
            };
            image_barrier(
                dev,
                cmd,
                swap_image,
                (S::TRANSFER, A::empty(), L::TRANSFER_SRC_OPTIMAL),
                (S::BOTTOM_OF_PIPE, A::empty(), L::PRESENT_SRC_KHR),
            );
        } else {
            image_barrier(
                dev,
                cmd,
                swap_image,
                (S::TRANSFER, A::TRANSFER_WRITE, L::TRANSFER_DST_OPTIMAL),
                (S::BOTTOM_OF_PIPE, A::empty(), L::PRESENT_SRC_KHR),
            );
        }
        let rendered = frames.rendered[index as usize];
        let (waits, stages, cmds, signals) = ([acquired], [S::TRANSFER], [cmd], [rendered]);
        let submit = vk::SubmitInfo::default()
            .wait_semaphores(&waits)
            .wait_dst_stage_mask(&stages)
            .command_buffers(&cmds)
            .signal_semaphores(&signals);
        let (swapchains, indices) = ([frames.swapchain], [index]);
        let present = vk::PresentInfoKHR::default()
            .wait_semaphores(&signals)
            .swapchains(&swapchains)
            .image_indices(&indices);
        // SAFETY: one thread uses the queue; every handle is live.
        unsafe {
            dev.end_command_buffer(cmd)?;
            dev.queue_submit(host.queue, &[submit], fence)?;
            match host.swapchain_fn.queue_present(host.queue, &present) {
                Ok(_) | Err(vk::Result::ERROR_OUT_OF_DATE_KHR) => {}
                Err(e) => return Err(e.into()),
            }
        }
        pending_timestamps = true;
        frame += 1;
    })();
    // SAFETY: wait for the last frame, then destroy the viewer's objects once each.
    unsafe {
        dev.device_wait_idle()?;
        dev.destroy_semaphore(acquired, None);
        dev.destroy_fence(fence, None);
        dev.destroy_command_pool(pool, None);
    }
    if let Some(rb) = &readback {
        rb.destroy(host);
    }
    let esvo_messages = ctx.take_validation_messages();
    drop(timestamps);
    drop(renderer);
    drop(scene);
    drop(ctx);
    let (width, height) = (frames.width, frames.height);
    frames.destroy(host);
    result?;
    let (first_frame, first_settings) = first.unwrap_or((Vec::new(), settings));
    if let Some(path) = &options.screenshot {
        esvo::render::image_io::write_png(path, width, height, &first_frame)?;
    }
    Ok(Report { width, height, first_frame, first_settings, frames: frame, hud, messages: esvo_messages })
}

/// Swapchain bytes as RGBA (B8G8R8A8 images swap red and blue).
fn to_rgba(bytes: &[u8], format: vk::Format) -> Vec<u8> {
    let mut v = bytes.to_vec();
    if format == vk::Format::B8G8R8A8_UNORM {
        for p in v.chunks_exact_mut(4) {
            p.swap(0, 2);
        }
    }
    v
}

fn parse_args() -> Result<Options, Error> {
    let mut o = Options {
        display: None,
        width: 800,
        height: 600,
        scene: SceneChoice::Builtin("default".into(), 0),
        camera: None,
        frames: None,
        screenshot: None,
        validation: esvo::gpu::validation_default(),
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = |flag: &str| args.next().ok_or_else(|| format!("{flag} needs a value"));
        match a.as_str() {
            "--scene" => {
                let v = value("--scene")?;
                let (name, depth) = v.split_once(':').unwrap_or((v.as_str(), "0"));
                let depth = depth.parse().map_err(|_| format!("--scene {v}: the depth is not a number"))?;
                o.scene = SceneChoice::Builtin(name.to_string(), depth);
            }
            "--size" => {
                let v = value("--size")?;
                let (w, h) = v.split_once('x').ok_or_else(|| format!("--size {v}: expected WxH"))?;
                o.width = w.parse().map_err(|_| format!("--size {v}: expected WxH"))?;
                o.height = h.parse().map_err(|_| format!("--size {v}: expected WxH"))?;
                if !(1..=16384).contains(&o.width) || !(1..=16384).contains(&o.height) {
                    return Err(format!("--size {v}: each side must be 1..=16384").into());
                }
            }
            "--camera" => o.camera = Some(Camera::parse(&value("--camera")?)?),
            "--frames" => {
                o.frames = Some(value("--frames")?.parse().map_err(|_| "--frames: expected a count")?)
            }
            "--screenshot" => o.screenshot = Some(value("--screenshot")?.into()),
            "--display" => o.display = Some(value("--display")?),
            "-h" | "--help" => {
                println!("usage: viewer [FILE.esvo | --scene NAME[:DEPTH]] [--size WxH] [--camera SPEC] [--frames N] [--screenshot PATH.png] [--display NAME]");
                std::process::exit(0);
            }
            f if f.starts_with('-') => return Err(format!("unknown option {f}").into()),
            f => o.scene = SceneChoice::File(f.into()),
        }
    }
    Ok(o)
}

#[allow(dead_code)]
fn main() {
    let result = parse_args().and_then(|o| run(&o));
    match result {
        Ok(report) => {
            println!("{} frames of {}x{}; {}", report.frames, report.width, report.height, report.hud);
            if !report.messages.is_empty() {
                eprintln!(
                    "viewer: {} validation message(s): {}",
                    report.messages.len(),
                    report.messages.join(" | ")
                );
                std::process::exit(1);
            }
        }
        Err(e) => {
            eprintln!("viewer: {e}");
            std::process::exit(1);
        }
    }
}
