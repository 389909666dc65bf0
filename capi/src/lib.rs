//! The C API of esvo (`include/esvo.h`, contract in `docs/CAPI.md`): opaque handles over the
//! Rust embedding API of `docs/EMBEDDING.md`, nothing more.
//!
//! - [`EsvoContext`]: a `GpuContext`, borrowed from the host's `VkDevice`
//!   (`esvo_context_create_borrowed`) or esvo's own (`esvo_context_create`);
//! - [`EsvoScene`]: a `GpuScene` from an `.esvo` file or a built-in scene, with its camera;
//! - [`EsvoRenderer`]: a `Renderer` that records a frame into the host's command buffer and
//!   image view, or renders one to RGBA8 pixels.
//!
//! Every exported function checks its pointers, runs inside [`status::guard`] (no panic
//! crosses the boundary) and returns an [`EsvoStatus`]; the message of a failure is
//! `esvo_last_error_message()`.

// The C boundary is raw pointers and foreign function pointers by nature; each `unsafe`
// block states what the caller guarantees (docs/CAPI.md).
#![allow(unsafe_code)]
#![deny(clippy::unwrap_used)]

mod status;

use esvo::format::{self, BuildOptions, Cube};
use esvo::gpu::ash::{self, vk, vk::Handle};
use esvo::gpu::{BorrowedDevice, ContextOptions, GpuContext, OptionalFeatures, Recorder};
use esvo::render::binning::{BinningConfig, BinningMode};
use esvo::render::{Camera, FrameSettings, GpuScene, RenderTarget, Renderer, ShadingMode};
use std::ffi::{c_char, c_void, CStr};
use std::path::PathBuf;

pub use status::{esvo_last_error_message, esvo_status_name, EsvoStatus};
use status::{guard, Failure, Outcome};

// ---- Vulkan types, spelled as vulkan.h spells them (the header includes vulkan.h and
// ---- cbindgen does not redefine them). Dispatchable handles are pointers,
// ---- non-dispatchable ones 64-bit integers.

/// `VkInstance`.
pub type VkInstance = *mut c_void;
/// `VkPhysicalDevice`.
pub type VkPhysicalDevice = *mut c_void;
/// `VkDevice`.
pub type VkDevice = *mut c_void;
/// `VkQueue`.
pub type VkQueue = *mut c_void;
/// `VkCommandBuffer`.
pub type VkCommandBuffer = *mut c_void;
/// `VkImageView`.
pub type VkImageView = u64;
/// `PFN_vkVoidFunction`.
#[allow(non_camel_case_types)]
pub type PFN_vkVoidFunction = Option<unsafe extern "system" fn()>;
/// `PFN_vkGetInstanceProcAddr`.
#[allow(non_camel_case_types)]
pub type PFN_vkGetInstanceProcAddr =
    Option<unsafe extern "system" fn(instance: VkInstance, name: *const c_char) -> PFN_vkVoidFunction>;

// ---- Features (bits of `EsvoBorrowedDevice::enabled_features`).

/// `bufferDeviceAddress` (Vulkan 1.2 core): required.
pub const ESVO_FEATURE_BUFFER_DEVICE_ADDRESS: u32 = 1 << 0;
/// `shaderInt64`.
pub const ESVO_FEATURE_SHADER_INT64: u32 = 1 << 1;
/// `shaderInt8` (Vulkan 1.2 core).
pub const ESVO_FEATURE_SHADER_INT8: u32 = 1 << 2;
/// `storageBuffer8BitAccess` (Vulkan 1.2 core).
pub const ESVO_FEATURE_STORAGE_BUFFER_8BIT: u32 = 1 << 3;
/// `scalarBlockLayout` (Vulkan 1.2 core).
pub const ESVO_FEATURE_SCALAR_BLOCK_LAYOUT: u32 = 1 << 4;
/// `VK_KHR_shader_clock` (subgroup and device clocks).
pub const ESVO_FEATURE_SHADER_CLOCK: u32 = 1 << 5;
/// `subgroupSizeControl` (Vulkan 1.3 core or `VK_EXT_subgroup_size_control`).
pub const ESVO_FEATURE_SUBGROUP_SIZE_CONTROL: u32 = 1 << 6;
/// `pipelineStatisticsQuery`.
pub const ESVO_FEATURE_PIPELINE_STATISTICS_QUERY: u32 = 1 << 7;
/// Every feature bit esvo knows.
const ALL_FEATURES: u32 = (1 << 8) - 1;

