//! The paged frame on the GPU: a pool of resident blocks, its page table, the feedback
//! buffer and `glsl/paged_trace.comp`, fed by the loader thread. Every upload of a frame
//! (the blocks that arrived, the page table) is copied from the staging buffer by commands
//! recorded in the frame's own command buffer, in front of the trace: no submission per
//! block, and no frame ever waits for the file.

use super::index::base_slots;
use super::loader::Loader;
use super::residency::Residency;
use super::{BlockFile, BlockUnit, StreamError, StreamInfo};
use crate::abi::push::PagedTracePush;
use crate::abi::{address_words, Kernel, Ray as GpuRay, HIT_BYTES};
use crate::constants::{FEEDBACK_HEADER_WORDS, PAGE_BYTES, PAGE_DWORDS};
use crate::gpu::ash::vk;
use crate::gpu::{
    Buffer, ComputeKernel, DescriptorSet, GpuContext, ImageFormat, MemoryKind, Recorder, Resource,
};
use crate::render::renderer::{RayBatch, TraceHook};
use crate::render::trace::trace_groups;
use crate::render::{
    FrameRequest, FrameSettings, GpuScene, RenderError, RenderOutput, RenderResult, RenderTarget, Renderer,
};
use serde::Serialize;
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Instant;

/// Usage of the pool: storage, reached by address.
const ADDRESSED: vk::BufferUsageFlags = vk::BufferUsageFlags::from_raw(
    vk::BufferUsageFlags::STORAGE_BUFFER.as_raw() | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS.as_raw(),
);

/// How a [`Streamer`] runs.
#[derive(Clone, Copy, Debug)]
pub struct StreamSettings {
    /// Bytes of the GPU pool of resident blocks (the budget).
    pub budget_bytes: u64,
    /// Block ids one frame's feedback list holds; further requests are counted.
    pub feedback_capacity: u32,
    /// Most bytes of blocks uploaded per frame (the staging buffer's size); blocks read
    /// ahead of their upload are bounded by twice this.
    pub upload_bytes_per_frame: u64,
    /// Keep a host copy of the pool (what the CPU twin reads); off, host memory holds no
    /// copy of the budget.
    pub host_copy: bool,
}

impl StreamSettings {
    /// A budget in bytes with the default feedback capacity (4096), upload size (a
    /// quarter of the budget, between 4 and 32 MiB: host memory for blocks on their way
    /// stays bounded whatever the budget) and a host copy of the pool.
    pub fn with_budget(budget_bytes: u64) -> Self {
        StreamSettings {
            budget_bytes,
            feedback_capacity: 4096,
            upload_bytes_per_frame: (budget_bytes / 4).clamp(4 << 20, 32 << 20),
            host_copy: true,
        }
    }
}

/// What one frame did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FrameStats {
    /// Frame number, from 0.
    pub frame: u64,
    /// Blocks resident while the frame was traced.
    pub resident_blocks: usize,
    /// Bytes of the pool they take.
    pub resident_bytes: u64,
    /// Distinct absent blocks the frame's rays asked for.
    pub requests: u32,
    /// Rays that stopped at an absent block (shaded with a coarser voxel).
    pub misses: u64,
    /// Requests the feedback list had no room for (counted, not listed).
    pub overflow: u32,
    /// Blocks uploaded in front of this frame.
    pub blocks_uploaded: u32,
    /// Their bytes (the page table's not included).
    pub bytes_uploaded: u64,
    /// Blocks evicted to make room.
    pub evicted: u32,
    /// Blocks read from the file that found no room in the pool this frame (the blocks
    /// the previous frame used fill it): a view that keeps blocks waiting needs more than
    /// the budget and does not converge.
    pub waiting: u32,
    /// Wall time of the frame: recording, submission, trace and readback, milliseconds.
    pub frame_ms: f64,
    /// Nothing was missing: no ray stopped at an absent block that could still be loaded.
    pub converged: bool,
}

/// Where the parts of the feedback buffer start, in words.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FeedbackLayout {
    /// First block id.
    pub ids: usize,
    /// Request bitset.
    pub bits: usize,
    /// Request counts.
    pub counts: usize,
    /// Used-page bitset.
    pub used: usize,
    /// Words in all.
    pub total: usize,
}

impl FeedbackLayout {
    /// The layout `glsl/paged_trace.comp` writes.
    pub fn new(capacity: u32, blocks: u32, pool_pages: u32) -> Self {
        let ids = FEEDBACK_HEADER_WORDS as usize;
        let bits = ids + capacity as usize;
        let counts = bits + (blocks as usize).div_ceil(32);
        let used = counts + blocks as usize;
        FeedbackLayout { ids, bits, counts, used, total: used + (pool_pages as usize).div_ceil(32) }
    }
}

