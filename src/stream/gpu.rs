//! The paged frame on the GPU: a pool of resident blocks, its page table, the feedback
//! buffer and `glsl/paged_trace.comp`, fed by the loader thread. Every upload of a frame
//! (the blocks that arrived, the page table) is copied from the staging buffer by commands
//! recorded in the frame's own command buffer, in front of the trace: no submission per
//! block, and no frame ever waits for the file.

use super::loader::Loader;
use super::residency::Residency;
use super::{BlockFile, StreamError, StreamInfo};
use crate::abi::push::PagedTracePush;
use crate::abi::{address_words, Kernel, Ray as GpuRay, HIT_BYTES};
use crate::constants::{FEEDBACK_HEADER_WORDS, PAGE_BYTES, PAGE_DWORDS};
use crate::gpu::ash::vk;
use crate::gpu::{Buffer, ComputeKernel, GpuContext, MemoryKind, Recorder, Resource};
use crate::render::trace::trace_groups;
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
    /// Most bytes of blocks uploaded per frame (the staging buffer's size).
    pub upload_bytes_per_frame: u64,
}

impl StreamSettings {
    /// A budget in bytes with the default feedback capacity (4096) and upload size
    /// (a quarter of the budget, 4 MiB at least).
    pub fn with_budget(budget_bytes: u64) -> Self {
        StreamSettings {
            budget_bytes,
            feedback_capacity: 4096,
            upload_bytes_per_frame: (budget_bytes / 4).max(4 << 20),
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
pub struct Streamer {
    ctx: GpuContext,
    file: Arc<BlockFile>,
    info: StreamInfo,
    settings: StreamSettings,
    residency: Residency,
    loader: Loader,
    kernel: ComputeKernel,
    pool: Buffer,
    pool_offset: u64,
    pool_addr: u64,
    table: Buffer,
    reverse: Buffer,
    feedback: Buffer,
    staging: Buffer,
    layout: FeedbackLayout,
    /// The pool as the GPU holds it (attribute lookups and the CPU twin read it).
    host_pool: Vec<u32>,
    /// Loaded blocks not yet uploaded (the staging buffer was full, or no room yet).
    pending: VecDeque<(u32, Vec<u32>)>,
    /// Load failures not yet reported.
    faults: Vec<String>,
    frame: u64,
}

impl Streamer {
    /// Open the streaming state of `file` on `ctx` under `settings`. A budget below the
    /// root block is [`StreamError::Budget`].
    pub fn new(ctx: &GpuContext, file: BlockFile, settings: StreamSettings) -> Result<Self, StreamError> {
        let gpu = |e: crate::gpu::GpuError| StreamError::Unsupported(format!("GPU: {e}"));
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
        let upload = settings.upload_bytes_per_frame.min(pool_bytes);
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
        let mut s = Streamer {
            ctx: ctx.clone(),
            file,
            info,
            settings: StreamSettings { upload_bytes_per_frame: upload, ..settings },
            residency,
            loader,
            kernel,
            pool,
            pool_offset,
            pool_addr,
            table,
            reverse,
            feedback,
            staging,
            layout,
            host_pool: vec![0; (pool_pages * PAGE_DWORDS) as usize],
            pending: VecDeque::new(),
            faults: Vec::new(),
            frame: 0,
        };
        // The root block is read before the first frame: without it no ray can start.
        let root = s.file.read_block(0)?;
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

    /// The pool's words as the GPU holds them.
    pub fn host_pool(&self) -> &[u32] {
        &self.host_pool
    }

    /// Load failures since the last call, one line each (each block reported once).
    pub fn take_faults(&mut self) -> Vec<String> {
        std::mem::take(&mut self.faults)
    }

    /// Wait up to `timeout` for the loader to deliver at least one block (what a host
    /// with nothing else to do between frames may call).
    pub fn wait_for_loads(&mut self, timeout: std::time::Duration) {
        if let Some(l) = self.loader.wait_next(timeout) {
            self.accept(l);
        }
    }

    fn accept(&mut self, (id, result): super::loader::Loaded) {
        match result {
            Ok(words) => self.pending.push_back((id, words)),
            Err(e) => {
                self.residency.fail(id);
                self.faults.push(format!("{}: {e} (treated as absent)", self.file.path().display()));
            }
        }
    }

    /// Trace `rays` through what is resident, after uploading what the loader delivered.
    /// Returns the G-buffer records (`node` is a physical dword of [`Self::host_pool`])
    /// and the frame's statistics.
    pub fn frame(&mut self, rays: &[GpuRay]) -> Result<(Vec<[u32; 4]>, FrameStats), StreamError> {
        let gpu = |e: crate::gpu::GpuError| StreamError::Unsupported(format!("GPU: {e}"));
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
        while let Some((id, words)) = self.pending.pop_front() {
            let bytes = 4 * words.len() as u64;
            if staged + bytes > self.settings.upload_bytes_per_frame {
                waiting.push_back((id, words));
                continue;
            }
            match self.residency.place(id, frame) {
                Some((page, gone)) => {
                    evicted += gone.len() as u32;
                    self.staging.write(staged, &words).map_err(gpu)?;
                    let dst = page as usize * PAGE_DWORDS as usize;
                    self.host_pool[dst..dst + words.len()].copy_from_slice(&words);
                    regions.push((staged, self.pool_offset + dst as u64 * 4, bytes));
                    staged += bytes;
                    placed.push(id);
                }
                None if self.residency.is_bad(id) => {
                    self.faults.push(format!(
                        "{}: block {id} ({bytes} bytes) does not fit the GPU budget (treated as absent)",
                        self.file.path().display()
                    ));
                }
                None => waiting.push_back((id, words)),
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
        let set = self
            .kernel
            .descriptor_set(&[
                Resource::Buffer(&ray_buf),
                Resource::Buffer(&hit_buf),
                Resource::Buffer(&self.table),
                Resource::Buffer(&self.reverse),
                Resource::Buffer(&self.feedback),
            ])
            .map_err(gpu)?;
        let push = PagedTracePush {
            words_addr: address_words(self.pool_addr),
            root: self.info.root,
            ray_count: count,
            word_count: self.residency.pool_pages() * PAGE_DWORDS,
            page_count: self.residency.map.table.len() as u32,
            pool_pages: self.residency.pool_pages(),
            block_count: self.info.blocks.len() as u32,
            feedback_capacity: self.settings.feedback_capacity,
            pad0: 0,
        };
        let reverse_bytes = 4 * self.residency.map.reverse.len() as u64;
        self.ctx
            .one_shot("esvo stream frame", |rec: &mut Recorder<'_>| {
                rec.host_to_transfer_barrier();
                rec.copy_buffer_regions(&self.staging, &self.pool, &regions)?;
                rec.copy_buffer_regions(&self.staging, &self.table, &[(upload, 0, table_bytes)])?;
                rec.copy_buffer_regions(
                    &self.staging,
                    &self.reverse,
                    &[(upload + table_bytes, 0, reverse_bytes)],
                )?;
                rec.fill_buffer(&self.feedback, 0)?;
                rec.transfer_to_compute_barrier();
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
        let hits: Vec<u32> = hit_buf.read().map_err(gpu)?;
        let fb_words: Vec<u32> = self.feedback.read().map_err(gpu)?;
        let blocks = self.info.blocks.len() as u32;
        let fb = Feedback::decode(&fb_words, &self.layout, self.settings.feedback_capacity, blocks);
        self.residency.touch_pages(fb.used_pages.iter().copied(), frame);
        let wanted = self.residency.schedule(&fb.requests);
        self.loader.request(wanted);
        let misses: u64 = fb.requests.iter().map(|&(_, n)| n as u64).sum();
        let loadable = fb.requests.iter().any(|&(b, _)| !self.residency.is_bad(b)) || fb.overflow > 0;
        let stats = FrameStats {
            frame,
            resident_blocks: self.residency.resident(),
            resident_bytes: (0..blocks)
                .filter(|&b| self.residency.is_resident(b))
                .map(|b| 4 * self.info.blocks[b as usize].len as u64)
                .sum(),
            requests: fb.count,
            misses,
            overflow: fb.overflow,
            blocks_uploaded: placed.len() as u32,
            bytes_uploaded: staged,
            evicted,
            frame_ms: start.elapsed().as_secs_f64() * 1e3,
            converged: !loadable && self.pending.is_empty(),
        };
        self.frame += 1;
        Ok((hits.chunks_exact(4).take(rays.len()).map(|c| [c[0], c[1], c[2], c[3]]).collect(), stats))
    }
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