// ---- Shading modes and binning modes (`EsvoFrameSettings`).

/// Sun with shadow rays, sky, ambient light with ambient occlusion, tone mapped.
pub const ESVO_SHADING_FULL: u32 = 0;
/// Stored colour only.
pub const ESVO_SHADING_ALBEDO: u32 = 1;
/// Stored normal as colour.
pub const ESVO_SHADING_NORMAL: u32 = 2;
/// 1 / (1 + world depth).
pub const ESVO_SHADING_DEPTH: u32 = 3;
/// Iterations per primary ray as a heatmap.
pub const ESVO_SHADING_ITERATIONS: u32 = 4;

/// Rays traced in the order they were generated.
pub const ESVO_BINNING_NONE: u32 = 0;
/// Binned by the octant of the direction.
pub const ESVO_BINNING_OCTANT: u32 = 1;
/// Binned by octahedral direction bin (`dir_res` per side).
pub const ESVO_BINNING_DIRECTION: u32 = 2;
/// By direction bin, then origin Morton code (a GPU radix sort).
pub const ESVO_BINNING_SORT: u32 = 3;
/// Inside each screen tile, stably by direction bin.
pub const ESVO_BINNING_TILE: u32 = 4;

/// What a host lends esvo: its loader entry point and handles. Every handle must stay valid
/// until the context and every scene and renderer made with it are destroyed.
#[repr(C)]
pub struct EsvoBorrowedDevice {
    /// The loader's `vkGetInstanceProcAddr` (all other entry points are loaded through it).
    pub get_instance_proc_addr: PFN_vkGetInstanceProcAddr,
    /// The host's instance (Vulkan 1.2+).
    pub instance: VkInstance,
    /// The physical device of `device`.
    pub physical_device: VkPhysicalDevice,
    /// The host's device, created with `bufferDeviceAddress` enabled.
    pub device: VkDevice,
    /// Family of `queue`; must support compute.
    pub queue_family_index: u32,
    /// The queue esvo submits its one-shot uploads to (externally synchronised).
    pub queue: VkQueue,
    /// The instance was created with `VK_EXT_debug_utils`: esvo names its objects, labels
    /// its passes and collects validation messages (`esvo_context_check_validation`).
    pub debug_utils: bool,
    /// The `ESVO_FEATURE_*` bits of the features the host enabled on `device`.
    pub enabled_features: u32,
}

/// A pinhole camera in world space.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EsvoCamera {
    /// Eye position.
    pub eye: [f32; 3],
    /// Point looked at.
    pub target: [f32; 3],
    /// Up direction (need not be orthogonal to the view, must not be parallel to it).
    pub up: [f32; 3],
    /// Vertical field of view in degrees, in (0, 180).
    pub fov_deg: f32,
}

/// What one frame shows. Fill it with `esvo_frame_settings_default`, then change fields.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EsvoFrameSettings {
    /// The camera.
    pub camera: EsvoCamera,
    /// An `ESVO_SHADING_*` mode.
    pub shading: u32,
    /// AO rays per pixel (full shading), at most the renderer's `ao_capacity`.
    pub ao_rays: u32,
    /// Seed of the AO sample sequence.
    pub seed: u32,
    /// Beam pre-pass (spec §8.4) on.
    pub beam: bool,
    /// An `ESVO_BINNING_*` mode.
    pub binning: u32,
    /// Direction bins per side of the direction, sort and tile modes (power of two).
    pub dir_res: u32,
    /// LOD cut-off in pixels (0: always the leaves); finite and >= 0.
    pub lod_scale: f32,
}

