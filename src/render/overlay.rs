//! Rendering while editing: the edit overlay on the GPU ([`GpuOverlay`], updated brick by
//! brick) and the trace of octree ∘ overlay (`glsl/overlay_trace.comp`, [`OverlayTracer`]).
//!
//! [`GpuOverlay::sync`] copies only what changed since the last sync (the dirty bricks
//! and table slots of [`OverlayMirror::sync`]) and says how many bytes it copied. The CPU
//! twin of the trace is `EditedOctree::cast_world` (docs/EDITING.md).

use super::error::{RenderError, RenderResult};
use super::gpu_scene::GpuScene;
use super::trace::{trace_groups, GpuRay, TraceHit, HIT_BYTES};
use crate::abi::push::OverlayTracePush;
use crate::abi::{address_words, Kernel};
use crate::constants::{GBUF_SCALE_OVERLAY, OVERLAY_BRICK_WORDS, OVERLAY_NONE};
use crate::edit::gpu::{OverlayChanges, OverlayMirror};
use crate::edit::Overlay;
use crate::gpu::ash::vk;
use crate::gpu::{Buffer, ComputeKernel, DescriptorSet, GpuContext, MemoryKind, Recorder, Resource};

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
    last_bytes: u64,
    total_bytes: u64,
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
        Ok(Self { ctx: ctx.clone(), depth, mirror, table, words, last_bytes: 0, total_bytes: 0 })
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
        // Byte ranges still to copy: (into the table?, offset, length).
        let mut ranges: Vec<(bool, usize, usize)> = Vec::new();
        let table_fresh = self.table.size() != table_bytes;
        let words_fresh = self.words.size() != words_bytes;
        if table_fresh {
            self.table = self.ctx.upload_buffer("esvo overlay table", self.mirror.table(), STORAGE)?;
            bytes += table_bytes;
        } else if ch.table_rebuilt {
            ranges.push((true, 0, table_bytes as usize));
        } else {
            ranges.extend(ch.table_slots.iter().map(|&s| (true, s as usize * 16, 16)));
        }
        if words_fresh {
            self.words = self.ctx.upload_buffer("esvo overlay bricks", self.mirror.words(), STORAGE)?;
            bytes += words_bytes;
        } else {
            let brick = OVERLAY_BRICK_WORDS as usize * 4;
            ranges.extend(ch.bricks.iter().map(|&s| (false, s as usize * brick, brick)));
        }
        // New buffers: descriptor sets bound to the old ones must be made again.
        ch.resized = table_fresh || words_fresh;
        if !ranges.is_empty() {
            let table: &[u8] = bytemuck::cast_slice(self.mirror.table());
            let words: &[u8] = bytemuck::cast_slice(self.mirror.words());
            let (tb, wb) = (&self.table, &self.words);
            self.ctx.one_shot("esvo overlay sync", |rec| {
                for &(is_table, at, len) in &ranges {
                    let (src, dst) = if is_table { (table, tb) } else { (words, wb) };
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

    fn push(&self, scene: &GpuScene, ray_count: u32) -> OverlayTracePush {
        let (box_min, box_max) = match self.mirror.voxel_box() {
            Some((lo, hi)) => ([lo[0], lo[1], lo[2], 0], [hi[0], hi[1], hi[2], 0]),
            None => ([0; 4], [0; 4]),
        };
        OverlayTracePush {
            words_addr: address_words(scene.words_address()),
            root: scene.root(),
            ray_count,
            word_count: scene.bounds()[0],
            depth: self.depth,
            table_mask: self.mirror.table().len() as u32 - 1,
            pad0: 0,
            box_min,
            box_max,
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

/// The overlay trace kernel for one scene flavour (with or without contours).
pub struct OverlayTracer {
    kernel: ComputeKernel,
    contours: bool,
}

impl OverlayTracer {
    /// The kernel variant for `scene`.
    pub fn new(ctx: &GpuContext, scene: &GpuScene) -> RenderResult<Self> {
        let contours = scene.has_contours();
        let kernel =
            ctx.kernel(if contours { Kernel::OverlayTraceContours } else { Kernel::OverlayTrace })?;
        Ok(Self { kernel, contours })
    }

    /// The set binding `rays`, `hits` (G-buffer records), `voxels` (16 bytes a ray) and
    /// the overlay's buffers.
    pub fn bind(
        &self,
        rays: &Buffer,
        hits: &Buffer,
        voxels: &Buffer,
        overlay: &GpuOverlay,
    ) -> RenderResult<DescriptorSet> {
        let b = Resource::Buffer;
        Ok(self.kernel.descriptor_set_named(&[
            ("Rays", b(rays)),
            ("Hits", b(hits)),
            ("Voxels", b(voxels)),
            ("OverlayTable", b(&overlay.table)),
            ("OverlayWords", b(&overlay.words)),
        ])?)
    }

    /// Records one trace dispatch of `ray_count` rays through `set`.
    pub fn record(
        &self,
        rec: &mut Recorder<'_>,
        label: &str,
        scene: &GpuScene,
        overlay: &GpuOverlay,
        set: &DescriptorSet,
        ray_count: u32,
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
        if ray_count == 0 {
            return Ok(());
        }
        let push = overlay.push(scene, ray_count);
        rec.dispatch_pass(
            label,
            &self.kernel.pipeline,
            &[set],
            bytemuck::bytes_of(&push),
            trace_groups(ray_count),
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
        if rays.is_empty() {
            return Ok(Vec::new());
        }
        let count = u32::try_from(rays.len())
            .map_err(|_| RenderError::InvalidArgument(format!("{} rays in one trace", rays.len())))?;
        let ray_buf = ctx.upload_buffer("overlay trace rays", rays, STORAGE)?;
        let readback =
            |name: &str| ctx.create_buffer(name, count as u64 * HIT_BYTES, STORAGE, MemoryKind::Readback);
        let hit_buf = readback("overlay trace hits")?;
        let voxel_buf = readback("overlay trace voxels")?;
        let set = self.bind(&ray_buf, &hit_buf, &voxel_buf, overlay)?;
        ctx.one_shot("overlay trace", |rec| {
            self.record(rec, "overlay trace", scene, overlay, &set, count).map_err(|e| match e {
                RenderError::Gpu(g) => g,
                other => crate::gpu::GpuError::InvalidArgument(other.to_string()),
            })?;
            rec.to_host_barrier();
            Ok(())
        })?;
        let hits: Vec<u32> = hit_buf.read()?;
        let voxels: Vec<u32> = voxel_buf.read()?;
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
