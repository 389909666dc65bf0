//! A whole frame on the GPU: raygen → primary trace → secondary (shadow + AO) rays →
//! shadow and AO traces → deferred shade, recorded into any command buffer (esvo's or a
//! host's) and written into any RGBA8 storage image in `GENERAL` layout.
//!
//! Synchronisation inside the frame is esvo's; what the host provides around it is in
//! `docs/EMBEDDING.md`.

use super::binning::{Binner, BinningBinding, BinningConfig, BinningMode};
use super::camera::{pixel_of_ray, tiled_ray_count, Camera, DepthConvention, MatrixCamera, RayGen};
use super::cone::{cone_flags, ConePass, Tracing};
use super::dag::SceneTracer;
use super::error::{RenderError, RenderResult};
use super::gpu_scene::GpuScene;
use super::params::FrameParams;
use super::shade::{Lighting, ShadingMode};
use super::trace::{TraceHit, HIT_BYTES, RAY_BYTES};
use crate::abi::push::ShadePush;
use crate::abi::Kernel;
use crate::cone::ConeParams;
use crate::constants::{BEAM_BLOCK, DEPTH_TEST_GREATER, DEPTH_TEST_LESS, DEPTH_TEST_NONE, WORKGROUP_SIZE};
use crate::gpu::ash::vk;
use crate::gpu::{
    Buffer, ComputeKernel, DescriptorSet, GpuContext, ImageFormat, MemoryKind, QueryKind, QueryPool,
    Recorder, Resource, StorageImage,
};

/// What one frame shows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameSettings {
    /// The camera, in world space.
    pub camera: Camera,
    /// What the image shows.
    pub shading: ShadingMode,
    /// Sun, sky, ambient and AO; `lighting.ao_rays` must not exceed the renderer's capacity.
    pub lighting: Lighting,
    /// Seed of the AO sample sequence.
    pub seed: u32,
    /// Beam pre-pass (spec §8.4): primary rays start at a conservative t from a coarse
    /// pass over 4x4 pixel blocks. On by default, as in `esvo render` (it measures faster
    /// on lavapipe); turn it off to trace exactly the rays of the CPU reference.
    pub beam: bool,
    /// Ray binning before every trace dispatch (`None` or mode `none`: rays are traced in
    /// the order they were generated). Hits are scattered back to the original order, so
    /// the image does not depend on it.
    pub binning: Option<BinningConfig>,
    /// LOD cut-off of the primary rays: a ray stops at the first voxel narrower than
    /// `lod_scale` pixels at its distance (its filtered attributes stand for the leaves
    /// below). 1 by default; 0 turns it off (always the leaves). Finite and >= 0.
    pub lod_scale: f32,
    /// Ambient occlusion by AO rays (default) or by cones (docs/CONE.md).
    pub ao: Tracing,
    /// Sun visibility by a shadow ray (default) or by a cone.
    pub shadows: Tracing,
    /// Apertures of the cones.
    pub cone: ConeParams,
}

impl FrameSettings {
    /// A frame of `camera` with the default shading, lighting and seed, beam on.
    pub fn new(camera: Camera) -> Self {
        FrameSettings {
            camera,
            shading: ShadingMode::Full,
            lighting: Lighting::default(),
            seed: 0,
            beam: true,
            binning: None,
            lod_scale: 1.0,
            ao: Tracing::Rays,
            shadows: Tracing::Rays,
            cone: ConeParams::default(),
        }
    }
}

/// Where the shade pass writes.
#[derive(Clone, Copy)]
pub enum RenderTarget<'a> {
    /// An esvo image (standalone use).
    Image(&'a StorageImage),
    /// A host's image view: 2D, `R8G8B8A8_UNORM`, created with `STORAGE` usage, of the
    /// renderer's size, in `GENERAL` layout while the frame executes.
    HostView {
        /// The host's view.
        view: vk::ImageView,
        /// Its width in pixels.
        width: u32,
        /// Its height in pixels.
        height: u32,
    },
    /// A host's image view of `format` (otherwise as `HostView`).
    HostImage {
        /// The host's view.
        view: vk::ImageView,
        /// Its width in pixels.
        width: u32,
        /// Its height in pixels.
        height: u32,
        /// Its format (the view's).
        format: TargetFormat,
    },
}

/// Formats of a host colour target ([`RenderTarget::HostImage`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TargetFormat {
    /// `R8G8B8A8_UNORM`: tone mapped, sRGB-encoded colour (as `esvo render` writes).
    #[default]
    Rgba8Unorm,
    /// `R16G16B16A16_SFLOAT`: linear HDR colour, neither tone mapped nor encoded.
    Rgba16Float,
}

/// A host's depth image the frame composites into: voxels are drawn only where they are
/// nearer than what the image holds, and their depth is written there.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HostDepth {
    /// `D32_SFLOAT`, 2D, one mip level and layer, of the renderer's size, created with
    /// `TRANSFER_SRC | TRANSFER_DST` usage.
    pub image: vk::Image,
    /// Its width in pixels.
    pub width: u32,
    /// Its height in pixels.
    pub height: u32,
    /// Its layout when the frame begins, which it is back in when the frame ends (e.g.
    /// `DEPTH_STENCIL_ATTACHMENT_OPTIMAL`; not `UNDEFINED`). esvo moves it through
    /// `TRANSFER_SRC_OPTIMAL` and `TRANSFER_DST_OPTIMAL` in between.
    pub layout: vk::ImageLayout,
}

/// One frame as a host engine records it: where it goes, which frame-in-flight slot it
/// uses, and (optionally) the host's camera matrices, depth image and the octree's place
/// in the host's world. [`FrameRequest::new`] gives the plain [`Renderer::record`] frame.
#[derive(Clone, Copy)]
pub struct FrameRequest<'a> {
    /// The colour target.
    pub target: RenderTarget<'a>,
    /// Frame-in-flight slot, `0..frames_in_flight` of the renderer: the host cycles it and
    /// re-uses a slot only after the last submission that used it has completed.
    pub slot: u32,
    /// The host's camera; `None` uses `FrameSettings::camera`.
    pub camera: Option<MatrixCamera>,
    /// Depth compositing into the host's depth image (needs `camera`, whose
    /// [`DepthConvention`] decides the test). Pixels where no voxel wins keep the host's
    /// colour and depth; without it every pixel is written (sky on a miss).
    pub depth: Option<HostDepth>,
    /// Places the octree's world (the space of its cube) in the host's world.
    pub instance: glam::Mat4,
}

