//! An octree on the GPU: the runtime words verbatim (reached through a buffer device
//! address, so pools above the 128 MiB binding limit of lavapipe work) and, in the compact
//! attribute mode, its two parallel arrays.
//!
//! Untrusted by default: [`GpuScene::upload`] takes a [`ValidOctree`] as it is and
//! validates any other octree first, so malformed words never reach a kernel through it.
//! The kernels are bounds-safe on their own as well (every fetch is checked against
//! [`GpuScene::bounds`]), which is what keeps [`GpuScene::from_words`] safe.

use super::dag::DagLayout;
use super::error::{RenderError, RenderResult};
use crate::constants::PAGE_BYTES;
use crate::format::{AttributeMode, AttributeStore, Cube, Octree, ValidOctree};
use crate::gpu::ash::vk;
use crate::gpu::{Buffer, GpuContext, MemoryKind, Recorder, StagingRing};
use std::collections::VecDeque;

/// Usage of every buffer the shaders reach by address.
const ADDRESSED: vk::BufferUsageFlags = vk::BufferUsageFlags::from_raw(
    vk::BufferUsageFlags::STORAGE_BUFFER.as_raw() | vk::BufferUsageFlags::SHADER_DEVICE_ADDRESS.as_raw(),
);

/// What [`GpuScene::upload`] takes: an octree proven well-formed, or one it validates.
#[derive(Clone, Copy)]
pub enum SceneSource<'a> {
    /// Already validated ([`crate::format::file::load`] or [`Octree::into_valid`]).
    Valid(&'a ValidOctree),
    /// Validated by the upload.
    Unchecked(&'a Octree),
}

impl<'a> From<&'a ValidOctree> for SceneSource<'a> {
    fn from(v: &'a ValidOctree) -> Self {
        SceneSource::Valid(v)
    }
}

impl<'a> From<&'a Octree> for SceneSource<'a> {
    fn from(o: &'a Octree) -> Self {
        SceneSource::Unchecked(o)
    }
}

/// An uploaded octree. Its buffers must outlive every frame recorded with it.
pub struct GpuScene {
    words: Buffer,
    words_addr: u64,
    base: Option<(Buffer, u64)>,
    records: Option<(Buffer, u64)>,
    root: u32,
    depth: u32,
    cube: Cube,
    attributes: AttributeMode,
    has_contours: bool,
    word_count: usize,
    base_count: usize,
    record_count: usize,
    /// An SVDAG (`render::dag`) in this GPU layout: `words` are DAG words, `records` the
    /// leaf attributes.
    dag: Option<DagLayout>,
    /// A streaming pool in a compact mode: the records live in `words` (from dword 0).
    records_in_words: bool,
}