/// esvo's GPU state on one device (opaque).
pub struct EsvoContext {
    ctx: GpuContext,
}

/// An octree on the GPU and the camera it suggests (opaque).
pub struct EsvoScene {
    scene: GpuScene,
    camera: Camera,
}

/// The passes and buffers of one image size (opaque).
pub struct EsvoRenderer {
    ctx: GpuContext,
    renderer: Renderer,
}

// ---- Argument checks.

fn non_null<'a, T>(p: *const T, what: &str) -> Outcome<&'a T> {
    // SAFETY: the caller passes NULL or a pointer to a live, properly aligned `T` (CAPI.md);
    // NULL is refused here.
    unsafe { p.as_ref() }.ok_or_else(|| Failure::null(what))
}

fn non_null_mut<'a, T>(p: *mut T, what: &str) -> Outcome<&'a mut T> {
    // SAFETY: as in `non_null`, and no one else uses the object during the call.
    unsafe { p.as_mut() }.ok_or_else(|| Failure::null(what))
}

fn c_path(p: *const c_char, what: &str) -> Outcome<PathBuf> {
    if p.is_null() {
        return Err(Failure::null(what));
    }
    // SAFETY: a non-NULL pointer from the caller to a NUL-terminated string.
    let bytes = unsafe { CStr::from_ptr(p) }.to_bytes();
    if bytes.is_empty() {
        return Err(Failure::invalid(format!("{what} is empty")));
    }
    use std::os::unix::ffi::OsStrExt;
    Ok(PathBuf::from(std::ffi::OsStr::from_bytes(bytes)))
}

fn c_str<'a>(p: *const c_char, what: &str) -> Outcome<&'a str> {
    if p.is_null() {
        return Err(Failure::null(what));
    }
    // SAFETY: a non-NULL pointer from the caller to a NUL-terminated string.
    unsafe { CStr::from_ptr(p) }.to_str().map_err(|_| Failure::invalid(format!("{what} is not UTF-8")))
}

/// Stores `value` behind the output pointer `out` (already checked non-NULL).
fn put<T>(out: &mut *mut T, value: T) {
    *out = Box::into_raw(Box::new(value));
}

impl EsvoCamera {
    fn from_camera(c: &Camera) -> Self {
        EsvoCamera {
            eye: c.eye.to_array(),
            target: c.target.to_array(),
            up: c.up.to_array(),
            fov_deg: c.fov_deg,
        }
    }

    fn unchecked(self) -> Camera {
        Camera { eye: self.eye.into(), target: self.target.into(), up: self.up.into(), fov_deg: self.fov_deg }
    }

    /// The camera, checked as `--camera SPEC` is checked.
    fn to_camera(self) -> Outcome<Camera> {
        let cam = self.unchecked();
        let finite = [cam.eye, cam.target, cam.up].iter().all(|v| v.is_finite()) && cam.fov_deg.is_finite();
        let fwd = cam.target - cam.eye;
        let problem = if !finite {
            Some("a coordinate or the fov is not finite")
        } else if fwd.length_squared() == 0.0 {
            Some("eye and target coincide")
        } else if fwd.cross(cam.up).length_squared() <= 1e-12 * fwd.length_squared() * cam.up.length_squared()
        {
            Some("up is parallel to the view direction")
        } else if !(cam.fov_deg > 0.0 && cam.fov_deg < 180.0) {
            Some("fov is not in (0, 180) degrees")
        } else {
            None
        };
        match problem {
            Some(p) => Err(Failure::invalid(format!("camera {}: {p}", cam.to_spec()))),
            None => Ok(cam),
        }
    }
}