impl<'a> FrameRequest<'a> {
    /// A frame into `target` in slot 0, with the settings' camera, no depth, no transform.
    pub fn new(target: RenderTarget<'a>) -> Self {
        FrameRequest { target, slot: 0, camera: None, depth: None, instance: glam::Mat4::IDENTITY }
    }
}

/// How a renderer is built ([`Renderer::with_options`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RendererOptions {
    /// The most AO rays per pixel a frame may ask for (at most 64).
    pub ao_capacity: u32,
    /// Frames that may be recorded before the first of them completes (1..=8): each slot
    /// has its own uniform block, depth exchange buffer and descriptor sets.
    pub frames_in_flight: u32,
}

impl Default for RendererOptions {
    fn default() -> Self {
        RendererOptions { ao_capacity: 4, frames_in_flight: 1 }
    }
}

/// Most frame-in-flight slots of one renderer.
pub const MAX_FRAMES_IN_FLIGHT: u32 = 8;

/// GPU time of each pass of one frame (milliseconds), from timestamps.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct FrameTimings {
    /// Beam pre-pass (0 when off).
    pub beam_ms: f64,
    /// Primary ray generation.
    pub raygen_ms: f64,
    /// Primary trace.
    pub primary_trace_ms: f64,
    /// Shadow and AO ray generation, and the cone pass when cones are on.
    pub secondary_ms: f64,
    /// Shadow trace.
    pub shadow_trace_ms: f64,
    /// AO trace.
    pub ao_trace_ms: f64,
    /// Shading.
    pub shade_ms: f64,
    /// Whole frame, first to last timestamp.
    pub total_ms: f64,
}

/// Timestamps one timed frame writes.
pub const FRAME_TIMESTAMPS: u32 = 8;

impl FrameTimings {
    /// From the [`FRAME_TIMESTAMPS`] nanosecond values of one frame.
    pub fn from_ns(ts: &[f64]) -> Self {
        let d = |a: usize, b: usize| (ts[b] - ts[a]) * 1e-6;
        FrameTimings {
            beam_ms: d(0, 1),
            raygen_ms: d(1, 2),
            primary_trace_ms: d(2, 3),
            secondary_ms: d(3, 4),
            shadow_trace_ms: d(4, 5),
            ao_trace_ms: d(5, 6),
            shade_ms: d(6, 7),
            total_ms: d(0, 7),
        }
    }
}

/// A frame's outputs read back to the CPU (standalone path).
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOutput {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Row-major RGBA8, row 0 at the top.
    pub rgba: Vec<u8>,
    /// World distance from the eye per pixel; +inf on a miss.
    pub depth: Vec<f32>,
    /// Shading normal per pixel (zero on a miss).
    pub normal: Vec<[f32; 3]>,
    /// Iterations of each pixel's primary ray.
    pub iterations: Vec<u32>,
    /// The primary G-buffer records per pixel.
    pub hits: Vec<TraceHit>,
}

/// The binning kernels bound to the renderer's three ray/hit buffer pairs, and the trace
/// set over the binned rays.
struct BinningPasses {
    binner: Binner,
    sorted_set: DescriptorSet,
    primary: BinningBinding,
    shadow: BinningBinding,
    ao: BinningBinding,
}

/// Which ray buffers a trace dispatch reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RayBatch {
    /// The primary rays.
    Primary,
    /// The shadow rays (one per primary ray slot).
    Shadow,
    /// The AO rays (`ao_rays` per primary ray slot).
    Ao,
}

/// A trace kernel from outside the renderer, recorded in place of the scene's own (the
/// paged trace of `stream::gpu`): it traces `count` rays of the batch's ray buffer into
/// its hit buffer ([`Renderer::batch_buffers`]). The renderer orders it like its own.
pub trait TraceHook {
    /// Records the trace of `count` rays of `batch`.
    fn record_trace(
        &self,
        rec: &mut Recorder<'_>,
        label: &str,
        batch: RayBatch,
        count: u32,
    ) -> RenderResult<()>;

    /// The edit overlay the frame's secondary and shade passes read (their overlay
    /// variants, docs/EDITING.md) when the trace is octree ∘ overlay; `None`: the scene's.
    fn overlay(&self) -> Option<OverlayShading<'_>> {
        None
    }
}

/// What the overlay variants of secondary and shade read: the overlay's bricks and the
/// primary trace's voxel records (16 bytes a primary ray; `render::overlay`).
#[derive(Clone, Copy, Debug)]
pub struct OverlayShading<'a> {
    /// The bricks (`OverlayWords`).
    pub words: &'a Buffer,
    /// The primary rays' voxel records (`OverlayVoxels`).
    pub voxels: &'a Buffer,
}

/// The overlay variants of secondary and shade, made on the first overlay frame, and
/// their sets for one pair of overlay buffers (made again when the buffers change).
struct OverlayPasses {
    buffers: [vk::Buffer; 2],
    secondary: ComputeKernel,
    shade: ComputeKernel,
    shade_hdr: Option<ComputeKernel>,
    /// Per frame-in-flight slot.
    secondary_sets: Vec<DescriptorSet>,
    /// Per slot, target view and HDR flag.
    shade_sets: Vec<(usize, vk::ImageView, bool, DescriptorSet)>,
}

/// Storage buffer usage of the per-frame buffers.
const STORAGE: vk::BufferUsageFlags = vk::BufferUsageFlags::STORAGE_BUFFER;