impl GpuScene {
    /// Uploads `octree` (one submission per buffer), validating it first unless it is a
    /// [`ValidOctree`] already. Needs `bufferDeviceAddress`.
    pub fn upload<'a>(ctx: &GpuContext, octree: impl Into<SceneSource<'a>>) -> RenderResult<Self> {
        let octree = checked(ctx, octree.into())?;
        let (words, words_addr) = upload_aligned(ctx, "esvo nodes", &octree.words, PAGE_BYTES as u64)?;
        let (base, records) = match compact_arrays(&octree.attributes) {
            Some((base, bytes)) => {
                let base = upload_aligned(ctx, "esvo compact base", nonempty(base), 16)?;
                let records = upload_aligned(ctx, "esvo compact records", &packed_records(bytes), 16)?;
                (Some(base), Some(records))
            }
            None => (None, None),
        };
        Ok(GpuScene::assemble(octree, (words, words_addr), base, records))
    }

    /// Starts an upload recorded into the host's command buffers: validates `octree` (as
    /// [`GpuScene::upload`] does), creates the device-local buffers and keeps a copy of
    /// the data, which [`SceneUpload::record`] streams through a [`StagingRing`] over one
    /// or more frames. No submission of esvo's own.
    pub fn begin_upload<'a>(
        ctx: &GpuContext,
        octree: impl Into<SceneSource<'a>>,
    ) -> RenderResult<SceneUpload> {
        let octree = checked(ctx, octree.into())?;
        let mut pending = VecDeque::new();
        let mut target = |name: &str, data: &[u32], align: u64, slot: usize| -> RenderResult<(Buffer, u64)> {
            let (buffer, addr, pad) = create_aligned(ctx, name, data.len() as u64 * 4, align)?;
            pending.push_back(PendingCopy {
                buffer: slot,
                offset: pad,
                bytes: bytemuck::cast_slice(data).to_vec(),
            });
            Ok((buffer, addr + pad))
        };
        let words = target("esvo nodes", &octree.words, PAGE_BYTES as u64, 0)?;
        let (base, records) = match compact_arrays(&octree.attributes) {
            Some((base, bytes)) => (
                Some(target("esvo compact base", nonempty(base), 16, 1)?),
                Some(target("esvo compact records", &packed_records(bytes), 16, 2)?),
            ),
            None => (None, None),
        };
        let scene = GpuScene::assemble(octree, words, base, records);
        Ok(SceneUpload { scene, pending, recorded_any: false })
    }

    /// [`GpuScene::begin_upload`] recorded whole into `rec` through `ring` in one frame:
    /// the scene may be used by frames recorded after it in the same command buffer (the
    /// copies end with a transfer-to-compute barrier) or in later submissions on the queue.
    /// Fails, recording nothing, when the ring has no room for the whole scene this frame
    /// (use [`SceneUpload`] to spread a large scene over several frames).
    pub fn record_upload<'a>(
        ctx: &GpuContext,
        rec: &mut Recorder<'_>,
        ring: &mut StagingRing,
        octree: impl Into<SceneSource<'a>>,
    ) -> RenderResult<Self> {
        let mut upload = GpuScene::begin_upload(ctx, octree)?;
        let need: u64 = upload.pending.iter().map(|p| (p.bytes.len() as u64).next_multiple_of(16)).sum();
        if need > ring.free_bytes() {
            return Err(RenderError::InvalidArgument(format!(
                "the scene needs {need} staging bytes; the ring has {} free of {} (a larger ring, or SceneUpload over several frames)",
                ring.free_bytes(),
                ring.capacity()
            )));
        }
        if !upload.record(rec, ring)? {
            return Err(RenderError::InvalidArgument(format!(
                "the scene's {need} staging bytes do not fit contiguously in the ring this frame ({} free)",
                ring.free_bytes()
            )));
        }
        upload.finish()
    }

    fn assemble(
        octree: &Octree,
        words: (Buffer, u64),
        base: Option<(Buffer, u64)>,
        records: Option<(Buffer, u64)>,
    ) -> Self {
        GpuScene {
            words: words.0,
            words_addr: words.1,
            base,
            records,
            root: octree.root,
            depth: octree.depth,
            cube: octree.cube,
            attributes: octree.attributes.mode(),
            has_contours: octree.has_contours,
            word_count: octree.words.len(),
            base_count: octree.attributes.compact_base().map_or(0, |(b, _)| b.len()),
            record_count: octree.attributes.compact_base().map_or(0, |(_, n)| n),
            dag: None,
            records_in_words: false,
        }
    }

    /// A bare node pool without attributes (hand-built test trees such as the spec's
    /// §7.6 trees, or ray-only use): `root` is the root descriptor's dword index. Not
    /// validated: the kernels' own bounds keep any words safe to trace.
    pub fn from_words(ctx: &GpuContext, words: &[u32], root: u32, has_contours: bool) -> RenderResult<Self> {
        if !ctx.info().has("bufferDeviceAddress") {
            return Err(RenderError::Unsupported(format!(
                "device '{}' has no bufferDeviceAddress (enabled)",
                ctx.info().name
            )));
        }
        let (buf, addr) = upload_aligned(ctx, "esvo nodes", nonempty(words), PAGE_BYTES as u64)?;
        Ok(GpuScene {
            words: buf,
            words_addr: addr,
            base: None,
            records: None,
            root,
            depth: 0,
            cube: Cube::default(),
            attributes: AttributeMode::Palette,
            has_contours,
            word_count: words.len(),
            base_count: 0,
            record_count: 0,
            dag: None,
            records_in_words: false,
        })
    }

    /// A scene over a pool of resident blocks (`stream::gpu`): `words` is the pool, of
    /// `word_count` dwords from the 8 KiB-aligned address `words_addr`; palette
    /// attributes, which blocks carry inside them (spec §4.6). `root` is the root's dword
    /// in the file (the paged trace translates it). Frames of it are traced by a hook
    /// ([`super::renderer::Renderer::record_frame_hooked`]).
    #[allow(clippy::too_many_arguments)]
    pub fn from_pool(
        words: Buffer,
        words_addr: u64,
        word_count: usize,
        root: u32,
        depth: u32,
        cube: Cube,
        has_contours: bool,
    ) -> Self {
        GpuScene {
            words,
            words_addr,
            base: None,
            records: None,
            root,
            depth,
            cube,
            attributes: AttributeMode::Palette,
            has_contours,
            word_count,
            base_count: 0,
            record_count: 0,
            dag: None,
            records_in_words: false,
        }
    }

    /// A streaming pool in a compact mode (`stream::gpu`): `words` hold the resident blocks
    /// and their records, read from dword 0 as one record array of `record_count` records;
    /// `base` (buffer, address) holds `base_count` entries, one per qword slot of the pool.
    #[allow(clippy::too_many_arguments)]
    pub fn from_pool_compact(
        (words, words_addr): (Buffer, u64),
        word_count: usize,
        base: (Buffer, u64),
        base_count: usize,
        record_count: usize,
        mode: AttributeMode,
        root: u32,
        depth: u32,
        cube: Cube,
        has_contours: bool,
    ) -> Self {
        GpuScene {
            base: Some(base),
            attributes: mode,
            base_count,
            record_count,
            records_in_words: true,
            ..GpuScene::from_pool(words, words_addr, word_count, root, depth, cube, has_contours)
        }
    }

    /// An SVDAG scene from its uploaded node words and leaf attribute array (`render::dag`).
    #[allow(clippy::too_many_arguments)]
    pub(super) fn from_dag_parts(
        (words, words_addr): (Buffer, u64),
        word_count: usize,
        attributes: (Buffer, u64),
        leaves: usize,
        root: u32,
        depth: u32,
        cube: Cube,
        mode: AttributeMode,
        layout: DagLayout,
    ) -> Self {
        GpuScene {
            words,
            words_addr,
            base: None,
            records: Some(attributes),
            root,
            depth,
            cube,
            attributes: mode,
            has_contours: false,
            word_count,
            base_count: 0,
            record_count: leaves,
            dag: Some(layout),
            records_in_words: false,
        }
    }

    /// Whether this is an SVDAG scene (traced by `dag_trace`, shaded by leaf index).
    pub fn is_dag(&self) -> bool {
        self.dag.is_some()
    }

    /// The GPU layout of an SVDAG scene's words (spec §11.6); `None` for an octree.
    pub fn dag_layout(&self) -> Option<DagLayout> {
        self.dag
    }

    /// The levels of an SVDAG scene; `None` for an octree.
    pub fn dag_depth(&self) -> Option<u32> {
        self.dag.map(|_| self.depth)
    }

    /// Device address of dword 0 of the node pool (8 KiB aligned, spec §4.8).
    pub fn words_address(&self) -> u64 {
        self.words_addr
    }
    /// Addresses of the compact base and record arrays (0 in palette mode).
    pub fn compact_addresses(&self) -> (u64, u64) {
        let records =
            if self.records_in_words { self.words_addr } else { self.records.as_ref().map_or(0, |r| r.1) };
        (self.base.as_ref().map_or(0, |b| b.1), records)
    }
    /// The compact base buffer, if any (a streaming pool writes its entries).
    pub fn compact_base_buffer(&self) -> Option<&Buffer> {
        self.base.as_ref().map(|b| &b.0)
    }
    /// Dword index of the root descriptor.
    pub fn root(&self) -> u32 {
        self.root
    }
    /// Levels below the root.
    pub fn depth(&self) -> u32 {
        self.depth
    }
    /// World cube of the octree.
    pub fn cube(&self) -> Cube {
        self.cube
    }
    /// How the scene's attributes are stored.
    pub fn attributes(&self) -> AttributeMode {
        self.attributes
    }
    /// Whether the trace uses the `contours` kernel variant.
    pub fn has_contours(&self) -> bool {
        self.has_contours
    }
    /// Dwords of the node buffer.
    pub fn word_count(&self) -> usize {
        self.word_count
    }
    /// What every kernel fetch is checked against: node words, compact base entries and
    /// compact records (the frame block's `bounds`; the trace push constants carry the
    /// first). Counts past 32 bits are clamped, which only shortens the readable range.
    pub fn bounds(&self) -> [u32; 4] {
        let c = |n: usize| u32::try_from(n).unwrap_or(u32::MAX);
        [c(self.word_count), c(self.base_count), c(self.record_count), 0]
    }
    /// The node buffer (for hosts that want to name or track it).
    pub fn words_buffer(&self) -> &Buffer {
        &self.words
    }
}