/// The feedback of one frame, decoded.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Feedback {
    /// Distinct blocks requested (listed or not).
    pub count: u32,
    /// Requests past the list's capacity.
    pub overflow: u32,
    /// The listed blocks with the rays that asked for each.
    pub requests: Vec<(u32, u32)>,
    /// Physical pages reached.
    pub used_pages: Vec<u32>,
}

impl Feedback {
    /// Decode `words` (laid out as `layout`), bounding every index.
    pub fn decode(words: &[u32], layout: &FeedbackLayout, capacity: u32, blocks: u32) -> Self {
        let get = |i: usize| words.get(i).copied().unwrap_or(0);
        let count = get(0);
        let listed = count.min(capacity) as usize;
        let requests = (0..listed)
            .map(|k| get(layout.ids + k))
            .filter(|&b| b < blocks)
            .map(|b| (b, get(layout.counts + b as usize)))
            .collect();
        let mut used_pages = Vec::new();
        for (w, &bits) in words.get(layout.used..layout.total).unwrap_or(&[]).iter().enumerate() {
            for b in 0..32 {
                if bits >> b & 1 != 0 {
                    used_pages.push(w as u32 * 32 + b);
                }
            }
        }
        Feedback { count, overflow: get(1), requests, used_pages }
    }
}

/// A file streamed into a GPU pool, frame by frame.
///
/// A frame is three steps: [`Streamer::begin_frame`] (take the loaded blocks, place them,
/// fill the staging buffer), recording (the uploads by [`Streamer::record_uploads`], then
/// the traces, by [`Streamer::record_frame`] with a [`Renderer`] or by the plain
/// [`Streamer::frame`]), and, once the submission completed, [`Streamer::end_frame`] (read
/// the feedback, request the missing blocks). One frame at a time: the staging buffer and
/// the feedback buffer are the streamer's own, reused each frame.
pub struct Streamer {
    ctx: GpuContext,
    file: Arc<BlockFile>,
    info: StreamInfo,
    settings: StreamSettings,
    residency: Residency,
    loader: Loader,
    kernel: ComputeKernel,
    /// The pool as a scene: the renderer's raygen, secondary and shade kernels read it.
    scene: GpuScene,
    pool_offset: u64,
    /// Byte offset of qword slot 0 in the compact base buffer (compact modes).
    base_offset: u64,
    pool_addr: u64,
    table: Buffer,
    reverse: Buffer,
    feedback: Buffer,
    staging: Buffer,
    layout: FeedbackLayout,
    /// The pool as the GPU holds it (the CPU twin reads it), when `host_copy` is on.
    host_pool: Vec<u32>,
    /// Loaded blocks not yet uploaded (the staging buffer was full, or no room yet).
    pending: VecDeque<(u32, BlockUnit)>,
    /// Bytes of the blocks asked of the loader and not delivered yet.
    requested_bytes: u64,
    /// Load failures not yet reported.
    faults: Vec<String>,
    /// The frame between `begin_frame` and `end_frame`.
    open: Option<OpenFrame>,
    /// Trace sets over the batches of the renderer last used (keyed by its buffers).
    bound: Option<([vk::Buffer; 6], [DescriptorSet; 3])>,
    frame: u64,
}

/// What `begin_frame` staged for the frame's recording.
struct OpenFrame {
    start: Instant,
    regions: Vec<(u64, u64, u64)>,
    /// Copies into the compact base buffer (compact modes).
    base_regions: Vec<(u64, u64, u64)>,
    placed: u32,
    staged: u64,
    evicted: u32,
    waiting: u32,
    recorded: bool,
}

/// The paged trace as the renderer's [`TraceHook`]: the pool, the page tables and the
/// feedback of a [`Streamer`], over the batches of one [`Renderer`].
pub struct PagedTrace<'a> {
    streamer: &'a Streamer,
    sets: &'a [DescriptorSet; 3],
}

impl TraceHook for PagedTrace<'_> {
    fn record_trace(
        &self,
        rec: &mut Recorder<'_>,
        label: &str,
        batch: RayBatch,
        count: u32,
    ) -> RenderResult<()> {
        if count == 0 {
            return Ok(());
        }
        let set = match batch {
            RayBatch::Primary => &self.sets[0],
            RayBatch::Shadow => &self.sets[1],
            RayBatch::Ao => &self.sets[2],
        };
        let push = self.streamer.push(count);
        rec.dispatch_pass(
            label,
            &self.streamer.kernel.pipeline,
            &[set],
            bytemuck::bytes_of(&push),
            trace_groups(count),
        )?;
        Ok(())
    }
}

fn gpu(e: crate::gpu::GpuError) -> StreamError {
    StreamError::Unsupported(format!("GPU: {e}"))
}