/// The render passes of one image size, with their buffers. One frame at a time: the host
/// must not execute two frames of the same renderer concurrently.
pub struct Renderer {
    ctx: GpuContext,
    tracer: SceneTracer,
    raygen: ComputeKernel,
    beam: ComputeKernel,
    secondary: ComputeKernel,
    shade: ComputeKernel,
    /// The HDR variant of `shade`, made on the first HDR frame.
    shade_hdr: Option<ComputeKernel>,
    /// Per frame-in-flight slot.
    slots: Vec<FrameSlot>,
    primary_rays: Buffer,
    primary_hits: Buffer,
    shadow_hits: Buffer,
    ao_hits: Buffer,
    aov: Buffer,
    beam_rays: u32,
    primary_set: DescriptorSet,
    shadow_set: DescriptorSet,
    ao_set: DescriptorSet,
    shadow_rays: Buffer,
    ao_rays: Buffer,
    // Kept alive for the beam sets.
    _coarse: Buffer,
    /// Created on the first frame that bins its rays.
    binning: Option<BinningPasses>,
    /// Created on the first frame of octree ∘ edit overlay.
    overlay: Option<OverlayPasses>,
    cone: ConePass,
    width: u32,
    height: u32,
    ray_count: u32,
    ao_capacity: u32,
}

/// What one frame-in-flight slot owns: the uniform block and the depth exchange buffer,
/// and the sets that bind them.
struct FrameSlot {
    frame: Buffer,
    /// The host's depth, copied in before shade and back after it (depth compositing).
    depth: Buffer,
    raygen_set: DescriptorSet,
    beam_set: DescriptorSet,
    secondary_set: DescriptorSet,
    /// Shade sets per target view and HDR flag (the image binding differs).
    shade_sets: Vec<(vk::ImageView, bool, DescriptorSet)>,
}

impl Renderer {
    /// Passes and buffers for `width` x `height` images of scenes like `scene` (same
    /// contour flag), with room for `ao_capacity` AO rays per pixel; one frame in flight.
    pub fn new(
        ctx: &GpuContext,
        scene: &GpuScene,
        width: u32,
        height: u32,
        ao_capacity: u32,
    ) -> RenderResult<Self> {
        Self::with_options(ctx, scene, width, height, &RendererOptions { ao_capacity, frames_in_flight: 1 })
    }

    /// [`Renderer::new`] with every option: AO capacity and frames in flight. The ray and
    /// hit buffers are shared by all slots (frames of one renderer execute one after the
    /// other on the queue, ordered by the barrier each frame begins with); what the host
    /// could overwrite while an earlier frame still runs is per slot.
    pub fn with_options(
        ctx: &GpuContext,
        scene: &GpuScene,
        width: u32,
        height: u32,
        options: &RendererOptions,
    ) -> RenderResult<Self> {
        let ao_capacity = options.ao_capacity;
        if options.frames_in_flight == 0 || options.frames_in_flight > MAX_FRAMES_IN_FLIGHT {
            return Err(RenderError::InvalidArgument(format!(
                "{} frames in flight (1..={MAX_FRAMES_IN_FLIGHT})",
                options.frames_in_flight
            )));
        }
        let max = ctx.info().max_image_dimension_2d.min(16384);
        if width == 0 || height == 0 || width > max || height > max {
            return Err(RenderError::InvalidArgument(format!(
                "image size {width}x{height} (1..={max} per side)"
            )));
        }
        if ao_capacity > 64 {
            return Err(RenderError::InvalidArgument(format!(
                "{ao_capacity} AO rays per pixel (at most 64)"
            )));
        }
        let ray_count = tiled_ray_count(width, height);
        let n = ray_count as u64;
        let ao_n = (n * ao_capacity as u64).max(1);
        // Every storage buffer a frame binds (the binner's copies of the largest batch
        // included) must fit one binding, checked before anything is allocated.
        let size = format!("a {width}x{height} image");
        let smaller = "render a smaller image (--size)";
        check_storage_binding(ctx, &format!("{size} (primary rays)"), n * RAY_BYTES, smaller)?;
        check_storage_binding(
            ctx,
            &format!("{size} (AOV buffer)"),
            width as u64 * height as u64 * 16,
            smaller,
        )?;
        let limit = ctx.info().max_storage_buffer_range as u64;
        let ao_fit = limit / (n * RAY_BYTES).max(1);
        check_storage_binding(
            ctx,
            &format!("{ao_capacity} AO rays per pixel at {width}x{height}"),
            ao_n * RAY_BYTES,
            &format!("use at most {ao_fit} AO rays per pixel (--ao-rays) or a smaller image (--size)"),
        )?;
        let tracer = SceneTracer::new(ctx, scene)?;
        let [beam, secondary, shade] = tracer.frame_kernels();
        let raygen = ctx.kernel(Kernel::Raygen)?;
        let beam = ctx.kernel(beam)?;
        let secondary = ctx.kernel(secondary)?;
        let shade = ctx.kernel(shade)?;
        let buf =
            |name: &str, bytes: u64, usage| ctx.create_buffer(name, bytes, usage, MemoryKind::DeviceLocal);
        let primary_rays = buf("esvo primary rays", n * RAY_BYTES, STORAGE)?;
        let primary_hits = buf("esvo primary hits", n * HIT_BYTES, STORAGE)?;
        let shadow_rays = buf("esvo shadow rays", n * RAY_BYTES, STORAGE)?;
        let shadow_hits = buf("esvo shadow hits", n * HIT_BYTES, STORAGE)?;
        let ao_rays = buf("esvo ao rays", ao_n * RAY_BYTES, STORAGE)?;
        let ao_hits = buf("esvo ao hits", ao_n * HIT_BYTES, STORAGE)?;
        let aov = buf("esvo aov", width as u64 * height as u64 * 16, STORAGE)?;
        let beam_rays = (width.div_ceil(BEAM_BLOCK) + 1) * (height.div_ceil(BEAM_BLOCK) + 1);
        let coarse = buf("esvo beam coarse t", beam_rays as u64 * 4, STORAGE)?;
        // Sets are written through the kernel table's binding names (abi::KERNELS).
        let mut slots = Vec::with_capacity(options.frames_in_flight as usize);
        for k in 0..options.frames_in_flight {
            let frame = buf(
                &format!("esvo frame params {k}"),
                std::mem::size_of::<FrameParams>() as u64,
                vk::BufferUsageFlags::UNIFORM_BUFFER,
            )?;
            let depth = buf(&format!("esvo host depth {k}"), width as u64 * height as u64 * 4, STORAGE)?;
            let b = Resource::Buffer;
            let raygen_set = raygen.descriptor_set_named(&[
                ("Frame", b(&frame)),
                ("Rays", b(&primary_rays)),
                ("Coarse", b(&coarse)),
            ])?;
            let beam_set = beam.descriptor_set_named(&[("Frame", b(&frame)), ("Coarse", b(&coarse))])?;
            let secondary_set = secondary.descriptor_set_named(&secondary_bindings(
                &frame,
                &primary_rays,
                &primary_hits,
                &shadow_rays,
                &ao_rays,
            ))?;
            slots.push(FrameSlot {
                frame,
                depth,
                raygen_set,
                beam_set,
                secondary_set,
                shade_sets: Vec::new(),
            });
        }
        let primary_set = tracer.bind(&primary_rays, &primary_hits)?;
        let shadow_set = tracer.bind(&shadow_rays, &shadow_hits)?;
        let ao_set = tracer.bind(&ao_rays, &ao_hits)?;
        let frames: Vec<&Buffer> = slots.iter().map(|s| &s.frame).collect();
        let cone = ConePass::new(ctx, &frames, &primary_rays, &primary_hits, ray_count)?;
        Ok(Renderer {
            ctx: ctx.clone(),
            tracer,
            raygen,
            beam,
            secondary,
            shade,
            shade_hdr: None,
            slots,
            primary_rays,
            primary_hits,
            shadow_hits,
            ao_hits,
            aov,
            beam_rays,
            primary_set,
            shadow_set,
            ao_set,
            shadow_rays,
            ao_rays,
            _coarse: coarse,
            binning: None,
            overlay: None,
            cone,
            width,
            height,
            ray_count,
            ao_capacity,
        })
    }