impl EsvoFrameSettings {
    fn defaults(camera: EsvoCamera) -> Self {
        let d = FrameSettings::new(camera.unchecked());
        EsvoFrameSettings {
            camera,
            shading: ESVO_SHADING_FULL,
            ao_rays: d.lighting.ao_rays,
            seed: d.seed,
            beam: d.beam,
            binning: ESVO_BINNING_NONE,
            dir_res: 8,
            lod_scale: d.lod_scale,
        }
    }

    fn to_settings(self) -> Outcome<FrameSettings> {
        let mut s = FrameSettings::new(self.camera.to_camera()?);
        s.shading = match self.shading {
            ESVO_SHADING_FULL => ShadingMode::Full,
            ESVO_SHADING_ALBEDO => ShadingMode::Albedo,
            ESVO_SHADING_NORMAL => ShadingMode::Normal,
            ESVO_SHADING_DEPTH => ShadingMode::Depth,
            ESVO_SHADING_ITERATIONS => ShadingMode::Iterations,
            other => return Err(Failure::invalid(format!("shading mode {other} (0..=4)"))),
        };
        let mode = match self.binning {
            ESVO_BINNING_NONE => BinningMode::None,
            ESVO_BINNING_OCTANT => BinningMode::Octant,
            ESVO_BINNING_DIRECTION => BinningMode::Direction,
            ESVO_BINNING_SORT => BinningMode::Sort,
            ESVO_BINNING_TILE => BinningMode::Tile,
            other => return Err(Failure::invalid(format!("binning mode {other} (0..=4)"))),
        };
        s.binning = match mode {
            BinningMode::None => None,
            m => Some(BinningConfig::new(m, self.dir_res)?),
        };
        s.lighting.ao_rays = self.ao_rays;
        s.seed = self.seed;
        s.beam = self.beam;
        s.lod_scale = self.lod_scale;
        Ok(s)
    }
}

fn features_from_bits(bits: u32) -> Outcome<OptionalFeatures> {
    if bits & !ALL_FEATURES != 0 {
        return Err(Failure::invalid(format!("enabled_features {bits:#x} has unknown bits")));
    }
    let on = |b: u32| bits & b != 0;
    Ok(OptionalFeatures {
        buffer_device_address: on(ESVO_FEATURE_BUFFER_DEVICE_ADDRESS),
        shader_int64: on(ESVO_FEATURE_SHADER_INT64),
        shader_int8: on(ESVO_FEATURE_SHADER_INT8),
        storage_buffer_8bit: on(ESVO_FEATURE_STORAGE_BUFFER_8BIT),
        scalar_block_layout: on(ESVO_FEATURE_SCALAR_BLOCK_LAYOUT),
        shader_clock: on(ESVO_FEATURE_SHADER_CLOCK),
        subgroup_size_control: on(ESVO_FEATURE_SUBGROUP_SIZE_CONTROL),
        pipeline_statistics_query: on(ESVO_FEATURE_PIPELINE_STATISTICS_QUERY),
    })
}

/// The camera `esvo render` uses for an octree: a file built from a built-in scene keeps
/// that scene's framing; any other gets an overview of its cube.
fn default_camera(source: &str, depth: u32, cube: Cube) -> Camera {
    match esvo::scene::by_name(source, depth) {
        Ok(scene) if scene.cube() == cube => scene.camera(),
        _ => Camera::overview(cube),
    }
}

fn file_failure(e: format::file::FileError) -> Failure {
    use format::file::FileErrorKind as K;
    let status = match e.kind {
        K::Io { .. } | K::NotAFile => EsvoStatus::EsvoErrorIo,
        _ => EsvoStatus::EsvoErrorFormat,
    };
    // The message names the file.
    Failure::new(status, e.to_string())
}