fn render_err(e: RenderError) -> StreamError {
    StreamError::Unsupported(format!("render: {e}"))
}

impl Streamer {
    /// Open the streaming state of `file` on `ctx` under `settings`. A budget below the
    /// root block is [`StreamError::Budget`].
    pub fn new(ctx: &GpuContext, file: BlockFile, settings: StreamSettings) -> Result<Self, StreamError> {
        let info = file.info().clone();
        let residency = Residency::new(&info, settings.budget_bytes)?;
        let pool_pages = residency.pool_pages();
        let blocks = info.blocks.len() as u32;
        let kernel = ctx
            .kernel(if info.has_contours { Kernel::PagedTraceContours } else { Kernel::PagedTrace })
            .map_err(gpu)?;
        let pool_bytes = pool_pages as u64 * PAGE_BYTES as u64;
        let pool = ctx
            .create_buffer(
                "esvo stream pool",
                pool_bytes + PAGE_BYTES as u64,
                ADDRESSED,
                MemoryKind::DeviceLocal,
            )
            .map_err(gpu)?;
        let addr = pool
            .device_address()
            .ok_or_else(|| StreamError::Unsupported("the pool has no device address".into()))?;
        let pool_addr = addr.next_multiple_of(PAGE_BYTES as u64);
        let pool_offset = pool_addr - addr;
        let pool_words = (pool_pages * PAGE_DWORDS) as usize;
        let (scene, base_offset) = if info.records.is_some() {
            // The compact base over the pool: one entry per qword slot of the pool, written
            // with each block; its records follow the block in the pool.
            let base_bytes = 4 * (pool_words / 2) as u64;
            let base = ctx
                .create_buffer(
                    "esvo stream compact base",
                    base_bytes + 16,
                    ADDRESSED,
                    MemoryKind::DeviceLocal,
                )
                .map_err(gpu)?;
            let at = base
                .device_address()
                .ok_or_else(|| StreamError::Unsupported("the compact base has no device address".into()))?;
            let base_addr = at.next_multiple_of(16);
            let rb = info.record_bytes().max(1) as u64;
            let scene = GpuScene::from_pool_compact(
                (pool, pool_addr),
                pool_words,
                (base, base_addr),
                pool_words / 2,
                (pool_bytes.saturating_sub(8) / rb) as usize,
                info.attributes,
                info.root,
                info.depth,
                info.cube,
                info.has_contours,
            );
            (scene, base_addr - at)
        } else {
            let scene = GpuScene::from_pool(
                pool,
                pool_addr,
                pool_words,
                info.root,
                info.depth,
                info.cube,
                info.has_contours,
            );
            (scene, 0)
        };
        let storage = vk::BufferUsageFlags::STORAGE_BUFFER;
        let table_bytes = 4 * residency.map.table.len().max(1) as u64;
        let table = ctx
            .create_buffer("esvo page table", table_bytes, storage, MemoryKind::DeviceLocal)
            .map_err(gpu)?;
        let reverse_bytes = 4 * pool_pages as u64;
        let reverse = ctx
            .create_buffer("esvo reverse page table", reverse_bytes, storage, MemoryKind::DeviceLocal)
            .map_err(gpu)?;
        let layout = FeedbackLayout::new(settings.feedback_capacity, blocks, pool_pages);
        let feedback = ctx
            .create_buffer("esvo feedback", 4 * layout.total as u64, storage, MemoryKind::Readback)
            .map_err(gpu)?;
        // Room for the largest block that fits the pool, whatever the upload size.
        let largest = (0..blocks)
            .filter(|&id| info.unit_pages(id) <= pool_pages)
            .map(|id| stage_bound(&info, id))
            .max()
            .unwrap_or(0);
        let upload = settings.upload_bytes_per_frame.min(pool_bytes).max(largest);
        let staging = ctx
            .create_buffer(
                "esvo stream staging",
                upload + table_bytes + reverse_bytes,
                vk::BufferUsageFlags::empty(),
                MemoryKind::Upload,
            )
            .map_err(gpu)?;
        let file = Arc::new(file);
        let loader = Loader::start(file.clone())?;
        let host_words = if settings.host_copy { (pool_pages * PAGE_DWORDS) as usize } else { 0 };
        let mut s = Streamer {
            ctx: ctx.clone(),
            file,
            info,
            settings: StreamSettings { upload_bytes_per_frame: upload, ..settings },
            residency,
            loader,
            kernel,
            scene,
            pool_offset,
            base_offset,
            pool_addr,
            table,
            reverse,
            feedback,
            staging,
            layout,
            host_pool: vec![0; host_words],
            pending: VecDeque::new(),
            requested_bytes: 0,
            faults: Vec::new(),
            open: None,
            bound: None,
            frame: 0,
        };
        // The root block is read before the first frame: without it no ray can start.
        let root = s.file.read_unit(0)?;
        s.pending.push_back((0, root));
        Ok(s)
    }

