//! Rendering while editing: the edit overlay on the GPU ([`GpuOverlay`], updated brick by
//! brick) and the trace of octree ∘ overlay (`glsl/overlay_trace.comp`, [`OverlayTracer`]).
//!
//! [`GpuOverlay::sync`] copies only what changed since the last sync (the dirty bricks
//! and table slots of [`OverlayMirror::sync`]) and says how many bytes it copied. The CPU
//! twin of the trace is `EditedOctree::cast_world` (docs/EDITING.md).
//!
//! [`OverlayFrame`] renders whole frames of octree ∘ overlay: the renderer's own frame
//! ([`Renderer::record_frame_hooked`]) with the overlay trace serving its primary, shadow
//! and AO rays, and the overlay variants of secondary and shade reading the attributes of
//! added and painted voxels from the bricks. A frame with an empty overlay is the plain
//! frame ([`OverlayFrame::set_plain_when_empty`]).

use super::error::{RenderError, RenderResult};
use super::gpu_scene::GpuScene;
use super::renderer::{OverlayShading, RayBatch, TraceHook};
use super::trace::{trace_groups, GpuRay, OneShotTrace, TraceHit, HIT_BYTES};
use super::{FrameRequest, FrameSettings, RenderOutput, RenderTarget, Renderer};
use crate::abi::push::OverlayTracePush;
use crate::abi::{address_words, Kernel};
use crate::constants::{
    GBUF_SCALE_OVERLAY, OVERLAY_BRICK_WORDS, OVERLAY_FRAME_NONE, OVERLAY_FRAME_PRIMARY,
    OVERLAY_FRAME_SECONDARY, OVERLAY_NONE,
};
use crate::edit::gpu::{OverlayChanges, OverlayMirror};
use crate::edit::Overlay;
use crate::gpu::ash::vk;
use crate::gpu::{
    Buffer, ComputeKernel, DescriptorSet, GpuContext, ImageFormat, MemoryKind, Recorder, Resource,
};
use crate::render::binning::BinningMode;
use crate::render::cone::cone_flags;
use crate::render::shade::ShadingMode;

const STORAGE: vk::BufferUsageFlags = vk::BufferUsageFlags::STORAGE_BUFFER;
/// `vkCmdUpdateBuffer` writes at most this many bytes per command.
const UPDATE_CHUNK: usize = 65536;

/// The overlay's table and bricks in device-local buffers.
pub struct GpuOverlay {
    ctx: GpuContext,
    depth: u32,
    mirror: OverlayMirror,
    table: Buffer,
    words: Buffer,
    grid: Buffer,
    last_bytes: u64,
    total_bytes: u64,
    /// Whether the trace reads the occupancy grid and the added voxels' box.
    skipping: bool,
}

impl GpuOverlay {
    /// Empty buffers for an overlay of an octree of `depth` levels (3..=21: a brick
    /// must fit the grid). Call [`GpuOverlay::sync`] to upload edits.
    pub fn new(ctx: &GpuContext, depth: u32) -> RenderResult<Self> {
        if !(3..=crate::format::MAX_DEPTH).contains(&depth) {
            return Err(RenderError::InvalidArgument(format!(
                "an overlay trace needs an octree of depth 3..={} (this one has {depth})",
                crate::format::MAX_DEPTH
            )));
        }
        let mirror = OverlayMirror::new();
        let table = ctx.upload_buffer("esvo overlay table", mirror.table(), STORAGE)?;
        let words = ctx.upload_buffer("esvo overlay bricks", mirror.words(), STORAGE)?;
        let grid = ctx.upload_buffer("esvo overlay grid", mirror.grid(), STORAGE)?;
        Ok(Self {
            ctx: ctx.clone(),
            depth,
            mirror,
            table,
            words,
            grid,
            last_bytes: 0,
            total_bytes: 0,
            skipping: true,
        })
    }

    /// Turns the brick skipping of the trace on (the default) or off: with it off, every
    /// ray probes the table for every brick of the bricks' box it crosses (the trace as it
    /// was before the occupancy grid; the benchmark's "before").
    pub fn set_skipping(&mut self, on: bool) {
        self.skipping = on;
    }