fn load_scene(ctx: &GpuContext, path: &std::path::Path) -> Outcome<EsvoScene> {
    let octree = format::file::load(path).map_err(file_failure)?;
    let camera = default_camera(&octree.source, octree.depth, octree.cube);
    let scene = GpuScene::upload(ctx, &octree)?;
    Ok(EsvoScene { scene, camera })
}

fn checked_pixels<'a>(pixels: *mut u8, len: usize, width: u32, height: u32) -> Outcome<&'a mut [u8]> {
    let need = width as usize * height as usize * 4;
    if pixels.is_null() {
        return Err(Failure::null("pixels"));
    }
    if len < need {
        return Err(Failure::invalid(format!(
            "pixels holds {len} bytes; a {width}x{height} RGBA8 image needs {need}"
        )));
    }
    // SAFETY: the caller passes a writable buffer of at least `len` bytes (CAPI.md).
    Ok(unsafe { std::slice::from_raw_parts_mut(pixels, need) })
}

// ---- Exported functions.

/// The version of esvo, as "MAJOR.MINOR.PATCH"; static, never NULL.
#[no_mangle]
pub extern "C" fn esvo_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// The `ESVO_FEATURE_*` bits a host must enable on its device for esvo to work.
#[no_mangle]
pub extern "C" fn esvo_required_features() -> u32 {
    ESVO_FEATURE_BUFFER_DEVICE_ADDRESS
}

/// Borrows the host's device. On success `*out` is a new context, destroyed with
/// `esvo_context_destroy` before the host destroys its device.
///
/// # Safety
/// `device` points to an `EsvoBorrowedDevice` whose handles are live and related as
/// Vulkan requires (docs/CAPI.md); `out` points to writable storage for a pointer.
#[no_mangle]
pub unsafe extern "C" fn esvo_context_create_borrowed(
    device: *const EsvoBorrowedDevice,
    out: *mut *mut EsvoContext,
) -> EsvoStatus {
    guard(|| {
        let out = non_null_mut(out, "out")?;
        let d = non_null(device, "device")?;
        let Some(gipa) = d.get_instance_proc_addr else {
            return Err(Failure::null("device->get_instance_proc_addr"));
        };
        for (p, what) in [
            (d.instance, "device->instance"),
            (d.physical_device, "device->physical_device"),
            (d.device, "device->device"),
            (d.queue, "device->queue"),
        ] {
            if p.is_null() {
                return Err(Failure::null(what));
            }
        }
        let enabled_features = features_from_bits(d.enabled_features)?;
        // SAFETY: `vkGetInstanceProcAddr` of the loader has this signature; the handle
        // types are ash's transparent wrappers of the same pointers.
        let gipa: vk::PFN_vkGetInstanceProcAddr = unsafe { std::mem::transmute(gipa) };
        // SAFETY: the host's loader stays loaded while the context lives (CAPI.md).
        let entry = unsafe { ash::Entry::from_static_fn(ash::StaticFn { get_instance_proc_addr: gipa }) };
        let instance_handle = vk::Instance::from_raw(d.instance as u64);
        // SAFETY: a live instance of that loader.
        let instance = unsafe { ash::Instance::load(entry.static_fn(), instance_handle) };
        // SAFETY: a live device created from that instance.
        let device = unsafe { ash::Device::load(instance.fp_v1_0(), vk::Device::from_raw(d.device as u64)) };
        let lent = BorrowedDevice {
            entry,
            instance,
            physical_device: vk::PhysicalDevice::from_raw(d.physical_device as u64),
            device,
            queue_family_index: d.queue_family_index,
            queue: vk::Queue::from_raw(d.queue as u64),
            debug_utils: d.debug_utils,
            enabled_features,
        };
        let ctx = GpuContext::borrowed(lent, &ContextOptions::from_env()?)?;
        put(out, EsvoContext { ctx });
        Ok(())
    })
}