    /// What the file holds.
    pub fn info(&self) -> &StreamInfo {
        &self.info
    }

    /// The residency bookkeeping (page table, resident blocks).
    pub fn residency(&self) -> &Residency {
        &self.residency
    }

    /// The pool's words as the GPU holds them (empty unless `host_copy` is on).
    pub fn host_pool(&self) -> &[u32] {
        &self.host_pool
    }

    /// The pool as a scene, for [`Renderer::new`] and the frames recorded with
    /// [`Streamer::record_frame`]: node words = the pool (in the compact modes also its
    /// records, with a compact base over the pool).
    pub fn scene(&self) -> &GpuScene {
        &self.scene
    }

    /// Load failures since the last call, one line each (each block reported once).
    pub fn take_faults(&mut self) -> Vec<String> {
        std::mem::take(&mut self.faults)
    }

    /// Wait up to `timeout` for the loader to deliver at least one block (what a host
    /// with nothing else to do between frames may call).
    pub fn wait_for_loads(&mut self, timeout: std::time::Duration) {
        if self.requested_bytes == 0 {
            return;
        }
        if let Some(l) = self.loader.wait_next(timeout) {
            self.accept(l);
        }
    }

    fn accept(&mut self, (id, result): super::loader::Loaded) {
        let bytes = self.info.unit_bytes(id);
        self.requested_bytes = self.requested_bytes.saturating_sub(bytes);
        match result {
            Ok(unit) => self.pending.push_back((id, unit)),
            Err(e) => {
                self.residency.fail(id);
                self.faults.push(format!("{}: {e} (treated as absent)", self.file.path().display()));
            }
        }
    }

    /// Start a frame on the host: take what the loader delivered, place it in the pool
    /// (evicting least recently used blocks) and write it, with the page tables, into
    /// the staging buffer. Never waits for the file. The previous frame must have ended.
    pub fn begin_frame(&mut self) -> Result<(), StreamError> {
        match &self.open {
            // A frame whose recording failed is begun again with what it staged.
            Some(open) if !open.recorded => return Ok(()),
            Some(_) => {
                return Err(StreamError::Unsupported("begin_frame before the previous frame ended".into()))
            }
            None => {}
        }
        let start = Instant::now();
        let frame = self.frame;
        while let Some(l) = self.loader.try_next() {
            self.accept(l);
        }
        // Place what fits this frame's staging buffer.
        let mut regions = Vec::new();
        let mut staged = 0u64;
        let mut placed = Vec::new();
        let mut evicted = 0u32;
        let mut waiting = VecDeque::new();
        let mut no_room = 0u32;
        let mut base_regions = Vec::new();
        while let Some((id, unit)) = self.pending.pop_front() {
            let bytes = unit.bytes();
            if staged + stage_bound(&self.info, id) > self.settings.upload_bytes_per_frame {
                waiting.push_back((id, unit));
                continue;
            }
            match self.residency.place(id, frame) {
                Some((page, gone)) => {
                    evicted += gone.len() as u32;
                    let dst = page as usize * PAGE_DWORDS as usize;
                    let (words, base) = pool_image(&self.info, id, page, unit);
                    self.staging.write(staged, &words).map_err(gpu)?;
                    if let Some(host) = self.host_pool.get_mut(dst..dst + words.len()) {
                        host.copy_from_slice(&words);
                    }
                    regions.push((staged, self.pool_offset + dst as u64 * 4, 4 * words.len() as u64));
                    staged += 4 * words.len() as u64;
                    if !base.is_empty() {
                        self.staging.write(staged, &base).map_err(gpu)?;
                        base_regions.push((staged, self.base_offset + dst as u64 * 2, 4 * base.len() as u64));
                        staged += 4 * base.len() as u64;
                    }
                    placed.push(id);
                }
                None if self.residency.is_bad(id) => {
                    self.faults.push(format!(
                        "{}: block {id} ({bytes} bytes) does not fit the GPU budget (treated as absent)",
                        self.file.path().display()
                    ));
                }
                None => {
                    no_room += 1;
                    waiting.push_back((id, unit));
                }
            }
        }
        self.pending = waiting;
        self.residency.sync_table(&self.info);
        for &id in &placed {
            self.residency.map(id, &self.info);
        }
        let upload = self.settings.upload_bytes_per_frame;
        self.staging.write(upload, &self.residency.map.table).map_err(gpu)?;
        let table_bytes = 4 * self.residency.map.table.len() as u64;
        self.staging.write(upload + table_bytes, &self.residency.map.reverse).map_err(gpu)?;
        self.open = Some(OpenFrame {
            start,
            regions,
            base_regions,
            placed: placed.len() as u32,
            staged,
            evicted,
            waiting: no_room,
            recorded: false,
        });
        Ok(())
    }