/// One copy still to record: `bytes` to buffer `buffer` (0 nodes, 1 base, 2 records) at
/// `offset`.
struct PendingCopy {
    buffer: usize,
    offset: u64,
    bytes: Vec<u8>,
}

/// A scene upload streamed through a [`StagingRing`] in the host's command buffers
/// ([`GpuScene::begin_upload`]): call [`SceneUpload::record`] once per frame until it
/// returns `true`, then [`SceneUpload::finish`]. The scene is usable by work recorded after
/// the last `record` (same command buffer or later submissions on the queue).
pub struct SceneUpload {
    scene: GpuScene,
    pending: VecDeque<PendingCopy>,
    recorded_any: bool,
}

impl SceneUpload {
    /// Bytes not yet recorded.
    pub fn remaining_bytes(&self) -> u64 {
        self.pending.iter().map(|p| p.bytes.len() as u64).sum()
    }

    /// Records as many copies as the ring has room for this frame (splitting the data into
    /// pieces), then a transfer-to-compute barrier. Returns `true` when everything has been
    /// recorded.
    pub fn record(&mut self, rec: &mut Recorder<'_>, ring: &mut StagingRing) -> RenderResult<bool> {
        let mut recorded = false;
        while let Some(copy) = self.pending.front_mut() {
            let dst = match copy.buffer {
                0 => &self.scene.words,
                1 => &self.scene.base.as_ref().ok_or_else(|| missing("base"))?.0,
                _ => &self.scene.records.as_ref().ok_or_else(|| missing("records"))?.0,
            };
            // The largest piece the ring takes: the free bytes, halved while they are not
            // contiguous (the ring's end is skipped on a wrap).
            let mut piece = (ring.free_bytes() / 16 * 16).min(copy.bytes.len() as u64);
            while piece > 0 && !ring.record_copy(rec, &copy.bytes[..piece as usize], dst, copy.offset)? {
                piece = if piece > 16 { (piece / 2).next_multiple_of(16) } else { 0 };
            }
            if piece == 0 {
                break;
            }
            recorded = true;
            copy.offset += piece;
            copy.bytes.drain(..piece as usize);
            if copy.bytes.is_empty() {
                self.pending.pop_front();
            }
        }
        if recorded {
            self.recorded_any = true;
            rec.transfer_to_compute_barrier();
        }
        Ok(self.pending.is_empty())
    }