/// Creates esvo's own instance and device (standalone use: no host device). The device is
/// picked as `esvo` picks it (`ESVO_DEVICE`), validation follows `ESVO_VALIDATION`.
///
/// # Safety
/// `out` points to writable storage for a pointer.
#[no_mangle]
pub unsafe extern "C" fn esvo_context_create(out: *mut *mut EsvoContext) -> EsvoStatus {
    guard(|| {
        let out = non_null_mut(out, "out")?;
        let ctx = GpuContext::new(&ContextOptions::from_env()?)?;
        put(out, EsvoContext { ctx });
        Ok(())
    })
}

/// `ESVO_ERROR_VALIDATION` when the validation layer reported warnings or errors on this
/// context since the last check (the message lists them), else `ESVO_OK`. Messages are
/// collected only when the context has a messenger (`debug_utils`, or validation on an
/// own context).
///
/// # Safety
/// `ctx` is NULL or a live context.
#[no_mangle]
pub unsafe extern "C" fn esvo_context_check_validation(ctx: *const EsvoContext) -> EsvoStatus {
    guard(|| {
        let ctx = non_null(ctx, "ctx")?;
        let messages = ctx.ctx.take_validation_messages();
        if messages.is_empty() {
            return Ok(());
        }
        Err(Failure::new(
            EsvoStatus::EsvoErrorValidation,
            format!("{} validation message(s): {}", messages.len(), messages.join(" | ")),
        ))
    })
}

/// Destroys a context handle (NULL: nothing). Scenes and renderers keep the context's
/// state alive until they are destroyed too; all of them go before the host's device.
///
/// # Safety
/// `ctx` is NULL or a live context, not used again.
#[no_mangle]
pub unsafe extern "C" fn esvo_context_destroy(ctx: *mut EsvoContext) {
    destroy(ctx);
}

fn destroy<T>(p: *mut T) {
    if p.is_null() {
        return;
    }
    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        // SAFETY: `p` came from `Box::into_raw` in this crate and is destroyed once (CAPI.md).
        drop(unsafe { Box::from_raw(p) });
    }));
}

/// Loads an `.esvo` file (validated as `esvo validate` does) and uploads it with one-shot
/// submissions on the context's queue. The scene's camera is the one `esvo render` uses.
///
/// # Safety
/// `ctx` is NULL or a live context; `path` NULL or a NUL-terminated string; `out` writable.
#[no_mangle]
pub unsafe extern "C" fn esvo_scene_load(
    ctx: *const EsvoContext,
    path: *const c_char,
    out: *mut *mut EsvoScene,
) -> EsvoStatus {
    guard(|| {
        let out = non_null_mut(out, "out")?;
        let ctx = non_null(ctx, "ctx")?;
        let path = c_path(path, "path")?;
        put(out, load_scene(&ctx.ctx, &path)?);
        Ok(())
    })
}

/// Builds the built-in scene `name` (`esvo scenes` lists them) at `depth` levels (0: the
/// scene's default), palette attributes, exactly as `esvo build --scene NAME` does, and
/// uploads it.
///
/// # Safety
/// `ctx` is NULL or a live context; `name` NULL or a NUL-terminated string; `out` writable.
#[no_mangle]
pub unsafe extern "C" fn esvo_scene_create_builtin(
    ctx: *const EsvoContext,
    name: *const c_char,
    depth: u32,
    out: *mut *mut EsvoScene,
) -> EsvoStatus {
    guard(|| {
        let out = non_null_mut(out, "out")?;
        let ctx = non_null(ctx, "ctx")?;
        let name = c_str(name, "name")?;
        let entry = esvo::scene::entry(name).map_err(|e| Failure::invalid(e.to_string()))?;
        let depth = if depth == 0 { entry.default_depth } else { depth };
        let source = esvo::scene::by_name(name, depth).map_err(|e| Failure::invalid(e.to_string()))?;
        let options =
            BuildOptions { cube: source.cube(), source_name: name.to_string(), ..Default::default() };
        let octree = format::build(source.as_ref(), &options)
            .map_err(|e| Failure::new(EsvoStatus::EsvoErrorFormat, format!("scene '{name}': {e}")))?;
        let scene = GpuScene::upload(&ctx.ctx, &octree)?;
        put(out, EsvoScene { scene, camera: source.camera() });
        Ok(())
    })
}

