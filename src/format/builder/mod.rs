//! Bottom-up builder: Morton-ordered voxel source → ESVO blocks (spec §2–§5).
//!
//! # Passes
//!
//! The source is read through [`VoxelSource::visit_nodes`]: leaves at any level and
//! internal nodes that carry a contour, in pre-order. It is visited **twice**; it must
//! yield the same nodes both times (checked: [`BuildError::Source`]). Buffer an expensive
//! source in a [`super::VoxelSet`] if needed.
//!
//! 1. **Topology** (streaming, bottom-up): the sorted node stream is folded level by level
//!    with one open node per level; a node arriving at level L first closes the open
//!    nodes at L and below (earlier subtrees). Closing a node appends it to its level's
//!    arrays (valid, non-leaf and contour masks, index of its first internal child in the
//!    level below, number of internal descendants). Internal children of a node are
//!    therefore contiguous in the level below.
//! 2. **Layout**: sibling groups are placed with the page padding rule (§4.4) into the
//!    node areas of blocks; descriptors are written and pointers patched when the child
//!    group is placed. Every descriptor's absolute dword index is remembered per node.
//! 3. **Assembly**: the exact output size is now known; the output is allocated once and
//!    each block copied in (page headers, BlockInfo, three AttachInfos, PaletteNodes, and
//!    room for the values), its node area freed right after.
//! 4. **Attributes** (second pass over the source): the same bottom-up fold, now with
//!    attributes and only O(depth) state. When a node closes, its children's values
//!    (leaves from the source, internal children filtered) are written straight into the
//!    output at the place its PaletteNode (or compact base) names, and its children's
//!    contour words where its y word points.
//!
//! # Contours
//!
//! A node's contourMask goes into its y word during layout; assembly appends each
//! block's contour words in slot 0 (type 6) right after the AttachInfos, in address
//! order of their descriptors, sets `y = ((first word − n) << 8) | contourMask` (§4.5)
//! and puts the attribute data (slot 1) after them, at an even dword. Without any
//! contour, slot 0 is void and every y is 0.
//!
//! # Layout rule
//!
//! Within a block, groups are placed depth-first in pre-order of their parents (children
//! in ascending c), so every in-block near pointer points forward. A far slot is reserved
//! for a sibling when its child group goes to another block, or when the upper bound
//! `66 + 10·Σ desc(s)` over the earlier siblings s that stay in the block exceeds the near
//! reach of 0xFFFE dwords: a subtree with `desc` internal descendants occupies at most
//! `Σ (2N + 1) ≤ 10·desc` dwords (each group of `num` descriptors has `N ≤ 4·num` dwords
//! with its slots, plus at most `N + 1` of padding), 32 covers the rest of the own group
//! and 34 the padding in front of the child group. Far pointers are emitted exactly when
//! the 15-bit offset overflows (§3.3); reserved slots that stay unused are zero.
//!
//! # Block partition rule
//!
//! A block is filled from a FIFO of pending groups (the root's group first). The members
//! of a group taken from the FIFO each keep their whole subtree in the current block if
//! its estimated size (`2·desc + desc/16 + 2` dwords) still fits `block_dwords`;
//! otherwise their child group is queued and reached through a far pointer. Subtrees
//! kept whole are laid out without further checks. When the block's work runs out, the
//! next pending group joins the same block if its group fits, else a new block starts.
//! `block_dwords` thus bounds a block's node area approximately; palette data comes on
//! top, and the 24-bit palette pointer limit is checked exactly (`BuildError::Limit`).
//!
//! # Memory
//!
//! Peak = output + working set. Working set, per internal node: 1 (valid) + 4 (first
//! child) + 4 (descendants) + 4 (descriptor index) = 13 bytes during layout, plus the
//! node areas of the blocks (the topology, ~8.6 bytes per node), which are freed one by
//! one while the output is assembled; only the 4-byte descriptor index per node stays
//! through the attribute pass. Nothing is held per leaf. Level arrays grow by doubling,
//! so their capacity can reach twice the figure above, but they are freed before the
//! output is allocated. Largest sum: output + topology + 4 bytes per node (assembly).
//! The benchmark (`benches/format.rs`) measures it: on a one-voxel sphere shell the heap
//! peak is 1.38–1.41× the output in palette mode and 1.14× in compact mode (output
//! ≈ 16.6 and 12.3 bytes per leaf).