    /// Record the frame's uploads into `rec` (the host's command buffer or esvo's): the
    /// blocks and page tables from the staging buffer, and the cleared feedback, ordered
    /// after earlier frames' traces and before later compute work. Once per frame, after
    /// [`Streamer::begin_frame`].
    pub fn record_uploads(&mut self, rec: &mut Recorder<'_>) -> Result<(), StreamError> {
        let open = self
            .open
            .as_mut()
            .ok_or_else(|| StreamError::Unsupported("record_uploads outside a frame".into()))?;
        if open.recorded {
            return Err(StreamError::Unsupported("the frame's uploads are recorded already".into()));
        }
        open.recorded = true;
        let upload = self.settings.upload_bytes_per_frame;
        let table_bytes = 4 * self.residency.map.table.len() as u64;
        let reverse_bytes = 4 * self.residency.map.reverse.len() as u64;
        // Earlier traces of the pool and tables are done before they are overwritten.
        rec.memory_barrier(
            vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::HOST,
            vk::AccessFlags::SHADER_READ | vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::HOST_WRITE,
            vk::PipelineStageFlags::TRANSFER,
            vk::AccessFlags::TRANSFER_READ | vk::AccessFlags::TRANSFER_WRITE,
        );
        rec.copy_buffer_regions(&self.staging, self.scene.words_buffer(), &open.regions).map_err(gpu)?;
        if let (Some(base), false) = (self.scene.compact_base_buffer(), open.base_regions.is_empty()) {
            rec.copy_buffer_regions(&self.staging, base, &open.base_regions).map_err(gpu)?;
        }
        rec.copy_buffer_regions(&self.staging, &self.table, &[(upload, 0, table_bytes)]).map_err(gpu)?;
        rec.copy_buffer_regions(&self.staging, &self.reverse, &[(upload + table_bytes, 0, reverse_bytes)])
            .map_err(gpu)?;
        rec.fill_buffer(&self.feedback, 0).map_err(gpu)?;
        rec.transfer_to_compute_barrier();
        Ok(())
    }

    fn push(&self, ray_count: u32) -> PagedTracePush {
        PagedTracePush {
            words_addr: address_words(self.pool_addr),
            root: self.info.root,
            ray_count,
            word_count: self.residency.pool_pages() * PAGE_DWORDS,
            page_count: self.residency.map.table.len() as u32,
            pool_pages: self.residency.pool_pages(),
            block_count: self.info.blocks.len() as u32,
            feedback_capacity: self.settings.feedback_capacity,
            pad0: 0,
        }
    }

    fn trace_set(&self, rays: &Buffer, hits: &Buffer) -> Result<DescriptorSet, StreamError> {
        self.kernel
            .descriptor_set(&[
                Resource::Buffer(rays),
                Resource::Buffer(hits),
                Resource::Buffer(&self.table),
                Resource::Buffer(&self.reverse),
                Resource::Buffer(&self.feedback),
            ])
            .map_err(gpu)
    }