/// The camera the scene suggests (the one `esvo render` uses when given no `--camera`).
///
/// # Safety
/// `scene` is NULL or a live scene; `out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn esvo_scene_camera(scene: *const EsvoScene, out: *mut EsvoCamera) -> EsvoStatus {
    guard(|| {
        let out = non_null_mut(out, "out")?;
        *out = EsvoCamera::from_camera(&non_null(scene, "scene")?.camera);
        Ok(())
    })
}

/// Destroys a scene (NULL: nothing). No submitted frame that uses it may still execute.
///
/// # Safety
/// `scene` is NULL or a live scene, not used again.
#[no_mangle]
pub unsafe extern "C" fn esvo_scene_destroy(scene: *mut EsvoScene) {
    destroy(scene);
}

/// The settings `esvo render` uses (full shading, 4 AO rays, beam on, no binning, LOD scale
/// 1) for `camera`.
///
/// # Safety
/// `camera` NULL or a live camera; `out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn esvo_frame_settings_default(
    camera: *const EsvoCamera,
    out: *mut EsvoFrameSettings,
) -> EsvoStatus {
    guard(|| {
        let out = non_null_mut(out, "out")?;
        *out = EsvoFrameSettings::defaults(*non_null(camera, "camera")?);
        Ok(())
    })
}

/// Passes and buffers for `width` x `height` frames of scenes like `scene`, with room for
/// `ao_capacity` AO rays per pixel (at most 64).
///
/// # Safety
/// `ctx`, `scene` NULL or live; `out` writable.
#[no_mangle]
pub unsafe extern "C" fn esvo_renderer_create(
    ctx: *const EsvoContext,
    scene: *const EsvoScene,
    width: u32,
    height: u32,
    ao_capacity: u32,
    out: *mut *mut EsvoRenderer,
) -> EsvoStatus {
    guard(|| {
        let out = non_null_mut(out, "out")?;
        let ctx = non_null(ctx, "ctx")?;
        let scene = non_null(scene, "scene")?;
        let renderer = Renderer::new(&ctx.ctx, &scene.scene, width, height, ao_capacity)?;
        put(out, EsvoRenderer { ctx: ctx.ctx.clone(), renderer });
        Ok(())
    })
}

/// Records one frame into the host's command buffer `cmd`, writing `view` (2D,
/// `VK_FORMAT_R8G8B8A8_UNORM`, `STORAGE` usage, `width` x `height` = the renderer's size,
/// in `VK_IMAGE_LAYOUT_GENERAL` when the frame executes). The barriers around it are the
/// host's (docs/EMBEDDING.md §3).
///
/// # Safety
/// Pointers NULL or live; `cmd` allocated from a pool of the context's device on its queue
/// family, recording, outside a render pass, not used by another thread during the call.
#[no_mangle]
pub unsafe extern "C" fn esvo_renderer_record(
    renderer: *mut EsvoRenderer,
    scene: *const EsvoScene,
    cmd: VkCommandBuffer,
    view: VkImageView,
    width: u32,
    height: u32,
    settings: *const EsvoFrameSettings,
) -> EsvoStatus {
    guard(|| {
        let r = non_null_mut(renderer, "renderer")?;
        let scene = non_null(scene, "scene")?;
        let settings = non_null(settings, "settings")?.to_settings()?;
        if cmd.is_null() {
            return Err(Failure::null("cmd"));
        }
        if view == 0 {
            return Err(Failure::null("view (VK_NULL_HANDLE)"));
        }
        let cmd = vk::CommandBuffer::from_raw(cmd as u64);
        // SAFETY: the caller's guarantee above is `Recorder::from_raw`'s contract.
        let mut rec = unsafe { Recorder::from_raw(&r.ctx, cmd) };
        let target = RenderTarget::HostView { view: vk::ImageView::from_raw(view), width, height };
        r.renderer.record(&mut rec, &scene.scene, &settings, target)?;
        Ok(())
    })
}