    /// Image width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Image height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }
    /// Threads (rays) of one primary pass: whole 8x8 tiles.
    pub fn ray_count(&self) -> u32 {
        self.ray_count
    }
    /// The most AO rays per pixel a frame may ask for.
    pub fn ao_capacity(&self) -> u32 {
        self.ao_capacity
    }
    /// Frame-in-flight slots ([`FrameRequest::slot`] is below this).
    pub fn frames_in_flight(&self) -> u32 {
        self.slots.len() as u32
    }
    /// Per pixel (row-major): shading normal xyz and world depth (w), written by shade.
    pub fn aov_buffer(&self) -> &Buffer {
        &self.aov
    }
    /// The ray and hit buffers of a trace batch.
    pub fn batch_buffers(&self, batch: RayBatch) -> (&Buffer, &Buffer) {
        match batch {
            RayBatch::Primary => (&self.primary_rays, &self.primary_hits),
            RayBatch::Shadow => (&self.shadow_rays, &self.shadow_hits),
            RayBatch::Ao => (&self.ao_rays, &self.ao_hits),
        }
    }
    /// Primary G-buffer records in ray order ([`pixel_of_ray`]).
    pub fn primary_hits_buffer(&self) -> &Buffer {
        &self.primary_hits
    }

    /// Shadow-ray G-buffer records (one per primary ray slot).
    pub fn shadow_hits_buffer(&self) -> &Buffer {
        &self.shadow_hits
    }
    /// AO-ray G-buffer records (`ao_rays` consecutive records per primary ray slot).
    pub fn ao_hits_buffer(&self) -> &Buffer {
        &self.ao_hits
    }

    /// Cone-traced `[sun visibility, AO]` per primary ray slot (-1 where ray-traced).
    pub fn cone_buffer(&self) -> &Buffer {
        self.cone.factors()
    }

    /// The uniform block of a frame.
    pub fn frame_params(&self, scene: &GpuScene, settings: &FrameSettings) -> RenderResult<FrameParams> {
        let gen = RayGen::new(&settings.camera, &scene.cube(), self.width, self.height);
        self.frame_params_of(scene, settings, &gen)
    }

    /// The uniform block of a frame with the rays of `gen`.
    fn frame_params_of(
        &self,
        scene: &GpuScene,
        settings: &FrameSettings,
        gen: &RayGen,
    ) -> RenderResult<FrameParams> {
        self.tracer.check(scene)?;
        if settings.lighting.ao_rays > self.ao_capacity {
            return Err(RenderError::InvalidArgument(format!(
                "{} AO rays per pixel requested; this renderer has room for {}",
                settings.lighting.ao_rays, self.ao_capacity
            )));
        }
        if !(settings.lod_scale.is_finite() && settings.lod_scale >= 0.0) {
            return Err(RenderError::InvalidArgument(format!(
                "LOD scale {} must be finite and >= 0",
                settings.lod_scale
            )));
        }
        let mut p = FrameParams::new(
            gen,
            &scene.cube(),
            &settings.lighting,
            self.ray_count,
            settings.shading,
            scene.attributes(),
            settings.seed,
            scene.root(),
        );
        p.set_scene(scene);
        p.beam = u32::from(settings.beam);
        p.lod_scale = settings.lod_scale;
        if settings.ao == Tracing::Cone {
            // No AO rays: the cone pass gives the factor.
            p.ao_rays = 0;
        }
        Ok(p)
    }

    fn ensure_binning(&mut self) -> RenderResult<()> {
        if self.binning.is_none() {
            let capacity = self.ray_count.max(self.ray_count * self.ao_capacity);
            let binner = Binner::new(&self.ctx, capacity)?;
            let sorted_set = self.tracer.bind(binner.sorted_rays(), binner.sorted_hits())?;
            let primary = binner.bind(&self.primary_rays, &self.primary_hits)?;
            let shadow = binner.bind(&self.shadow_rays, &self.shadow_hits)?;
            let ao = binner.bind(&self.ao_rays, &self.ao_hits)?;
            self.binning = Some(BinningPasses { binner, sorted_set, primary, shadow, ao });
        }
        Ok(())
    }

