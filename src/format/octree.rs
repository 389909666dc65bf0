//! The built octree: runtime blocks exactly as the GPU maps them, plus what describes them.

use super::{AttributeMode, Cube};
use serde::{Deserialize, Serialize};

/// One relocatable block inside [`Octree::words`] (spec §4.2).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BlockRange {
    /// First dword of the block; a multiple of `PAGE_DWORDS` (8 KiB aligned, spec §4.8).
    pub start: u32,
    /// Length in dwords (node area, BlockInfo, AttachInfos and attachment data).
    pub len: u32,
}

/// The compact attribute mode's parallel arrays (never interleaved with nodes).
///
/// The record of child `c` of the descriptor at dword `n` is
/// `records[base[n / 2] + popc(validMask & ((1 << c) - 1))]`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct CompactAttributes<R = [u8; 5]> {
    /// One entry per qword slot of [`Octree::words`]: the index of the first record of the
    /// descriptor in that slot, or `u32::MAX` for slots that hold no descriptor.
    pub base: Vec<u32>,
    /// Packed records: 5 bytes (YCoCg 8:6:6, octahedral normal 6+6, material) or, in
    /// `compact6`, 6 bytes (YCoCg 8:8:8, octahedral normal 8+8, material).
    pub records: Vec<R>,
}

/// Where an octree's colour, normal and material live. The compact arrays are part of the
/// mode, so no octree can hold arrays its mode does not use, or lack those it needs.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub enum AttributeStore {
    /// Palette attachments inside the blocks (type 3 in slot 1, spec §4.6): nothing outside
    /// [`Octree::words`].
    #[default]
    Palette,
    /// The compact 5-byte records in arrays parallel to the words; slot 1 of every block is void.
    Compact(CompactAttributes),
    /// The 6-byte records (`format::attrib::encode_compact6`) in the same arrangement.
    Compact6(CompactAttributes<[u8; 6]>),
}

impl AttributeStore {
    /// The plain selector of this store (what options and the file's metadata name).
    pub fn mode(&self) -> AttributeMode {
        match self {
            Self::Palette => AttributeMode::Palette,
            Self::Compact(_) => AttributeMode::Compact,
            Self::Compact6(_) => AttributeMode::Compact6,
        }
    }
    /// The compact arrays, in compact mode.
    pub fn compact(&self) -> Option<&CompactAttributes> {
        match self {
            Self::Compact(c) => Some(c),
            _ => None,
        }
    }
    /// The compact arrays for writing, in compact mode.
    pub fn compact_mut(&mut self) -> Option<&mut CompactAttributes> {
        match self {
            Self::Compact(c) => Some(c),
            _ => None,
        }
    }
    /// The 6-byte record arrays, in `compact6` mode.
    pub fn compact6(&self) -> Option<&CompactAttributes<[u8; 6]>> {
        match self {
            Self::Compact6(c) => Some(c),
            _ => None,
        }
    }
    /// The 6-byte record arrays for writing, in `compact6` mode.
    pub fn compact6_mut(&mut self) -> Option<&mut CompactAttributes<[u8; 6]>> {
        match self {
            Self::Compact6(c) => Some(c),
            _ => None,
        }
    }
    /// The base array and the record count of either compact store.
    pub fn compact_base(&self) -> Option<(&[u32], usize)> {
        match self {
            Self::Palette => None,
            Self::Compact(c) => Some((&c.base, c.records.len())),
            Self::Compact6(c) => Some((&c.base, c.records.len())),
        }
    }
}

/// Counts that `esvo info` reports and benchmarks divide by.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct OctreeStats {
    /// Child descriptors (internal voxels, root included).
    pub nodes: u64,
    /// Leaf voxels.
    pub leaves: u64,
    /// Far-pointer slots in use.
    pub far_pointers: u64,
    /// Far-pointer slots reserved but unused (stay zero).
    pub far_slots_unused: u64,
    /// 8 KiB pages of node area (headers included).
    pub pages: u64,
    /// Dwords of page padding (spec §4.4).
    pub padding_dwords: u64,
    /// Contour words.
    pub contours: u64,
    /// Bytes of node area (descriptors, far slots, page headers, padding): the topology.
    pub topology_bytes: u64,
    /// Bytes of attribute data (palette nodes and values, or compact base + records).
    pub attribute_bytes: u64,
    /// Bytes of contour data.
    pub contour_bytes: u64,
    /// Blocks (relocatable units, spec §4.2).
    #[serde(default)]
    pub blocks: u64,
    /// Descriptors of the tree before identical subtrees were shared; nonzero exactly in
    /// an ESVO-DAG (spec §11.5), whose `nodes` are the descriptors stored.
    #[serde(default)]
    pub tree_nodes: u64,
}

/// A complete octree in the exact ESVO runtime format.
#[derive(Clone, Debug, PartialEq)]
pub struct Octree {
    /// The runtime buffer: every block verbatim, each at an 8 KiB-aligned dword offset.
    pub words: Vec<u32>,
    /// The blocks inside `words`; block 0 holds the root.
    pub blocks: Vec<BlockRange>,
    /// Dword index of the root descriptor.
    pub root: u32,
    /// Levels below the root (leaves are at scale `23 - depth`).
    pub depth: u32,
    /// World cube mapped onto [1,2)^3.
    pub cube: Cube,
    /// The attribute mode with its data.
    pub attributes: AttributeStore,
    /// Whether any descriptor carries contours (y words in use).
    pub has_contours: bool,
    /// Counts of what the build produced.
    pub stats: OctreeStats,
    /// Where the voxels came from (scene name or input file).
    pub source: String,
    /// Build options as JSON, for provenance.
    pub build_options: String,
}