/// Renders one frame into an esvo image with one submission on the context's queue and
/// copies it to `pixels` (RGBA8, row 0 at the top, `width * height * 4` bytes of
/// `pixels_len`).
///
/// # Safety
/// Pointers NULL or live; `pixels` writable for `pixels_len` bytes.
#[no_mangle]
pub unsafe extern "C" fn esvo_renderer_render_rgba8(
    renderer: *mut EsvoRenderer,
    scene: *const EsvoScene,
    settings: *const EsvoFrameSettings,
    pixels: *mut u8,
    pixels_len: usize,
) -> EsvoStatus {
    guard(|| {
        let r = non_null_mut(renderer, "renderer")?;
        let scene = non_null(scene, "scene")?;
        let settings = non_null(settings, "settings")?.to_settings()?;
        let dst = checked_pixels(pixels, pixels_len, r.renderer.width(), r.renderer.height())?;
        let frame = r.renderer.render(&scene.scene, &settings)?;
        dst.copy_from_slice(&frame.rgba);
        Ok(())
    })
}

/// Forgets the descriptor set the renderer keeps for `view`: call it before destroying a
/// view the renderer wrote if the renderer lives on.
///
/// # Safety
/// `renderer` NULL or live.
#[no_mangle]
pub unsafe extern "C" fn esvo_renderer_forget_target(
    renderer: *mut EsvoRenderer,
    view: VkImageView,
) -> EsvoStatus {
    guard(|| {
        non_null_mut(renderer, "renderer")?.renderer.forget_target(vk::ImageView::from_raw(view));
        Ok(())
    })
}

/// Destroys a renderer (NULL: nothing). No submitted frame of it may still execute.
///
/// # Safety
/// `renderer` is NULL or a live renderer, not used again.
#[no_mangle]
pub unsafe extern "C" fn esvo_renderer_destroy(renderer: *mut EsvoRenderer) {
    destroy(renderer);
}

/// The whole standalone path in one call: esvo's own device, the `.esvo` file at `path`,
/// one `width` x `height` frame into `pixels` (RGBA8, `width * height * 4` bytes), as
/// `esvo render FILE --size WxH` renders it. `settings` NULL: the defaults with the
/// file's camera.
///
/// # Safety
/// `path` NULL or a NUL-terminated string; `settings` NULL or live; `pixels` writable for
/// `pixels_len` bytes.
#[no_mangle]
pub unsafe extern "C" fn esvo_render_file_rgba8(
    path: *const c_char,
    settings: *const EsvoFrameSettings,
    width: u32,
    height: u32,
    pixels: *mut u8,
    pixels_len: usize,
) -> EsvoStatus {
    guard(|| {
        let path = c_path(path, "path")?;
        let dst = checked_pixels(pixels, pixels_len, width, height)?;
        // SAFETY: NULL or a live `EsvoFrameSettings` (the caller's guarantee).
        let given = unsafe { settings.as_ref() }.copied();
        let ctx = GpuContext::new(&ContextOptions::from_env()?)?;
        let scene = load_scene(&ctx, &path)?;
        let settings =
            given.unwrap_or_else(|| EsvoFrameSettings::defaults(EsvoCamera::from_camera(&scene.camera)));
        let settings = settings.to_settings()?;
        let mut renderer = Renderer::new(&ctx, &scene.scene, width, height, settings.lighting.ao_rays)?;
        let frame = renderer.render(&scene.scene, &settings)?;
        dst.copy_from_slice(&frame.rgba);
        Ok(())
    })
}