    /// One trace dispatch of `count` rays, binned first when `cfg` asks for it.
    fn record_trace(
        &self,
        rec: &mut Recorder<'_>,
        label: &str,
        scene: &GpuScene,
        batch: RayBatch,
        count: u32,
        cfg: Option<&BinningConfig>,
    ) -> RenderResult<()> {
        let (set, binned) = match batch {
            RayBatch::Primary => (&self.primary_set, self.binning.as_ref().map(|b| &b.primary)),
            RayBatch::Shadow => (&self.shadow_set, self.binning.as_ref().map(|b| &b.shadow)),
            RayBatch::Ao => (&self.ao_set, self.binning.as_ref().map(|b| &b.ao)),
        };
        match (cfg, &self.binning, binned) {
            (Some(cfg), Some(passes), Some(binding)) => {
                passes.binner.record_sort(rec, cfg, binding, count)?;
                self.tracer.record(rec, label, scene, &passes.sorted_set, count)?;
                rec.compute_to_compute_barrier();
                passes.binner.record_unpermute(rec, cfg, binding, count)
            }
            _ => self.tracer.record(rec, label, scene, set, count),
        }
    }

    /// A trace batch by `hook`, or by the scene's kernel (binned when `cfg` asks).
    #[allow(clippy::too_many_arguments)]
    fn trace_batch(
        &self,
        rec: &mut Recorder<'_>,
        label: &str,
        scene: &GpuScene,
        batch: RayBatch,
        count: u32,
        cfg: Option<&BinningConfig>,
        hook: Option<&dyn TraceHook>,
    ) -> RenderResult<()> {
        match hook {
            Some(h) => h.record_trace(rec, label, batch, count),
            None => self.record_trace(rec, label, scene, batch, count, cfg),
        }
    }

    /// Records one frame into `rec`. The target must be in `GENERAL` layout when the
    /// commands execute; the host orders earlier and later uses of it (EMBEDDING.md).
    pub fn record(
        &mut self,
        rec: &mut Recorder<'_>,
        scene: &GpuScene,
        settings: &FrameSettings,
        target: RenderTarget<'_>,
    ) -> RenderResult<()> {
        self.record_timed(rec, scene, settings, target, None)
    }

    /// [`Renderer::record`] that also writes [`FRAME_TIMESTAMPS`] timestamps into `pool`
    /// from index `first` (read them with [`FrameTimings::from_ns`]). The pool range must
    /// have been reset.
    pub fn record_timed(
        &mut self,
        rec: &mut Recorder<'_>,
        scene: &GpuScene,
        settings: &FrameSettings,
        target: RenderTarget<'_>,
        timestamps: Option<(&QueryPool, u32)>,
    ) -> RenderResult<()> {
        self.record_frame_timed(rec, scene, settings, &FrameRequest::new(target), timestamps)
    }

    /// Records one frame as `request` describes: its slot, target, and optionally the
    /// host's camera matrices, depth image and instance transform (docs/EMBEDDING.md).
    pub fn record_frame(
        &mut self,
        rec: &mut Recorder<'_>,
        scene: &GpuScene,
        settings: &FrameSettings,
        request: &FrameRequest<'_>,
    ) -> RenderResult<()> {
        self.record_frame_timed(rec, scene, settings, request, None)
    }

    /// The push constants of shade and the ray generator of `request`.
    fn composite(
        &self,
        scene: &GpuScene,
        settings: &FrameSettings,
        request: &FrameRequest<'_>,
    ) -> RenderResult<(RayGen, ShadePush)> {
        let cube = scene.cube();
        let mut push = ShadePush { depth_test: DEPTH_TEST_NONE, ..Default::default() };
        let camera = match (request.camera, request.depth) {
            (Some(c), _) => c,
            (None, Some(_)) => {
                return Err(RenderError::InvalidArgument(
                    "depth compositing needs the host's camera matrices (FrameRequest::camera)".into(),
                ))
            }
            (None, None) if request.instance == glam::Mat4::IDENTITY => {
                return Ok((RayGen::new(&settings.camera, &cube, self.width, self.height), push));
            }
            (None, None) => MatrixCamera::from_camera(
                &settings.camera,
                self.width as f32 / self.height as f32,
                0.01,
                1000.0,
            ),
        };
        if !request.instance.is_finite() || request.instance.determinant() == 0.0 {
            return Err(RenderError::InvalidArgument("the instance transform is not invertible".into()));
        }
        let gen = camera.ray_gen(&request.instance, &cube, self.width, self.height).ok_or_else(|| {
            RenderError::InvalidArgument(
                "the camera matrices are not an invertible perspective projection".into(),
            )
        })?;
        if let Some(depth) = request.depth {
            if (depth.width, depth.height) != (self.width, self.height) {
                return Err(RenderError::InvalidArgument(format!(
                    "depth image is {}x{}; the renderer renders {}x{}",
                    depth.width, depth.height, self.width, self.height
                )));
            }
            if depth.image == vk::Image::null() {
                return Err(RenderError::InvalidArgument("a null depth image".into()));
            }
            push.depth_test = match camera.depth {
                DepthConvention::Standard => DEPTH_TEST_LESS,
                DepthConvention::Reversed => DEPTH_TEST_GREATER,
            };
            push.clip_from_octree = camera.clip_from_octree(&request.instance, &cube).to_cols_array_2d();
        }
        Ok((gen, push))
    }

    /// [`Renderer::record_frame`] with optional timestamps (as [`Renderer::record_timed`]).
    pub fn record_frame_timed(
        &mut self,
        rec: &mut Recorder<'_>,
        scene: &GpuScene,
        settings: &FrameSettings,
        request: &FrameRequest<'_>,
        timestamps: Option<(&QueryPool, u32)>,
    ) -> RenderResult<()> {
        self.record_frame_inner(rec, scene, settings, request, timestamps, None)
    }