    /// Uploads the bricks of `overlay` changed since the last sync (it consumes
    /// [`Overlay::take_changed`]) and returns the bytes copied to the GPU. Buffers grow
    /// (and are uploaded whole) when the bricks outgrow them; descriptor sets made by
    /// [`OverlayTracer::bind`] before a sync that returns `resized` must be made again.
    pub fn sync(&mut self, overlay: &mut Overlay) -> RenderResult<OverlayChanges> {
        if overlay.depth() != self.depth {
            return Err(RenderError::InvalidArgument(format!(
                "overlay of depth {} on a GPU overlay of depth {}",
                overlay.depth(),
                self.depth
            )));
        }
        let mut ch = self.mirror.sync(overlay);
        let table_bytes = std::mem::size_of_val(self.mirror.table()) as u64;
        let words_bytes = std::mem::size_of_val(self.mirror.words()) as u64;
        let mut bytes = 0u64;
        // Byte ranges still to copy: (which buffer: 0 table, 1 bricks, 2 grid, offset, length).
        let mut ranges: Vec<(u8, usize, usize)> = Vec::new();
        let table_fresh = self.table.size() != table_bytes;
        let words_fresh = self.words.size() != words_bytes;
        if table_fresh {
            self.table = self.ctx.upload_buffer("esvo overlay table", self.mirror.table(), STORAGE)?;
            bytes += table_bytes;
        } else if ch.table_rebuilt {
            ranges.push((0, 0, table_bytes as usize));
        } else {
            ranges.extend(ch.table_slots.iter().map(|&s| (0, s as usize * 16, 16)));
        }
        if words_fresh {
            self.words = self.ctx.upload_buffer("esvo overlay bricks", self.mirror.words(), STORAGE)?;
            bytes += words_bytes;
        } else {
            let brick = OVERLAY_BRICK_WORDS as usize * 4;
            ranges.extend(ch.bricks.iter().map(|&s| (1, s as usize * brick, brick)));
        }
        // The grid's buffer has its full size from the start: only used words are copied.
        if ch.grid_rebuilt {
            ranges.extend((self.mirror.grid_used() > 0).then(|| (2, 0, self.mirror.grid_used() * 4)));
        } else {
            // Runs of consecutive changed words, one copy each.
            let mut run: Option<(usize, usize)> = None;
            for &w in &ch.grid_words {
                let w = w as usize * 4;
                run = match run {
                    Some((at, len)) if at + len == w => Some((at, len + 4)),
                    Some((at, len)) => {
                        ranges.push((2, at, len));
                        Some((w, 4))
                    }
                    None => Some((w, 4)),
                };
            }
            ranges.extend(run.map(|(at, len)| (2, at, len)));
        }
        // New buffers: descriptor sets bound to the old ones must be made again.
        ch.resized = table_fresh || words_fresh;
        if !ranges.is_empty() {
            let table: &[u8] = bytemuck::cast_slice(self.mirror.table());
            let words: &[u8] = bytemuck::cast_slice(self.mirror.words());
            let grid: &[u8] = bytemuck::cast_slice(self.mirror.grid());
            let (tb, wb, gb) = (&self.table, &self.words, &self.grid);
            self.ctx.one_shot("esvo overlay sync", |rec| {
                for &(which, at, len) in &ranges {
                    let (src, dst) = match which {
                        0 => (table, tb),
                        1 => (words, wb),
                        _ => (grid, gb),
                    };
                    for start in (at..at + len).step_by(UPDATE_CHUNK) {
                        let end = (start + UPDATE_CHUNK).min(at + len);
                        rec.update_buffer(dst, start as u64, &src[start..end])?;
                    }
                }
                rec.transfer_to_compute_barrier();
                Ok(())
            })?;
            bytes += ranges.iter().map(|r| r.2 as u64).sum::<u64>();
        }
        self.last_bytes = bytes;
        self.total_bytes += bytes;
        Ok(ch)
    }

    /// Bytes the last [`GpuOverlay::sync`] copied to the GPU.
    pub fn last_upload_bytes(&self) -> u64 {
        self.last_bytes
    }

    /// Bytes copied by every sync so far.
    pub fn total_upload_bytes(&self) -> u64 {
        self.total_bytes
    }

    /// The host copy of what the GPU holds.
    pub fn mirror(&self) -> &OverlayMirror {
        &self.mirror
    }

    /// Levels of the octree this overlay edits.
    pub fn depth(&self) -> u32 {
        self.depth
    }