    /// The paged trace over `renderer`'s ray batches, to pass to
    /// [`Renderer::record_frame_hooked`] (its descriptor sets are made on first use).
    pub fn trace_hook(&mut self, renderer: &Renderer) -> Result<PagedTrace<'_>, StreamError> {
        let batches = [RayBatch::Primary, RayBatch::Shadow, RayBatch::Ao].map(|b| renderer.batch_buffers(b));
        let key = [
            batches[0].0.raw(),
            batches[0].1.raw(),
            batches[1].0.raw(),
            batches[1].1.raw(),
            batches[2].0.raw(),
            batches[2].1.raw(),
        ];
        if self.bound.as_ref().is_none_or(|(k, _)| *k != key) {
            let sets = [
                self.trace_set(batches[0].0, batches[0].1)?,
                self.trace_set(batches[1].0, batches[1].1)?,
                self.trace_set(batches[2].0, batches[2].1)?,
            ];
            self.bound = Some((key, sets));
        }
        let sets = match &self.bound {
            Some((_, sets)) => sets,
            None => return Err(StreamError::Unsupported("no trace sets".into())),
        };
        Ok(PagedTrace { streamer: self, sets })
    }

    /// Record a whole shaded frame into `rec`: this frame's uploads, then `renderer`'s
    /// frame (raygen, the paged primary, shadow and AO traces, shade: every shading mode
    /// and AOV) as `request` describes, then a barrier that makes the feedback readable
    /// by the host. Between [`Streamer::begin_frame`] and [`Streamer::end_frame`]; the
    /// renderer must have been made for [`Streamer::scene`]. The beam pre-pass and
    /// binning read the words as one octree, so they are turned off; cones are refused.
    pub fn record_frame(
        &mut self,
        rec: &mut Recorder<'_>,
        renderer: &mut Renderer,
        settings: &FrameSettings,
        request: &FrameRequest<'_>,
    ) -> Result<(), StreamError> {
        self.record_uploads(rec)?;
        let settings = paged_settings(settings);
        let result = match self.trace_hook(renderer) {
            Ok(hook) => renderer
                .record_frame_hooked(rec, &hook.streamer.scene, &settings, request, &hook)
                .map_err(render_err),
            Err(e) => Err(e),
        };
        if let Err(e) = result {
            // Recording again re-records the same uploads (harmless if these ran).
            if let Some(open) = self.open.as_mut() {
                open.recorded = false;
            }
            return Err(e);
        }
        rec.to_host_barrier();
        Ok(())
    }

    /// End the frame once its submission completed: read the feedback, mark the used
    /// blocks, send the missing ones to the loader (nearer the root first, then by rays)
    /// and return the frame's statistics.
    pub fn end_frame(&mut self) -> Result<FrameStats, StreamError> {
        if !self.open.as_ref().is_some_and(|o| o.recorded) {
            return Err(StreamError::Unsupported("end_frame without a recorded frame".into()));
        }
        let open =
            self.open.take().ok_or_else(|| StreamError::Unsupported("end_frame outside a frame".into()))?;
        let frame = self.frame;
        let fb_words: Vec<u32> = self.feedback.read().map_err(gpu)?;
        let blocks = self.info.blocks.len() as u32;
        let fb = Feedback::decode(&fb_words, &self.layout, self.settings.feedback_capacity, blocks);
        self.residency.touch_pages(fb.used_pages.iter().copied(), frame);
        // Blocks in flight are bounded (what waits for upload included), so host memory
        // does not grow with the number of blocks a view asks for.
        let mut room = (2 * self.settings.upload_bytes_per_frame)
            .saturating_sub(self.requested_bytes + self.pending.iter().map(|(_, u)| u.bytes()).sum::<u64>());
        let mut wanted = Vec::new();
        for id in self.residency.schedule(&fb.requests) {
            let bytes = self.info.unit_bytes(id);
            if bytes <= room || (wanted.is_empty() && self.requested_bytes == 0 && self.pending.is_empty()) {
                room = room.saturating_sub(bytes);
                self.requested_bytes += bytes;
                wanted.push(id);
            } else {
                self.residency.cancel(id);
            }
        }
        self.loader.request(wanted);
        let misses: u64 = fb.requests.iter().map(|&(_, n)| n as u64).sum();
        let loadable = fb.requests.iter().any(|&(b, _)| !self.residency.is_bad(b)) || fb.overflow > 0;
        let stats = FrameStats {
            frame,
            resident_blocks: self.residency.resident(),
            resident_bytes: (0..blocks)
                .filter(|&b| self.residency.is_resident(b))
                .map(|b| self.info.unit_bytes(b))
                .sum(),
            requests: fb.count,
            misses,
            overflow: fb.overflow,
            blocks_uploaded: open.placed,
            bytes_uploaded: open.staged,
            evicted: open.evicted,
            waiting: open.waiting,
            frame_ms: open.start.elapsed().as_secs_f64() * 1e3,
            converged: !loadable && self.pending.is_empty(),
        };
        self.frame += 1;
        Ok(stats)
    }

    /// One shaded frame in its own submission (the standalone path of `esvo render
    /// --gpu-budget`): [`Streamer::record_frame`] into an esvo image, read back as
    /// [`Renderer::render`] returns it, with the frame's statistics.
    pub fn render_frame(
        &mut self,
        renderer: &mut Renderer,
        settings: &FrameSettings,
    ) -> Result<(RenderOutput, FrameStats), StreamError> {
        let ctx = self.ctx.clone();
        let image = ctx
            .create_storage_image(
                "esvo stream output",
                renderer.width(),
                renderer.height(),
                ImageFormat::Rgba8,
            )
            .map_err(gpu)?;
        self.begin_frame()?;
        let mut failed = None;
        let submitted = ctx.one_shot("esvo stream frame", |rec| {
            rec.image_to_general(&image)?;
            if let Err(e) =
                self.record_frame(rec, renderer, settings, &FrameRequest::new(RenderTarget::Image(&image)))
            {
                failed = Some(e);
            }
            Ok(())
        });
        if let Some(e) = failed.or(submitted.err().map(gpu)) {
            if let Some(open) = self.open.as_mut() {
                open.recorded = false;
            }
            return Err(e);
        }
        let rgba = ctx.read_image(&image).map_err(gpu)?;
        renderer.forget_target(image.view());
        let out = renderer.read_frame_output(rgba).map_err(render_err)?;
        Ok((out, self.end_frame()?))
    }

    /// Trace `rays` through what is resident, after uploading what the loader delivered
    /// (primary rays only, no shading). Returns the G-buffer records (`node` is a
    /// physical dword of the pool, [`Self::host_pool`]) and the frame's statistics.
    pub fn frame(&mut self, rays: &[GpuRay]) -> Result<(Vec<[u32; 4]>, FrameStats), StreamError> {
        self.begin_frame()?;
        let result = self.trace_rays(rays);
        let hits = match result {
            Ok(h) => h,
            Err(e) => {
                if let Some(open) = self.open.as_mut() {
                    open.recorded = false;
                }
                return Err(e);
            }
        };
        Ok((hits, self.end_frame()?))
    }

    fn trace_rays(&mut self, rays: &[GpuRay]) -> Result<Vec<[u32; 4]>, StreamError> {
        let count =
            u32::try_from(rays.len()).map_err(|_| StreamError::Unsupported("too many rays".into()))?;
        let ray_buf = self
            .ctx
            .upload_buffer("stream rays", nonempty_rays(rays), vk::BufferUsageFlags::STORAGE_BUFFER)
            .map_err(gpu)?;
        let hit_buf = self
            .ctx
            .create_buffer(
                "stream hits",
                count.max(1) as u64 * HIT_BYTES,
                vk::BufferUsageFlags::STORAGE_BUFFER,
                MemoryKind::Readback,
            )
            .map_err(gpu)?;
        let set = self.trace_set(&ray_buf, &hit_buf)?;
        let push = self.push(count);
        let ctx = self.ctx.clone();
        let mut failed = None;
        ctx.one_shot("esvo stream frame", |rec: &mut Recorder<'_>| {
            if let Err(e) = self.record_uploads(rec) {
                failed = Some(e);
                return Ok(());
            }
            if count > 0 {
                rec.dispatch_pass(
                    "esvo paged trace",
                    &self.kernel.pipeline,
                    &[&set],
                    bytemuck::bytes_of(&push),
                    trace_groups(count),
                )?;
            }
            rec.to_host_barrier();
            Ok(())
        })
        .map_err(gpu)?;
        if let Some(e) = failed {
            return Err(e);
        }
        let hits: Vec<u32> = hit_buf.read().map_err(gpu)?;
        Ok(hits.chunks_exact(4).take(rays.len()).map(|c| [c[0], c[1], c[2], c[3]]).collect())
    }
}

