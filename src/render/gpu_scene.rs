//! An octree on the GPU: the runtime words verbatim (reached through a buffer device
//! address, so pools above the 128 MiB binding limit of lavapipe work) and, in the compact
//! attribute mode, its two parallel arrays.
//!
//! Untrusted by default: [`GpuScene::upload`] takes a [`ValidOctree`] as it is and
//! validates any other octree first, so malformed words never reach a kernel through it.
//! The kernels are bounds-safe on their own as well (every fetch is checked against
//! [`GpuScene::bounds`]), which is what keeps [`GpuScene::from_words`] safe.

use super::error::{RenderError, RenderResult};
use crate::constants::PAGE_BYTES;
use crate::format::{AttributeMode, AttributeStore, Cube, Octree, ValidOctree};
use crate::gpu::ash::vk;
use crate::gpu::{Buffer, GpuContext, MemoryKind};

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
    /// An SVDAG (`render::dag`): `words` are DAG words, `records` the leaf attributes.
    dag: bool,
}

impl GpuScene {
    /// Uploads `octree` (one submission per buffer), validating it first unless it is a
    /// [`ValidOctree`] already. Needs `bufferDeviceAddress`.
    pub fn upload<'a>(ctx: &GpuContext, octree: impl Into<SceneSource<'a>>) -> RenderResult<Self> {
        let octree: &Octree = match octree.into() {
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
        let (words, words_addr) = upload_aligned(ctx, "esvo nodes", &octree.words, PAGE_BYTES as u64)?;
        let compact = match &octree.attributes {
            AttributeStore::Compact(c) => Some((&c.base, c.records.as_flattened())),
            AttributeStore::Compact6(c) => Some((&c.base, c.records.as_flattened())),
            AttributeStore::Palette => None,
        };
        let (base, records) = match compact {
            Some((base, bytes)) => {
                let base = upload_aligned(ctx, "esvo compact base", nonempty(base), 16)?;
                // Records are 5 or 6 bytes; the shader reads them as words (two per record,
                // so one word of slack at the end).
                let mut bytes = bytes.to_vec();
                bytes.resize(bytes.len().div_ceil(4) * 4 + 8, 0);
                let packed: Vec<u32> =
                    bytes.chunks_exact(4).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
                let records = upload_aligned(ctx, "esvo compact records", &packed, 16)?;
                (Some(base), Some(records))
            }
            None => (None, None),
        };
        Ok(GpuScene {
            words,
            words_addr,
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
            dag: false,
        })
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
            dag: false,
        })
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
            dag: true,
        }
    }

    /// Whether this is an SVDAG scene (traced by `dag_trace`, shaded by leaf index).
    pub fn is_dag(&self) -> bool {
        self.dag
    }

    /// The levels of an SVDAG scene; `None` for an octree.
    pub fn dag_depth(&self) -> Option<u32> {
        self.dag.then_some(self.depth)
    }

    /// Device address of dword 0 of the node pool (8 KiB aligned, spec §4.8).
    pub fn words_address(&self) -> u64 {
        self.words_addr
    }
    /// Addresses of the compact base and record arrays (0 in palette mode).
    pub fn compact_addresses(&self) -> (u64, u64) {
        (self.base.as_ref().map_or(0, |b| b.1), self.records.as_ref().map_or(0, |r| r.1))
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
    let buffer = ctx.create_buffer(name, bytes + align, ADDRESSED, MemoryKind::DeviceLocal)?;
    let addr = buffer
        .device_address()
        .ok_or_else(|| RenderError::Unsupported(format!("buffer `{name}` has no device address")))?;
    let pad = addr.next_multiple_of(align) - addr;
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