    fn push(&self, scene: &GpuScene, ray_count: u32, frame_mode: u32) -> OverlayTracePush {
        let uvec4 = |b: Option<([u32; 3], [u32; 3])>| match b {
            Some((lo, hi)) => ([lo[0], lo[1], lo[2], 0], [hi[0], hi[1], hi[2], 0]),
            None => ([0; 4], [0; 4]),
        };
        let (box_min, box_max) = uvec4(self.mirror.voxel_box());
        // Without skipping: no grid, and the brick DDA over the box of all bricks.
        let (added_min, added_max, grid) = if self.skipping {
            let (lo, hi) = uvec4(self.mirror.added_box());
            (lo, hi, self.mirror.grid_dims())
        } else {
            (box_min, box_max, [0; 4])
        };
        OverlayTracePush {
            words_addr: address_words(scene.words_address()),
            root: scene.root(),
            ray_count,
            word_count: scene.bounds()[0],
            depth: self.depth,
            table_mask: self.mirror.table().len() as u32 - 1,
            frame_mode,
            box_min,
            box_max,
            added_min,
            added_max,
            grid,
        }
    }
}

/// One ray of [`OverlayTracer::trace`]: the G-buffer record, the hit's full-depth voxel
/// and, when the overlay supplies its attributes, the attribute slot.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OverlayTraceHit {
    /// The G-buffer record (scale [`GBUF_SCALE_OVERLAY`] for voxels the overlay added).
    pub hit: TraceHit,
    /// The full-depth voxel hit (`None` on a miss).
    pub voxel: Option<[u32; 3]>,
    /// The overlay attribute slot (`brick slot · 512 + Morton index`): added or painted.
    pub slot: Option<u32>,
}

impl OverlayTraceHit {
    /// Whether the overlay added the voxel hit (its attributes are all the overlay's).
    pub fn added(&self) -> bool {
        self.hit.hit() && self.hit.scale == GBUF_SCALE_OVERLAY
    }
}

/// The overlay trace kernels for one scene flavour (with or without contours): the cast
/// of every ray, and the resume pass over the rays it parked past removed voxels.
pub struct OverlayTracer {
    kernel: ComputeKernel,
    resume: ComputeKernel,
    contours: bool,
}

/// The resume list of an overlay trace (`glsl/overlay_trace.comp`): a 16-byte header (the
/// resume pass's indirect dispatch and the count of parked rays) and one 8-byte entry a
/// ray, for up to `capacity` rays a dispatch.
pub struct ResumeList {
    header: Buffer,
    list: Buffer,
}

impl ResumeList {
    /// A list for dispatches of up to `capacity` rays.
    pub fn new(ctx: &GpuContext, capacity: u32) -> RenderResult<Self> {
        let header = ctx.create_buffer(
            "esvo overlay resume header",
            16,
            STORAGE | vk::BufferUsageFlags::INDIRECT_BUFFER | vk::BufferUsageFlags::TRANSFER_DST,
            MemoryKind::DeviceLocal,
        )?;
        let list = ctx.create_buffer(
            "esvo overlay resume list",
            capacity.max(1) as u64 * 8,
            STORAGE,
            MemoryKind::DeviceLocal,
        )?;
        Ok(Self { header, list })
    }

    /// The most rays a dispatch may trace with this list.
    pub fn capacity(&self) -> u64 {
        self.list.size() / 8
    }
}

/// The descriptor sets of one overlay trace ([`OverlayTracer::bind`]): the cast's and the
/// resume pass's, and which resume list they bind (a record must reset that one).
pub struct OverlaySets {
    cast: DescriptorSet,
    resume: DescriptorSet,
    header: vk::Buffer,
}

impl OverlayTracer {
    /// The kernel variant for `scene`.
    pub fn new(ctx: &GpuContext, scene: &GpuScene) -> RenderResult<Self> {
        let contours = scene.has_contours();
        let (cast, resume) = if contours {
            (Kernel::OverlayTraceContours, Kernel::OverlayTraceContoursResume)
        } else {
            (Kernel::OverlayTrace, Kernel::OverlayTraceResume)
        };
        Ok(Self { kernel: ctx.kernel(cast)?, resume: ctx.kernel(resume)?, contours })
    }