/// Most staging bytes block `id` takes: its words, in the compact modes padded to its
/// pages and followed by its records, then its compact base entries.
fn stage_bound(info: &StreamInfo, id: u32) -> u64 {
    let Some(b) = info.blocks.get(id as usize) else { return 0 };
    match &info.records {
        Some(_) => info.unit_pages(id) as u64 * PAGE_BYTES as u64 + 4 * base_slots(b).len() as u64,
        None => 4 * b.len as u64,
    }
}

/// What block `id` placed at physical page `page` puts in the pool and, in the compact
/// modes, in the compact base: the block's words, then (at the first record boundary of
/// the pool's bytes after them) its records; its base entries renumbered to the
/// pool's records (entries outside its own run become "no descriptor").
fn pool_image(info: &StreamInfo, id: u32, page: u32, unit: BlockUnit) -> (Vec<u32>, Vec<u32>) {
    let (Some(b), Some(e)) =
        (info.blocks.get(id as usize), info.records.as_ref().and_then(|r| r.entries.get(id as usize)))
    else {
        return (unit.words, Vec::new());
    };
    let mut words = unit.words;
    let rb = info.record_bytes().max(1) as u64;
    let mut first_phys = 0u64;
    if !unit.records.is_empty() {
        let start = page as u64 * PAGE_DWORDS as u64 + b.len as u64;
        first_phys = (4 * start).div_ceil(rb);
        let pad = (first_phys * rb - 4 * start) as usize;
        let mut bytes = vec![0u8; pad];
        bytes.extend_from_slice(&unit.records);
        bytes.resize(bytes.len().div_ceil(4) * 4, 0);
        words.extend(bytes.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])));
    }
    let (lo, hi) = (e.first as u64, e.first as u64 + e.count as u64);
    let base = unit
        .base
        .iter()
        .map(|&v| {
            let v = v as u64;
            if (lo..hi).contains(&v) {
                u32::try_from(v - lo + first_phys).unwrap_or(u32::MAX)
            } else {
                u32::MAX
            }
        })
        .collect();
    (words, base)
}