    /// [`Renderer::record_frame`] with every trace recorded by `hook` instead of the
    /// scene's kernel (docs/STREAMING.md). The beam pre-pass, binning and cones read the
    /// scene's words themselves, so a hooked frame must have them off.
    pub fn record_frame_hooked(
        &mut self,
        rec: &mut Recorder<'_>,
        scene: &GpuScene,
        settings: &FrameSettings,
        request: &FrameRequest<'_>,
        hook: &dyn TraceHook,
    ) -> RenderResult<()> {
        let binned = settings.binning.is_some_and(|b| b.mode != BinningMode::None);
        let cones = settings.shading == ShadingMode::Full && cone_flags(settings.ao, settings.shadows) != 0;
        if settings.beam || binned || cones {
            return Err(RenderError::InvalidArgument(
                "a frame with an external trace needs the beam pre-pass, binning and cones off".into(),
            ));
        }
        self.record_frame_inner(rec, scene, settings, request, None, Some(hook))
    }

    /// The frame of [`Renderer::record_frame_timed`], traced by `hook` when given.
    fn record_frame_inner(
        &mut self,
        rec: &mut Recorder<'_>,
        scene: &GpuScene,
        settings: &FrameSettings,
        request: &FrameRequest<'_>,
        timestamps: Option<(&QueryPool, u32)>,
        hook: Option<&dyn TraceHook>,
    ) -> RenderResult<()> {
        let slot = request.slot as usize;
        if slot >= self.slots.len() {
            return Err(RenderError::InvalidArgument(format!(
                "frame slot {slot}; the renderer has {} frames in flight",
                self.slots.len()
            )));
        }
        let (gen, push) = self.composite(scene, settings, request)?;
        let params = self.frame_params_of(scene, settings, &gen)?;
        let shade_index = self.shade_set(slot, request.target)?;
        let overlay_shade = match hook.and_then(|h| h.overlay()) {
            Some(ov) => Some(self.overlay_sets(slot, request.target, ov)?),
            None => None,
        };
        let binning = settings.binning.filter(|b| b.mode != BinningMode::None);
        if binning.is_some() {
            self.ensure_binning()?;
        }
        let overlay = overlay_shade.and(self.overlay.as_ref());
        let cfg = binning.as_ref();
        let stamp = |rec: &mut Recorder<'_>, k: u32| -> RenderResult<()> {
            if let Some((pool, first)) = timestamps {
                rec.write_timestamp(pool, first + k)?;
            }
            Ok(())
        };
        let groups = [self.ray_count.div_ceil(WORKGROUP_SIZE), 1, 1];
        rec.begin_label("esvo frame");
        // The previous frame's reads and writes of every buffer (and of the uniform block)
        // are done before this frame rewrites them.
        // (Transfer too: the depth copies of an earlier frame of this slot.)
        rec.memory_barrier(
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE,
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE,
        );
        // Cones only serve full shading; otherwise every factor reads "ray-traced".
        let full = settings.shading == ShadingMode::Full;
        let cones = if full { cone_flags(settings.ao, settings.shadows) } else { 0 };
        if cones == 0 {
            self.cone.record_rays_only(rec)?;
        }
        rec.update_buffer(&self.slots[slot].frame, 0, bytemuck::bytes_of(&params))?;
        if let Some(depth) = request.depth {
            // The host's depth into this slot's buffer, for shade to test against.
            let size = (depth.width, depth.height);
            rec.copy_host_depth(depth.image, size, depth.layout, &self.slots[slot].depth, false)?;
        }
        rec.memory_barrier(
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_WRITE,
            vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::UNIFORM_READ | vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE,
        );
        stamp(rec, 0)?;
        if settings.beam {
            let beam_groups = [self.beam_rays.div_ceil(WORKGROUP_SIZE), 1, 1];
            rec.dispatch_pass(
                "esvo beam pre-pass",
                &self.beam.pipeline,
                &[&self.slots[slot].beam_set],
                &[],
                beam_groups,
            )?;
            rec.compute_to_compute_barrier();
        }
        stamp(rec, 1)?;
        rec.dispatch_pass(
            "esvo raygen",
            &self.raygen.pipeline,
            &[&self.slots[slot].raygen_set],
            &[],
            groups,
        )?;
        rec.compute_to_compute_barrier();
        stamp(rec, 2)?;
        self.trace_batch(rec, "esvo trace primary", scene, RayBatch::Primary, self.ray_count, cfg, hook)?;
        rec.compute_to_compute_barrier();
        stamp(rec, 3)?;
        let ao = params.ao_rays;
        if cones != 0 {
            self.cone.record(rec, slot, scene, cones, &settings.cone, self.ray_count)?;
        }
        let ray_shadows = settings.shadows == Tracing::Rays;
        if full && (ray_shadows || ao > 0) {
            let (secondary, set) = match overlay {
                Some(o) => (&o.secondary, &o.secondary_sets[slot]),
                None => (&self.secondary, &self.slots[slot].secondary_set),
            };
            rec.dispatch_pass("esvo secondary rays", &secondary.pipeline, &[set], &[], groups)?;
            rec.compute_to_compute_barrier();
        }
        stamp(rec, 4)?;
        if full && ray_shadows {
            self.trace_batch(rec, "esvo trace shadow", scene, RayBatch::Shadow, self.ray_count, cfg, hook)?;
            if cfg.is_some() {
                // The binned AO pass below reuses the binner's scratch buffers.
                rec.compute_to_compute_barrier();
            }
        }
        stamp(rec, 5)?;
        if full && ao > 0 {
            self.trace_batch(rec, "esvo trace ao", scene, RayBatch::Ao, self.ray_count * ao, cfg, hook)?;
        }
        rec.compute_to_compute_barrier();
        stamp(rec, 6)?;
        let (_, hdr, plain_set) = &self.slots[slot].shade_sets[shade_index];
        let mut set = plain_set;
        let mut shade = if *hdr { self.shade_hdr.as_ref().unwrap_or(&self.shade) } else { &self.shade };
        if let (Some(o), Some(k)) = (overlay, overlay_shade) {
            set = &o.shade_sets[k].3;
            shade = if *hdr { o.shade_hdr.as_ref().unwrap_or(&o.shade) } else { &o.shade };
        }
        rec.dispatch_pass("esvo shade", &shade.pipeline, &[set], bytemuck::bytes_of(&push), groups)?;
        if let Some(depth) = request.depth {
            // Shade's depth writes back into the host's image.
            rec.memory_barrier(
                vk::PipelineStageFlags::COMPUTE_SHADER,
                vk::AccessFlags::SHADER_WRITE,
                vk::PipelineStageFlags::TRANSFER,
                vk::AccessFlags::TRANSFER_READ,
            );
            let size = (depth.width, depth.height);
            rec.copy_host_depth(depth.image, size, depth.layout, &self.slots[slot].depth, true)?;
        }
        stamp(rec, 7)?;
        rec.end_label();
        Ok(())
    }

    /// The view, size, image binding and HDR flag of a target.
    fn target_binding(
        target: RenderTarget<'_>,
    ) -> RenderResult<(vk::ImageView, u32, u32, Resource<'_>, bool)> {
        Ok(match target {
            RenderTarget::Image(img) => {
                if img.format() != ImageFormat::Rgba8 {
                    return Err(RenderError::InvalidArgument(format!(
                        "target image `{}` is not RGBA8",
                        img.name()
                    )));
                }
                (img.view(), img.width(), img.height(), Resource::Image(img), false)
            }
            RenderTarget::HostView { view, width, height } => {
                (view, width, height, Resource::HostImageView(view), false)
            }
            RenderTarget::HostImage { view, width, height, format } => {
                (view, width, height, Resource::HostImageView(view), format == TargetFormat::Rgba16Float)
            }
        })
    }

    /// The index of the overlay variant's shade set of `slot` and `target` (after
    /// [`Renderer::shade_set`] checked the target), making the variants and sets first.
    fn overlay_sets(
        &mut self,
        slot: usize,
        target: RenderTarget<'_>,
        ov: OverlayShading<'_>,
    ) -> RenderResult<usize> {
        let key = [ov.words.raw(), ov.voxels.raw()];
        let mut o = match self.overlay.take() {
            Some(o) => o,
            None => OverlayPasses {
                buffers: key,
                secondary: self.ctx.kernel(Kernel::SecondaryOverlay)?,
                shade: self.ctx.kernel(Kernel::ShadeOverlay)?,
                shade_hdr: None,
                secondary_sets: Vec::new(),
                shade_sets: Vec::new(),
            },
        };
        // The passes go back whatever the outcome: their kernels outlive a failed set.
        let found = self.fill_overlay_sets(&mut o, key, slot, target, ov);
        self.overlay = Some(o);
        found
    }

    fn fill_overlay_sets(
        &self,
        o: &mut OverlayPasses,
        key: [vk::Buffer; 2],
        slot: usize,
        target: RenderTarget<'_>,
        ov: OverlayShading<'_>,
    ) -> RenderResult<usize> {
        let (view, _, _, resource, hdr) = Self::target_binding(target)?;
        if o.buffers != key {
            // New overlay buffers (they grew): the sets of the old ones are stale.
            o.buffers = key;
            o.secondary_sets.clear();
            o.shade_sets.clear();
        }
        let b = Resource::Buffer;
        let overlay = [("OverlayWords", b(ov.words)), ("OverlayVoxels", b(ov.voxels))];
        if o.secondary_sets.is_empty() {
            for fs in &self.slots {
                let named = self.secondary_bindings(&fs.frame);
                o.secondary_sets
                    .push(o.secondary.descriptor_set_named(&[&named[..], &overlay[..]].concat())?);
            }
        }
        if let Some(k) = o.shade_sets.iter().position(|e| e.0 == slot && e.1 == view && e.2 == hdr) {
            return Ok(k);
        }
        if hdr && o.shade_hdr.is_none() {
            o.shade_hdr = Some(self.ctx.kernel(Kernel::ShadeOverlayHdr)?);
        }
        let shade = if hdr { o.shade_hdr.as_ref().unwrap_or(&o.shade) } else { &o.shade };
        let named = self.shade_bindings(&self.slots[slot], resource);
        let set = shade.descriptor_set_named(&[&named[..], &overlay[..]].concat())?;
        o.shade_sets.push((slot, view, hdr, set));
        Ok(o.shade_sets.len() - 1)
    }

    /// What every variant of the secondary pass binds, for the frame parameters `frame`.
    fn secondary_bindings<'a>(&'a self, frame: &'a Buffer) -> [(&'static str, Resource<'a>); 5] {
        secondary_bindings(frame, &self.primary_rays, &self.primary_hits, &self.shadow_rays, &self.ao_rays)
    }

    /// What every variant of the shade pass binds, for frame slot `fs` writing `out`.
    fn shade_bindings<'a>(
        &'a self,
        fs: &'a FrameSlot,
        out: Resource<'a>,
    ) -> [(&'static str, Resource<'a>); 9] {
        let b = Resource::Buffer;
        [
            ("Frame", b(&fs.frame)),
            ("Primary", b(&self.primary_rays)),
            ("PrimaryHits", b(&self.primary_hits)),
            ("ShadowHits", b(&self.shadow_hits)),
            ("AoHits", b(&self.ao_hits)),
            ("Aov", b(&self.aov)),
            ("out_image", out),
            ("HostDepth", b(&fs.depth)),
            ("Cone", b(self.cone.factors())),
        ]
    }

    fn shade_set(&mut self, slot: usize, target: RenderTarget<'_>) -> RenderResult<usize> {
        let (view, w, h, resource, hdr) = Self::target_binding(target)?;
        if (w, h) != (self.width, self.height) {
            return Err(RenderError::InvalidArgument(format!(
                "target is {w}x{h}; the renderer renders {}x{}",
                self.width, self.height
            )));
        }
        if let Some(k) = self.slots[slot].shade_sets.iter().position(|(v, f, _)| *v == view && *f == hdr) {
            return Ok(k);
        }
        if hdr && self.shade_hdr.is_none() {
            let kernel = match self.tracer.frame_kernels()[2] {
                Kernel::ShadeDag => Kernel::ShadeDagHdr,
                _ => Kernel::ShadeHdr,
            };
            self.shade_hdr = Some(self.ctx.kernel(kernel)?);
        }
        let shade = if hdr { self.shade_hdr.as_ref().unwrap_or(&self.shade) } else { &self.shade };
        let set = shade.descriptor_set_named(&self.shade_bindings(&self.slots[slot], resource))?;
        let sets = &mut self.slots[slot].shade_sets;
        sets.push((view, hdr, set));
        Ok(sets.len() - 1)
    }

    /// Forgets the descriptor set of a host view (call before destroying a view that this
    /// renderer wrote, if the renderer lives on).
    pub fn forget_target(&mut self, view: vk::ImageView) {
        for slot in &mut self.slots {
            slot.shade_sets.retain(|(v, _, _)| *v != view);
        }
        if let Some(o) = &mut self.overlay {
            o.shade_sets.retain(|e| e.1 != view);
        }
    }

    /// Standalone frame: renders into an esvo image in one submission and reads back the
    /// pixels, the AOVs and the primary G-buffer.
    pub fn render(&mut self, scene: &GpuScene, settings: &FrameSettings) -> RenderResult<RenderOutput> {
        let ctx = self.ctx.clone();
        let image = ctx.create_storage_image("esvo output", self.width, self.height, ImageFormat::Rgba8)?;
        ctx.one_shot("esvo render", |rec| {
            rec.image_to_general(&image)?;
            self.record(rec, scene, settings, RenderTarget::Image(&image)).map_err(to_gpu_error)?;
            rec.compute_to_compute_barrier();
            Ok(())
        })?;
        let rgba = ctx.read_image(&image)?;
        self.forget_target(image.view());
        self.read_output(rgba)
    }

    /// Like [`Renderer::render`] with `frames` timed frames after `warmup` untimed ones;
    /// returns each timed frame's pass timings (one submission per frame).
    pub fn time_frames(
        &mut self,
        scene: &GpuScene,
        settings: &FrameSettings,
        warmup: u32,
        frames: u32,
    ) -> RenderResult<Vec<FrameTimings>> {
        let ctx = self.ctx.clone();
        let image =
            ctx.create_storage_image("esvo bench output", self.width, self.height, ImageFormat::Rgba8)?;
        let pool = ctx.create_query_pool("esvo frame timestamps", QueryKind::Timestamp, FRAME_TIMESTAMPS)?;
        let mut out = Vec::new();
        for k in 0..warmup + frames {
            ctx.one_shot("esvo timed frame", |rec| {
                rec.reset_queries(&pool)?;
                rec.image_to_general(&image)?;
                self.record_timed(rec, scene, settings, RenderTarget::Image(&image), Some((&pool, 0)))
                    .map_err(to_gpu_error)?;
                Ok(())
            })?;
            if k >= warmup {
                out.push(FrameTimings::from_ns(&pool.read_timestamps_ns()?));
            }
        }
        self.forget_target(image.view());
        Ok(out)
    }

    /// The outputs of the last frame, once it completed, with the target's pixels `rgba`
    /// (read back by the caller): AOVs and G-buffer as [`Renderer::render`] returns them.
    pub fn read_frame_output(&self, rgba: Vec<u8>) -> RenderResult<RenderOutput> {
        self.read_output(rgba)
    }

    fn read_output(&self, rgba: Vec<u8>) -> RenderResult<RenderOutput> {
        let aov: Vec<[f32; 4]> = self.ctx.read_buffer(&self.aov)?;
        let records: Vec<[u32; 4]> = self.ctx.read_buffer(&self.primary_hits)?;
        let (w, h) = (self.width, self.height);
        let mut hits = vec![TraceHit::from_record([2.0f32.to_bits(), 0, 0, 0]); (w * h) as usize];
        for (r, rec) in records.iter().enumerate() {
            if let Some((x, y)) = pixel_of_ray(r as u32, w, h) {
                hits[(y * w + x) as usize] = TraceHit::from_record(*rec);
            }
        }
        Ok(RenderOutput {
            width: w,
            height: h,
            rgba,
            depth: aov.iter().map(|a| a[3]).collect(),
            normal: aov.iter().map(|a| [a[0], a[1], a[2]]).collect(),
            iterations: hits.iter().map(|h| h.iterations).collect(),
            hits,
        })
    }
}