    /// The sets binding `rays`, `hits` (G-buffer records), `voxels` (16 bytes a ray), the
    /// overlay's buffers and the resume list.
    pub fn bind(
        &self,
        rays: &Buffer,
        hits: &Buffer,
        voxels: &Buffer,
        overlay: &GpuOverlay,
        resume: &ResumeList,
    ) -> RenderResult<OverlaySets> {
        let b = Resource::Buffer;
        let bindings = [
            ("Rays", b(rays)),
            ("Hits", b(hits)),
            ("Voxels", b(voxels)),
            ("OverlayTable", b(&overlay.table)),
            ("OverlayWords", b(&overlay.words)),
            ("OverlayGrid", b(&overlay.grid)),
            ("ResumeHeader", b(&resume.header)),
            ("ResumeList", b(&resume.list)),
        ];
        Ok(OverlaySets {
            cast: self.kernel.descriptor_set_named(&bindings)?,
            resume: self.resume.descriptor_set_named(&bindings)?,
            header: resume.header.raw(),
        })
    }

    /// Records the trace of `ray_count` rays through `sets` (made with `resume`): the
    /// cast, then the resume pass.
    #[allow(clippy::too_many_arguments)]
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        label: &str,
        scene: &GpuScene,
        overlay: &GpuOverlay,
        sets: &OverlaySets,
        resume: &ResumeList,
        ray_count: u32,
    ) -> RenderResult<()> {
        self.record_mode(rec, label, scene, overlay, sets, resume, ray_count, OVERLAY_FRAME_NONE)
    }

    /// [`OverlayTracer::record`] with the records for `frame_mode` (`OVERLAY_FRAME_*`).
    #[allow(clippy::too_many_arguments)]
    fn record_mode(
        &self,
        rec: &mut Recorder<'_>,
        label: &str,
        scene: &GpuScene,
        overlay: &GpuOverlay,
        sets: &OverlaySets,
        resume: &ResumeList,
        ray_count: u32,
        frame_mode: u32,
    ) -> RenderResult<()> {
        if scene.has_contours() != self.contours {
            return Err(RenderError::InvalidArgument(format!(
                "overlay trace kernel (contours {}) used on a scene with contours {}",
                self.contours,
                scene.has_contours()
            )));
        }
        if scene.depth() != overlay.depth {
            return Err(RenderError::InvalidArgument(format!(
                "overlay of depth {} on a scene of depth {}",
                overlay.depth,
                scene.depth()
            )));
        }
        if sets.header != resume.header.raw() {
            return Err(RenderError::InvalidArgument(
                "overlay trace sets recorded with a resume list they were not made with".into(),
            ));
        }
        if ray_count as u64 > resume.capacity() {
            return Err(RenderError::InvalidArgument(format!(
                "an overlay trace of {ray_count} rays with a resume list for {}",
                resume.capacity()
            )));
        }
        if ray_count == 0 {
            return Ok(());
        }
        let push = overlay.push(scene, ray_count, frame_mode);
        // The header is reset after the last resume pass that read it (as its dispatch
        // arguments and its count).
        rec.memory_barrier(
            vk::PipelineStageFlags::DRAW_INDIRECT | vk::PipelineStageFlags::COMPUTE_SHADER,
            vk::AccessFlags::empty(),
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::empty(),
        );
        rec.update_buffer(&resume.header, 0, bytemuck::bytes_of(&[0u32, 1, 1, 0]))?;
        rec.transfer_to_compute_barrier();
        rec.dispatch_pass(
            label,
            &self.kernel.pipeline,
            &[&sets.cast],
            bytemuck::bytes_of(&push),
            trace_groups(ray_count),
        )?;
        rec.compute_to_indirect_barrier();
        rec.dispatch_indirect_pass(
            &format!("{label}: resume"),
            &self.resume.pipeline,
            &[&sets.resume],
            bytemuck::bytes_of(&push),
            &resume.header,
            0,
        )?;
        Ok(())
    }

    /// Traces `rays` through octree ∘ overlay in one submission (tests, tools).
    pub fn trace(
        &self,
        ctx: &GpuContext,
        scene: &GpuScene,
        overlay: &GpuOverlay,
        rays: &[GpuRay],
    ) -> RenderResult<Vec<OverlayTraceHit>> {
        let Some(shot) = OneShotTrace::new(ctx, "overlay trace", rays, 2)? else {
            return Ok(Vec::new());
        };
        let resume = ResumeList::new(ctx, shot.count)?;
        let sets = self.bind(&shot.rays, &shot.outputs[0], &shot.outputs[1], overlay, &resume)?;
        let out = shot
            .run(ctx, |rec| self.record(rec, "overlay trace", scene, overlay, &sets, &resume, shot.count))?;
        let (hits, voxels) = (&out[0], &out[1]);
        Ok(hits
            .chunks_exact(4)
            .zip(voxels.chunks_exact(4))
            .map(|(h, v)| {
                let hit = TraceHit::unpack([h[0], h[1], h[2], h[3]]);
                let voxel = (hit.hit() && v[0] != OVERLAY_NONE).then_some([v[0], v[1], v[2]]);
                let slot = (hit.hit() && v[3] != OVERLAY_NONE).then_some(v[3]);
                OverlayTraceHit { hit, voxel, slot }
            })
            .collect())
    }
}