/// The settings of a paged frame: `settings` without the beam pre-pass and binning.
pub fn paged_settings(settings: &FrameSettings) -> FrameSettings {
    FrameSettings { beam: false, binning: None, ..*settings }
}

fn nonempty_rays(rays: &[GpuRay]) -> &[GpuRay] {
    const EMPTY: [GpuRay; 1] = [GpuRay::new([0.0; 3], [0.0; 3], 0.0, 0.0)];
    if rays.is_empty() {
        &EMPTY
    } else {
        rays
    }
}

/// One paged trace of `rays` over a given pool and page map, in one submission: what the
/// tests compare with the CPU twin ([`super::cast_paged`]). `root` is a virtual dword.
#[allow(clippy::too_many_arguments)]
pub fn trace_once(
    ctx: &GpuContext,
    pool: &[u32],
    map: &super::PageMap,
    root: u32,
    blocks: u32,
    contours: bool,
    feedback_capacity: u32,
    rays: &[GpuRay],
) -> Result<(Vec<[u32; 4]>, Feedback), StreamError> {
    let gpu = |e: crate::gpu::GpuError| StreamError::Unsupported(format!("GPU: {e}"));
    let kernel =
        ctx.kernel(if contours { Kernel::PagedTraceContours } else { Kernel::PagedTrace }).map_err(gpu)?;
    let pool_pages = map.reverse.len() as u32;
    let words = if pool.is_empty() { &[0u32][..] } else { pool };
    let buf = ctx
        .create_buffer(
            "paged pool",
            4 * words.len() as u64 + PAGE_BYTES as u64,
            ADDRESSED,
            MemoryKind::DeviceLocal,
        )
        .map_err(gpu)?;
    let addr = buf.device_address().ok_or_else(|| StreamError::Unsupported("no device address".into()))?;
    let aligned = addr.next_multiple_of(PAGE_BYTES as u64);
    let mut staging = ctx
        .create_buffer(
            "paged pool staging",
            4 * words.len() as u64,
            vk::BufferUsageFlags::empty(),
            MemoryKind::Upload,
        )
        .map_err(gpu)?;
    staging.write(0, words).map_err(gpu)?;
    let storage = vk::BufferUsageFlags::STORAGE_BUFFER;
    let table = ctx.upload_buffer("paged table", nonempty(&map.table), storage).map_err(gpu)?;
    let reverse = ctx.upload_buffer("paged reverse", nonempty(&map.reverse), storage).map_err(gpu)?;
    let layout = FeedbackLayout::new(feedback_capacity, blocks, pool_pages);
    let feedback = ctx
        .create_buffer("paged feedback", 4 * layout.total as u64, storage, MemoryKind::Readback)
        .map_err(gpu)?;
    let count = rays.len() as u32;
    let ray_buf = ctx.upload_buffer("paged rays", nonempty_rays(rays), storage).map_err(gpu)?;
    let hit_buf = ctx
        .create_buffer("paged hits", count.max(1) as u64 * HIT_BYTES, storage, MemoryKind::Readback)
        .map_err(gpu)?;
    let set = kernel
        .descriptor_set(&[
            Resource::Buffer(&ray_buf),
            Resource::Buffer(&hit_buf),
            Resource::Buffer(&table),
            Resource::Buffer(&reverse),
            Resource::Buffer(&feedback),
        ])
        .map_err(gpu)?;
    let push = PagedTracePush {
        words_addr: address_words(aligned),
        root,
        ray_count: count,
        word_count: pool.len() as u32,
        page_count: map.table.len() as u32,
        pool_pages,
        block_count: blocks,
        feedback_capacity,
        pad0: 0,
    };
    ctx.one_shot("paged trace", |rec| {
        rec.host_to_transfer_barrier();
        rec.copy_buffer_regions(&staging, &buf, &[(0, aligned - addr, 4 * words.len() as u64)])?;
        rec.fill_buffer(&feedback, 0)?;
        rec.transfer_to_compute_barrier();
        if count > 0 {
            rec.dispatch_pass(
                "paged trace",
                &kernel.pipeline,
                &[&set],
                bytemuck::bytes_of(&push),
                trace_groups(count),
            )?;
        }
        rec.to_host_barrier();
        Ok(())
    })
    .map_err(gpu)?;
    let hits: Vec<u32> = hit_buf.read().map_err(gpu)?;
    let fb: Vec<u32> = feedback.read().map_err(gpu)?;
    Ok((
        hits.chunks_exact(4).take(rays.len()).map(|c| [c[0], c[1], c[2], c[3]]).collect(),
        Feedback::decode(&fb, &layout, feedback_capacity, blocks),
    ))
}

fn nonempty(v: &[u32]) -> &[u32] {
    if v.is_empty() {
        &[crate::constants::PAGE_ABSENT_BIT]
    } else {
        v
    }
}