use super::attrib::{
    encode_compact, encode_palette_node, filter_compact, filter_palette, palette_value, MAX_PALETTE_PTR,
};
use super::block::{
    block_info_words, chain, place_group, round_up, write_page_headers, ATTACH_DATA_OFS, NODE_ALIGN,
};
use super::descriptor::{encode_x, pointer_kind, PointerKind};
use super::voxel::{Attributes, SourceNode};
use super::{
    AttributeMode, AttributeStore, BlockRange, BuildError, CompactAttributes, Cube, Octree, OctreeStats,
    VoxelSource, MAX_DEPTH,
};
use crate::constants::{
    ATTACH_SLOT_ATTRIB, ATTACH_TYPE_CONTOUR, ATTACH_TYPE_PALETTE, ATTACH_TYPE_VOID, DESC_CONTOUR_PTR_SHIFT,
    PAGE_DWORDS,
};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

mod assembly;
mod attributes;
mod layout;
mod source;

use assembly::assemble;
use attributes::{fill_attributes, Compact6Rec, CompactRec, PaletteRec};
use layout::layout;
use source::gather_topology;

/// Default target of a block's node area in dwords (1 MiB).
pub const DEFAULT_BLOCK_DWORDS: u32 = 256 * 1024;
/// Smallest accepted `block_dwords` (a few groups per block; for tests of far pointers).
pub const MIN_BLOCK_DWORDS: u32 = 64;
/// Largest accepted `block_dwords`: keeps the palette data (≤ 8.5× the node area) well
/// inside the 24-bit pointer range.
pub const MAX_BLOCK_DWORDS: u32 = 1 << 20;

fn default_block_dwords() -> u32 {
    DEFAULT_BLOCK_DWORDS
}

/// Options of [`build`].
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BuildOptions {
    /// How colour, normal and material are stored.
    pub attributes: AttributeMode,
    /// World cube of the source's voxel grid.
    pub cube: Cube,
    /// Name of the source, kept as metadata.
    pub source_name: String,
    /// Target size of a block's node area in dwords (see the partition rule above);
    /// `MIN_BLOCK_DWORDS..=MAX_BLOCK_DWORDS`. Small values force many blocks and
    /// cross-block far pointers.
    #[serde(default = "default_block_dwords")]
    pub block_dwords: u32,
}

impl Default for BuildOptions {
    fn default() -> Self {
        Self {
            attributes: AttributeMode::Palette,
            cube: Cube::default(),
            source_name: String::new(),
            block_dwords: DEFAULT_BLOCK_DWORDS,
        }
    }
}

/// Build an octree from a Morton-ordered voxel source (visited twice, see above).
pub fn build(source: &dyn VoxelSource, options: &BuildOptions) -> Result<Octree, BuildError> {
    let depth = source.depth();
    if !(1..=MAX_DEPTH).contains(&depth) {
        return Err(BuildError::BadDepth(depth));
    }
    if !(MIN_BLOCK_DWORDS..=MAX_BLOCK_DWORDS).contains(&options.block_dwords) {
        return Err(BuildError::Limit(format!(
            "block_dwords {} is out of range ({MIN_BLOCK_DWORDS}..={MAX_BLOCK_DWORDS})",
            options.block_dwords
        )));
    }
    let topo = gather_topology(source, depth)?;
    let palette = options.attributes == AttributeMode::Palette;
    let laid = layout(topo, options.block_dwords, palette)?;
    let mut octree = assemble(laid, options)?;
    match options.attributes {
        AttributeMode::Palette => fill_attributes::<PaletteRec>(source, &mut octree)?,
        AttributeMode::Compact => fill_attributes::<CompactRec>(source, &mut octree)?,
        AttributeMode::Compact6 => fill_attributes::<Compact6Rec>(source, &mut octree)?,
    }
    octree.pos_free();
    octree.tree.build_options =
        serde_json::to_string(options).map_err(|e| BuildError::Limit(e.to_string()))?;
    Ok(octree.tree)
}