    /// The scene, once every copy has been recorded.
    pub fn finish(self) -> RenderResult<GpuScene> {
        if !self.pending.is_empty() {
            return Err(RenderError::InvalidArgument(format!(
                "scene upload finished with {} bytes not recorded",
                self.remaining_bytes()
            )));
        }
        Ok(self.scene)
    }
}

fn missing(what: &str) -> RenderError {
    RenderError::InvalidArgument(format!("scene upload: no {what} buffer"))
}

/// `octree` proven well-formed, on a device that can trace it.
fn checked<'a>(ctx: &GpuContext, source: SceneSource<'a>) -> RenderResult<&'a Octree> {
    let octree: &Octree = match source {
        SceneSource::Valid(v) => v,
        SceneSource::Unchecked(o) => {
            o.validate().map_err(|e| RenderError::InvalidArgument(format!("invalid octree: {e}")))?;
            o
        }
    };
    if !ctx.info().has("bufferDeviceAddress") {
        return Err(RenderError::Unsupported(format!(
            "device '{}' has no bufferDeviceAddress (enabled): the ray cast reads the node pool by address",
            ctx.info().name
        )));
    }
    if octree.words.is_empty() {
        return Err(RenderError::InvalidArgument("the octree has no words".into()));
    }
    Ok(octree)
}