/// Whole frames of octree ∘ overlay through a [`Renderer`] (docs/EDITING.md): the overlay
/// trace serves the primary, shadow and AO rays, and shading reads the attributes of the
/// voxels the overlay added or painted. Every shading mode and AOV works; the beam
/// pre-pass, ray binning and cones read the octree alone and are refused.
pub struct OverlayFrame {
    ctx: GpuContext,
    tracer: OverlayTracer,
    /// The primary rays' voxel records (the slot shading reads), 16 bytes a ray.
    voxels: Buffer,
    /// The primary, shadow and AO trace sets and their resume list, for the buffers named
    /// by the key.
    sets: Option<([vk::Buffer; 4], [OverlaySets; 3], ResumeList)>,
    plain_when_empty: bool,
}

/// The overlay trace as the renderer's [`TraceHook`].
struct OverlayHook<'a> {
    tracer: &'a OverlayTracer,
    scene: &'a GpuScene,
    overlay: &'a GpuOverlay,
    sets: &'a [OverlaySets; 3],
    resume: &'a ResumeList,
    voxels: &'a Buffer,
}

impl TraceHook for OverlayHook<'_> {
    fn record_trace(
        &self,
        rec: &mut Recorder<'_>,
        label: &str,
        batch: RayBatch,
        count: u32,
    ) -> RenderResult<()> {
        let (set, mode) = match batch {
            RayBatch::Primary => (&self.sets[0], OVERLAY_FRAME_PRIMARY),
            RayBatch::Shadow => (&self.sets[1], OVERLAY_FRAME_SECONDARY),
            RayBatch::Ao => (&self.sets[2], OVERLAY_FRAME_SECONDARY),
        };
        self.tracer.record_mode(rec, label, self.scene, self.overlay, set, self.resume, count, mode)
    }

    fn overlay(&self) -> Option<OverlayShading<'_>> {
        Some(OverlayShading { words: &self.overlay.words, voxels: self.voxels })
    }
}

impl OverlayFrame {
    /// The trace kernel for `scene` and the voxel records of `renderer`'s primary rays.
    pub fn new(ctx: &GpuContext, scene: &GpuScene, renderer: &Renderer) -> RenderResult<Self> {
        let tracer = OverlayTracer::new(ctx, scene)?;
        let voxels = ctx.create_buffer(
            "esvo overlay voxel records",
            renderer.ray_count() as u64 * HIT_BYTES,
            STORAGE,
            MemoryKind::DeviceLocal,
        )?;
        Ok(Self { ctx: ctx.clone(), tracer, voxels, sets: None, plain_when_empty: true })
    }

    /// Renders the plain frame (the renderer's own kernels) when the overlay holds no brick
    /// (`true`, the default), or the overlay frame even then (`false`: benchmarks, tests).
    pub fn set_plain_when_empty(&mut self, on: bool) {
        self.plain_when_empty = on;
    }

    /// Checks `settings` for an overlay frame: one line naming what it cannot honour.
    pub fn check_settings(settings: &FrameSettings) -> RenderResult<()> {
        let binned = settings.binning.is_some_and(|b| b.mode != BinningMode::None);
        let cones = settings.shading == ShadingMode::Full && cone_flags(settings.ao, settings.shadows) != 0;
        let what = if settings.beam {
            "the beam pre-pass"
        } else if binned {
            "ray binning"
        } else if cones {
            "cone tracing"
        } else {
            return Ok(());
        };
        Err(RenderError::InvalidArgument(format!(
            "{what} reads the octree alone and cannot show the edit overlay: turn it off for an overlay frame"
        )))
    }