/// The standalone path: a renderer for one frame of `width` x `height`, its pixels back.
pub fn render_to_rgba8(
    ctx: &GpuContext,
    scene: &GpuScene,
    settings: &FrameSettings,
    width: u32,
    height: u32,
) -> RenderResult<RenderOutput> {
    let mut r = Renderer::new(ctx, scene, width, height, settings.lighting.ao_rays)?;
    r.render(scene, settings)
}

/// Fails when a storage buffer of `bytes` cannot be bound whole on this device
/// (`maxStorageBufferRange`); `what` names the request and `advice` what to lower.
pub(crate) fn check_storage_binding(
    ctx: &GpuContext,
    what: &str,
    bytes: u64,
    advice: &str,
) -> RenderResult<()> {
    let limit = ctx.info().max_storage_buffer_range as u64;
    if bytes <= limit {
        return Ok(());
    }
    let mib = |b: u64| b as f64 / (1u64 << 20) as f64;
    Err(RenderError::InvalidArgument(format!(
        "{what} needs a {:.1} MiB storage buffer, over the device's maxStorageBufferRange of {:.1} MiB: {advice}",
        mib(bytes),
        mib(limit)
    )))
}

fn to_gpu_error(e: RenderError) -> crate::gpu::GpuError {
    match e {
        RenderError::Gpu(g) => g,
        other => crate::gpu::GpuError::InvalidArgument(other.to_string()),
    }
}

/// What every variant of the secondary pass binds (the overlay one adds its two buffers).
fn secondary_bindings<'a>(
    frame: &'a Buffer,
    primary_rays: &'a Buffer,
    primary_hits: &'a Buffer,
    shadow_rays: &'a Buffer,
    ao_rays: &'a Buffer,
) -> [(&'static str, Resource<'a>); 5] {
    let b = Resource::Buffer;
    [
        ("Frame", b(frame)),
        ("Primary", b(primary_rays)),
        ("PrimaryHits", b(primary_hits)),
        ("ShadowRays", b(shadow_rays)),
        ("AoRays", b(ao_rays)),
    ]
}