/// Records are 5 bytes; the shader reads them as words (two per record, so one word of
/// slack at the end).
/// The base array and the record bytes of a compact store (5- or 6-byte records).
fn compact_arrays(a: &AttributeStore) -> Option<(&[u32], &[u8])> {
    match a {
        AttributeStore::Compact(c) => Some((&c.base, c.records.as_flattened())),
        AttributeStore::Compact6(c) => Some((&c.base, c.records.as_flattened())),
        AttributeStore::Palette => None,
    }
}

/// Record bytes as the words the shader reads (two per record, so one word of slack at
/// the end).
fn packed_records(records: &[u8]) -> Vec<u32> {
    let mut bytes = records.to_vec();
    bytes.resize(bytes.len().div_ceil(4) * 4 + 8, 0);
    bytes.chunks_exact(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
}

pub(super) fn nonempty(v: &[u32]) -> &[u32] {
    if v.is_empty() {
        &[u32::MAX]
    } else {
        v
    }
}

/// A device-local buffer with `data` starting at an `align`-byte aligned device address:
/// the buffer is over-allocated and the data placed after the padding.
pub(super) fn upload_aligned(
    ctx: &GpuContext,
    name: &str,
    data: &[u32],
    align: u64,
) -> RenderResult<(Buffer, u64)> {
    let bytes = data.len() as u64 * 4;
    let (buffer, addr, pad) = create_aligned(ctx, name, bytes, align)?;
    let mut staging = ctx.create_buffer(
        &format!("{name} (staging)"),
        pad + bytes,
        vk::BufferUsageFlags::empty(),
        MemoryKind::Upload,
    )?;
    staging.write(pad, data)?;
    ctx.one_shot(&format!("upload {name}"), |rec| {
        rec.host_to_transfer_barrier();
        rec.copy_buffer(&staging, &buffer, pad + bytes)?;
        rec.transfer_to_compute_barrier();
        Ok(())
    })?;
    Ok((buffer, addr + pad))
}

/// A device-local buffer for `bytes` starting at an `align`-byte aligned device address:
/// the buffer, its address and the padding before the aligned start.
fn create_aligned(ctx: &GpuContext, name: &str, bytes: u64, align: u64) -> RenderResult<(Buffer, u64, u64)> {
    let buffer = ctx.create_buffer(name, bytes + align, ADDRESSED, MemoryKind::DeviceLocal)?;
    let addr = buffer
        .device_address()
        .ok_or_else(|| RenderError::Unsupported(format!("buffer `{name}` has no device address")))?;
    let pad = addr.next_multiple_of(align) - addr;
    Ok((buffer, addr, pad))
}