    /// Records one frame of `scene` ∘ `overlay` into `rec` as `request` describes
    /// ([`Renderer::record_frame`]). `renderer` must be the one this frame was made for.
    pub fn record_frame(
        &mut self,
        rec: &mut Recorder<'_>,
        renderer: &mut Renderer,
        scene: &GpuScene,
        overlay: &GpuOverlay,
        settings: &FrameSettings,
        request: &FrameRequest<'_>,
    ) -> RenderResult<()> {
        Self::check_settings(settings)?;
        if self.plain_when_empty && overlay.mirror().is_empty() {
            if scene.depth() != overlay.depth {
                return Err(RenderError::InvalidArgument(format!(
                    "overlay of depth {} on a scene of depth {}",
                    overlay.depth,
                    scene.depth()
                )));
            }
            return renderer.record_frame(rec, scene, settings, request);
        }
        if renderer.ray_count() as u64 * HIT_BYTES != self.voxels.size() {
            return Err(RenderError::InvalidArgument(format!(
                "an overlay frame for {} rays used with a renderer of {} rays",
                self.voxels.size() / HIT_BYTES,
                renderer.ray_count()
            )));
        }
        let key = [
            overlay.table.raw(),
            overlay.words.raw(),
            overlay.grid.raw(),
            renderer.primary_hits_buffer().raw(),
        ];
        if self.sets.as_ref().map(|s| s.0) != Some(key) {
            // New overlay buffers (a sync grew them): bind them again. One resume list
            // serves the three batches, which run one after another.
            let batches = [RayBatch::Primary, RayBatch::Shadow, RayBatch::Ao];
            let capacity = batches.iter().map(|&b| renderer.batch_buffers(b).1.size() / HIT_BYTES).max();
            let capacity = u32::try_from(capacity.unwrap_or(0)).map_err(|_| {
                RenderError::InvalidArgument("an overlay frame of more than 2^32 rays a batch".into())
            })?;
            let resume = ResumeList::new(&self.ctx, capacity)?;
            let bind = |batch| {
                let (rays, hits) = renderer.batch_buffers(batch);
                self.tracer.bind(rays, hits, &self.voxels, overlay, &resume)
            };
            let sets = [bind(RayBatch::Primary)?, bind(RayBatch::Shadow)?, bind(RayBatch::Ao)?];
            self.sets = Some((key, sets, resume));
        }
        let Some((_, sets, resume)) = &self.sets else {
            return Err(RenderError::InvalidArgument("overlay trace sets missing".into()));
        };
        let hook = OverlayHook { tracer: &self.tracer, scene, overlay, sets, resume, voxels: &self.voxels };
        renderer.record_frame_hooked(rec, scene, settings, request, &hook)
    }

    /// One standalone frame in its own submission, read back as [`Renderer::render`] does.
    pub fn render(
        &mut self,
        renderer: &mut Renderer,
        scene: &GpuScene,
        overlay: &GpuOverlay,
        settings: &FrameSettings,
    ) -> RenderResult<RenderOutput> {
        let ctx = self.ctx.clone();
        let (w, h) = (renderer.width(), renderer.height());
        let image = ctx.create_storage_image("esvo overlay output", w, h, ImageFormat::Rgba8)?;
        let mut failed = None;
        ctx.one_shot("esvo overlay frame", |rec| {
            rec.image_to_general(&image)?;
            let request = FrameRequest::new(RenderTarget::Image(&image));
            if let Err(e) = self.record_frame(rec, renderer, scene, overlay, settings, &request) {
                failed = Some(e);
                return Err(crate::gpu::GpuError::InvalidArgument("overlay frame not recorded".into()));
            }
            rec.compute_to_compute_barrier();
            Ok(())
        })
        .map_err(|e| failed.take().unwrap_or(RenderError::Gpu(e)))?;
        let rgba = ctx.read_image(&image)?;
        renderer.forget_target(image.view());
        renderer.read_frame_output(rgba)
    }
}
