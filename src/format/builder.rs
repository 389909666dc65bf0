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
    AttributeMode, BlockRange, BuildError, CompactAttributes, Cube, Octree, OctreeStats, VoxelSource,
    MAX_DEPTH,
};
use crate::constants::{
    ATTACH_SLOT_ATTRIB, ATTACH_TYPE_CONTOUR, ATTACH_TYPE_PALETTE, ATTACH_TYPE_VOID, DESC_CONTOUR_PTR_SHIFT,
    PAGE_DWORDS,
};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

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
    }
    octree.pos_free();
    octree.tree.build_options =
        serde_json::to_string(options).map_err(|e| BuildError::Limit(e.to_string()))?;
    Ok(octree.tree)
}

// ---------------------------------------------------------------------------------------
// Pass 1: topology

/// Internal nodes of one level, in Morton order (struct of arrays to avoid padding).
#[derive(Default)]
struct Level {
    valid: Vec<u8>,
    non_leaf: Vec<u8>,
    /// Children with a contour word (the descriptor's contourMask).
    contour: Vec<u8>,
    /// Index of the first internal child in the level below (0 when there is none).
    first: Vec<u32>,
    /// Number of internal descendants (saturating).
    desc: Vec<u32>,
}

struct Topology {
    depth: u32,
    /// Levels 0 (root) ..= depth − 1.
    levels: Vec<Level>,
    leaves: u64,
    contours: u64,
}

/// No internal child yet.
const NO_FIRST: u32 = u32::MAX;

/// The bottom-up fold shared by both passes: one open node per level.
#[derive(Clone, Copy)]
struct Open<R> {
    code: u64,
    valid: u8,
    non_leaf: u8,
    contour_mask: u8,
    count: u8,
    /// Opened by an internal [`SourceNode`] before any child arrived.
    header: bool,
    /// The node's own contour (from its header), passed to its parent on closing.
    own_contour: Option<u32>,
    first: u32,
    desc: u32,
    recs: [R; 8],
    /// Contour words of the children with one, in child order.
    contours: [u32; 8],
}

impl<R: Copy + Default> Open<R> {
    fn empty() -> Self {
        Self {
            code: 0,
            valid: 0,
            non_leaf: 0,
            contour_mask: 0,
            count: 0,
            header: false,
            own_contour: None,
            first: NO_FIRST,
            desc: 0,
            recs: [R::default(); 8],
            contours: [0; 8],
        }
    }
    fn is_open(&self) -> bool {
        self.count > 0 || self.header
    }
    /// The contour words of the children, in child order.
    fn contour_words(&self) -> &[u32] {
        &self.contours[..self.contour_mask.count_ones() as usize]
    }
}

/// One child as the fold adds it to its parent.
#[derive(Clone, Copy)]
struct Child<R> {
    /// Level of the child and its Morton code at that level.
    level: usize,
    code: u64,
    rec: R,
    /// Internal descendants of the child, itself included (0 for a leaf).
    desc: u32,
    /// Index of an internal child within its level.
    index: u32,
    internal: bool,
    contour: Option<u32>,
}

/// What happens when a node closes, per pass.
trait Fold {
    type Rec: Copy + Default;
    /// Node at level `p` closes; returns the record it passes to its parent and its
    /// index within its level.
    fn close(&mut self, p: usize, o: &Open<Self::Rec>) -> Result<(Self::Rec, u32), BuildError>;
}

struct Folder<F: Fold> {
    fold: F,
    open: Vec<Open<F::Rec>>,
}

impl<F: Fold> Folder<F> {
    fn new(fold: F, depth: usize) -> Self {
        Self { fold, open: vec![Open::empty(); depth] }
    }

    /// Feed one source node: close the open nodes of earlier subtrees at its level and
    /// below, then open it (internal) or add it to its parent (leaf).
    fn node(&mut self, n: &SourceNode, rec: F::Rec) -> Result<(), BuildError> {
        let level = n.level as usize;
        self.close_from(level)?;
        match n.leaf {
            Some(_) => self.push_child(Child {
                level,
                code: n.code,
                rec,
                desc: 0,
                index: 0,
                internal: false,
                contour: n.contour,
            }),
            None => {
                // Internal: its children arrive next and find it open at its level.
                let o = &mut self.open[level];
                o.code = n.code;
                o.header = true;
                o.own_contour = n.contour;
                Ok(())
            }
        }
    }

    /// Add a child to its parent at `level − 1`, closing the previous parent when the
    /// code changes.
    fn push_child(&mut self, ch: Child<F::Rec>) -> Result<(), BuildError> {
        let p = ch.level - 1;
        let pcode = ch.code >> 3;
        if self.open[p].is_open() && self.open[p].code != pcode {
            self.close(p)?;
        }
        let o = &mut self.open[p];
        o.code = pcode;
        let bit = 1u8 << (ch.code & 7);
        if o.valid & bit != 0 {
            return Err(BuildError::Source(format!(
                "voxel {:#x} at level {} is given twice (a node lies inside a leaf)",
                ch.code, ch.level
            )));
        }
        o.valid |= bit;
        if ch.internal {
            o.non_leaf |= bit;
            if o.first == NO_FIRST {
                o.first = ch.index;
            }
        }
        if let Some(w) = ch.contour {
            o.contours[o.contour_mask.count_ones() as usize] = w;
            o.contour_mask |= bit;
        }
        o.recs[o.count as usize] = ch.rec;
        o.count += 1;
        o.desc = o.desc.saturating_add(ch.desc);
        Ok(())
    }

    fn close(&mut self, p: usize) -> Result<(), BuildError> {
        let o = std::mem::replace(&mut self.open[p], Open::empty());
        if o.count == 0 {
            return Err(BuildError::Source(format!(
                "internal node {:#x} at level {p} has no descendant leaf",
                o.code
            )));
        }
        let (rec, index) = self.fold.close(p, &o)?;
        if p > 0 {
            self.push_child(Child {
                level: p,
                code: o.code,
                rec,
                desc: o.desc.saturating_add(1),
                index,
                internal: true,
                contour: o.own_contour,
            })?;
        }
        Ok(())
    }

    /// Close the open nodes at levels `from` and deeper, deepest first.
    fn close_from(&mut self, from: usize) -> Result<(), BuildError> {
        for p in (from..self.open.len()).rev() {
            if self.open[p].is_open() {
                self.close(p)?;
            }
        }
        Ok(())
    }

    /// Close every open node, deepest first.
    fn finish(&mut self) -> Result<(), BuildError> {
        self.close_from(0)
    }
}

/// Counts of a source pass.
#[derive(Clone, Copy, Default, PartialEq)]
struct Streamed {
    leaves: u64,
    contours: u64,
}

/// Streams the source's nodes with the order and range checks of both passes. Nodes are
/// ordered by `(code << 3·(depth − level), level)`; an internal node at full depth is
/// rejected.
fn stream(
    source: &dyn VoxelSource,
    depth: u32,
    f: &mut dyn FnMut(&SourceNode) -> Result<(), BuildError>,
) -> Result<Streamed, BuildError> {
    let mut prev: Option<(u64, u32)> = None;
    let mut counts = Streamed::default();
    source.visit_nodes(&mut |n: SourceNode| {
        if n.level == 0 || n.level > depth || (n.leaf.is_none() && n.level == depth) {
            return Err(BuildError::Source(format!(
                "node {:#x} at level {} of a depth-{depth} source ({})",
                n.code,
                n.level,
                if n.leaf.is_some() { "leaf" } else { "internal" }
            )));
        }
        if n.code >> (3 * n.level) != 0 {
            return Err(BuildError::OutOfRange(n.code, n.level));
        }
        let key = (n.code << (3 * (depth - n.level)), n.level);
        if let Some(p) = prev {
            if key <= p {
                if key.1 == p.1 {
                    return Err(BuildError::Unsorted(
                        key.0 >> (3 * (depth - n.level)),
                        p.0 >> (3 * (depth - p.1)),
                    ));
                }
                return Err(BuildError::Source(format!(
                    "node {:#x} at level {} comes after node {:#x} at level {}: not in pre-order",
                    n.code,
                    n.level,
                    p.0 >> (3 * (depth - p.1)),
                    p.1
                )));
            }
        }
        prev = Some(key);
        if n.leaf.is_some() {
            counts.leaves += 1;
        }
        if n.contour.is_some() {
            counts.contours += 1;
        }
        f(&n)
    })?;
    Ok(counts)
}

struct TopoFold {
    levels: Vec<Level>,
}

impl Fold for TopoFold {
    type Rec = ();
    fn close(&mut self, p: usize, o: &Open<()>) -> Result<((), u32), BuildError> {
        let lvl = &mut self.levels[p];
        let index = u32::try_from(lvl.valid.len())
            .map_err(|_| BuildError::Limit(format!("more than 2^32 nodes at level {p}")))?;
        lvl.valid.push(o.valid);
        lvl.non_leaf.push(o.non_leaf);
        lvl.contour.push(o.contour_mask);
        lvl.first.push(if o.first == NO_FIRST { 0 } else { o.first });
        lvl.desc.push(o.desc);
        Ok(((), index))
    }
}

fn gather_topology(source: &dyn VoxelSource, depth: u32) -> Result<Topology, BuildError> {
    let d = depth as usize;
    let mut folder = Folder::new(TopoFold { levels: (0..d).map(|_| Level::default()).collect() }, d);
    let counts = stream(source, depth, &mut |n| folder.node(n, ()))?;
    if counts.leaves == 0 {
        return Err(BuildError::Empty);
    }
    folder.finish()?;
    Ok(Topology { depth, levels: folder.fold.levels, leaves: counts.leaves, contours: counts.contours })
}

// ---------------------------------------------------------------------------------------
// Pass 2: layout

/// Where a group's parent descriptor lives, so that its pointer can be patched.
#[derive(Clone, Copy)]
struct ParentRef {
    block: u32,
    /// Block-relative dword of the descriptor.
    n: u32,
    /// Block-relative dword of its reserved far slot.
    slot: Option<u32>,
}

/// A sibling group waiting to be placed: members `first..first + num` of `level`.
#[derive(Clone, Copy)]
struct Item {
    level: u32,
    first: u32,
    num: u32,
    parent: Option<ParentRef>,
    /// Part of a subtree already accounted for in the block budget: no decisions.
    whole: bool,
}

/// The node area of one block, before assembly.
#[derive(Default)]
struct Area {
    /// Absolute dword where the block starts in the output.
    start: u32,
    node: Vec<u32>,
    /// One bit per qword slot: a descriptor starts there.
    is_desc: Vec<u64>,
    /// Palette value dwords (2 per valid child of every descriptor).
    values: u64,
    /// Contour words (one per contourMask bit of every descriptor).
    contours: u64,
}

impl Area {
    fn mark(&mut self, q: u32) {
        let (w, b) = (q as usize / 64, q % 64);
        if self.is_desc.len() <= w {
            self.is_desc.resize(w + 1, 0);
        }
        self.is_desc[w] |= 1 << b;
    }
    fn is_desc(&self, q: u32) -> bool {
        self.is_desc.get(q as usize / 64).is_some_and(|w| (w >> (q % 64)) & 1 != 0)
    }
}

struct Layout {
    depth: u32,
    areas: Vec<Area>,
    /// Output length in dwords.
    total: u64,
    /// Absolute descriptor index of every node, per level.
    pos: Vec<Vec<u32>>,
    stats: OctreeStats,
    palette: bool,
    contours: bool,
}

struct Writer<'a> {
    topo: &'a Topology,
    budget: u32,
    palette: bool,
    areas: Vec<Area>,
    cur: Area,
    /// Next free dword of the current block's node area.
    o: u32,
    /// Output length so far (all finished blocks).
    total: u64,
    pos: Vec<Vec<u32>>,
    stats: OctreeStats,
}

/// Soft size estimate of a subtree with `desc` internal descendants (dwords).
fn soft_estimate(desc: u32) -> u64 {
    2 * desc as u64 + desc as u64 / 16 + 2
}

/// Strict upper bound of the node area a subtree with `desc` internal descendants can
/// take in one block (see the module comment).
fn strict_bound(desc: u32) -> u64 {
    10 * desc as u64
}

fn limit(what: &str) -> BuildError {
    BuildError::Limit(format!("{what} exceeds the 32-bit dword range"))
}

impl Writer<'_> {
    fn cur_block(&self) -> u32 {
        self.areas.len() as u32
    }

    /// Place one sibling group; appends the child groups of its members, in member
    /// order, with whether each stays in this block.
    fn place(&mut self, it: Item, out: &mut Vec<(Item, bool)>) -> Result<(), BuildError> {
        let topo = self.topo;
        let lvl = &topo.levels[it.level as usize];
        let num = it.num as usize;
        let first = it.first as usize;

        // Decide which members keep their subtree here, and which need a far slot
        // (members whose children are all leaves need neither).
        let mut stays = [true; 8];
        let mut reserve = [false; 8];
        {
            let mut used = self.o as u64 + 2 * num as u64 + 2;
            let mut prefix = 0u64;
            for k in 0..num {
                if lvl.non_leaf[first + k] == 0 {
                    continue;
                }
                let desc = lvl.desc[first + k];
                let soft = soft_estimate(desc);
                stays[k] = it.whole || used + soft <= self.budget as u64;
                if stays[k] {
                    used += soft;
                    reserve[k] = 66 + prefix > 0xFFFE;
                    prefix += strict_bound(desc);
                } else {
                    reserve[k] = true;
                }
            }
        }
        let k_res = reserve[..num].iter().filter(|&&r| r).count() as u32;
        let n_dwords = 2 * it.num + 2 * k_res;
        let (start, next) = place_group(self.o, n_dwords, NODE_ALIGN);
        let header = start & !(PAGE_DWORDS - 1);
        let skipped = start - self.o - if header >= self.o { NODE_ALIGN } else { 0 };
        self.stats.padding_dwords += skipped as u64;
        self.o = next;
        if self.cur.node.len() < next as usize {
            self.cur.node.resize(next as usize, 0);
        }
        if let Some(pr) = it.parent {
            self.patch_parent(pr, start)?;
        }

        let mut slot = start + 2 * it.num;
        for k in 0..num {
            let j = first + k;
            let (valid, non_leaf, contour) = (lvl.valid[j], lvl.non_leaf[j], lvl.contour[j]);
            let pos = start + 2 * k as u32;
            self.cur.node[pos as usize] = encode_x(0, valid, non_leaf);
            // y holds the contourMask now; assembly adds the contour pointer.
            self.cur.node[pos as usize + 1] = contour as u32;
            self.cur.mark(pos / 2);
            self.cur.values += 2 * valid.count_ones() as u64;
            self.cur.contours += contour.count_ones() as u64;
            let abs = self.cur.start as u64 + pos as u64;
            self.pos[it.level as usize][j] = u32::try_from(abs).map_err(|_| limit("the octree"))?;
            self.stats.nodes += 1;
            if non_leaf != 0 {
                let my_slot = reserve[k].then(|| {
                    slot += 2;
                    slot - 2
                });
                let child = Item {
                    level: it.level + 1,
                    first: lvl.first[j],
                    num: non_leaf.count_ones(),
                    parent: Some(ParentRef { block: self.cur_block(), n: pos, slot: my_slot }),
                    whole: stays[k],
                };
                out.push((child, stays[k]));
            }
        }
        Ok(())
    }

    fn patch_parent(&mut self, pr: ParentRef, start: u32) -> Result<(), BuildError> {
        if pr.block == self.cur_block() {
            let dist = start as i64 - pr.n as i64;
            match pointer_kind(dist) {
                PointerKind::Near(q) => {
                    self.cur.node[pr.n as usize] |= q << 17;
                    if pr.slot.is_some() {
                        self.stats.far_slots_unused += 1;
                    }
                }
                PointerKind::Far => {
                    let f = pr.slot.ok_or_else(|| {
                        BuildError::Limit(format!(
                            "internal: near pointer of {dist} dwords without a far slot"
                        ))
                    })?;
                    self.cur.node[f as usize] = (dist / 2) as u32;
                    self.cur.node[pr.n as usize] |= ((f - pr.n) | 1) << 16;
                    self.stats.far_pointers += 1;
                }
            }
        } else {
            // Always far across blocks, so that blocks stay relocatable. The value is
            // relative to the referencing descriptor (§3.3 rule 4).
            let f = pr.slot.ok_or_else(|| {
                BuildError::Limit("internal: cross-block pointer without a far slot".into())
            })?;
            let parent = &mut self.areas[pr.block as usize];
            let n_abs = parent.start as i64 + pr.n as i64;
            let target = self.cur.start as i64 + start as i64;
            let qwords = (target - n_abs) / 2;
            let far = i32::try_from(qwords)
                .map_err(|_| BuildError::Limit(format!("far pointer of {qwords} qwords exceeds 32 bits")))?;
            parent.node[f as usize] = far as u32;
            parent.node[pr.n as usize] |= ((f - pr.n) | 1) << 16;
            self.stats.far_pointers += 1;
        }
        Ok(())
    }

    /// Close the current block's node area and work out the block's length.
    fn finish_block(&mut self) -> Result<(), BuildError> {
        let bio = round_up(self.o, NODE_ALIGN);
        let mut area = std::mem::take(&mut self.cur);
        area.node.resize(bio as usize, 0);
        write_page_headers(&mut area.node, bio);
        self.stats.pages += bio.div_ceil(PAGE_DWORDS) as u64;
        self.stats.topology_bytes += 4 * bio as u64;
        let attr = if self.palette { round_up_u64(bio as u64 / 2 + area.values, 2) } else { 0 };
        self.stats.attribute_bytes += 4 * attr;
        self.stats.contours += area.contours;
        self.stats.contour_bytes += 4 * area.contours;
        let len = bio as u64 + ATTACH_DATA_OFS as u64 + round_up_u64(area.contours, 2) + attr;
        self.total = area.start as u64 + len;
        self.areas.push(area);
        let next = round_up_u64(self.total, PAGE_DWORDS as u64);
        self.cur.start = u32::try_from(next).map_err(|_| limit("the octree"))?;
        self.o = 0;
        Ok(())
    }
}

fn round_up_u64(v: u64, a: u64) -> u64 {
    v.div_ceil(a) * a
}

fn layout(topo: Topology, budget: u32, palette: bool) -> Result<Layout, BuildError> {
    let pos = topo.levels.iter().map(|l| vec![0u32; l.valid.len()]).collect();
    let contours = topo.contours > 0;
    let mut w = Writer {
        topo: &topo,
        budget,
        palette,
        areas: Vec::new(),
        cur: Area::default(),
        o: 0,
        total: 0,
        pos,
        stats: OctreeStats { leaves: topo.leaves, ..Default::default() },
    };
    let root = Item { level: 0, first: 0, num: 1, parent: None, whole: false };
    let mut queue: VecDeque<Item> = VecDeque::from([root]);
    let mut stack: Vec<Item> = Vec::new();
    let mut children: Vec<(Item, bool)> = Vec::with_capacity(8);
    while let Some(item) = queue.pop_front() {
        stack.push(item);
        loop {
            while let Some(it) = stack.pop() {
                children.clear();
                w.place(it, &mut children)?;
                for &(child, stays) in children.iter().rev() {
                    if stays {
                        stack.push(child);
                    } else {
                        queue.push_back(child);
                    }
                }
            }
            // Pending groups join this block while they fit.
            match queue.front() {
                Some(f) if w.o as u64 + 2 * f.num as u64 + 2 <= w.budget as u64 => {
                    stack.extend(queue.pop_front());
                }
                _ => break,
            }
        }
        w.finish_block()?;
    }
    w.stats.blocks = w.areas.len() as u64;
    Ok(Layout {
        depth: topo.depth,
        areas: w.areas,
        total: w.total,
        pos: w.pos,
        stats: w.stats,
        palette,
        contours,
    })
}

// ---------------------------------------------------------------------------------------
// Pass 3: assembly

/// The octree being filled, with the per-node descriptor indices of the layout.
struct Building {
    tree: Octree,
    pos: Vec<Vec<u32>>,
}

impl Building {
    fn pos_free(&mut self) {
        self.pos = Vec::new();
    }
}

fn assemble(laid: Layout, options: &BuildOptions) -> Result<Building, BuildError> {
    let total = usize::try_from(laid.total).map_err(|_| limit("the octree"))?;
    let mut words = vec![0u32; total];
    let mut blocks = Vec::with_capacity(laid.areas.len());
    let mut base = if laid.palette { Vec::new() } else { vec![u32::MAX; total.div_ceil(2)] };
    let mut records = 0u64;
    for area in laid.areas {
        let s = area.start as usize;
        let bio = area.node.len();
        words[s..s + bio].copy_from_slice(&area.node);
        let bi = s + bio;
        words[bi..bi + 4].copy_from_slice(&block_info_words(bio as u32));
        let q = bio as u64 / 2;
        // Slot 0: contour words (§4.5), then slot 1: attributes; slot 2 (AO) is void.
        let cdata = ATTACH_DATA_OFS;
        let clen = round_up_u64(area.contours, 2) as u32;
        let data = cdata + clen;
        let attr_len = if laid.palette { round_up_u64(q + area.values, 2) as u32 } else { 0 };
        let attr_kind = if laid.palette { ATTACH_TYPE_PALETTE } else { ATTACH_TYPE_VOID };
        let contour_kind = if laid.contours { ATTACH_TYPE_CONTOUR } else { ATTACH_TYPE_VOID };
        let infos = [contour_kind, cdata, attr_kind, data, ATTACH_TYPE_VOID, data + attr_len];
        words[bi + 4..bi + 10].copy_from_slice(&infos);
        let ad = bi + data as usize;
        // Values follow the PaletteNodes, and contour words follow each other, in address
        // order of their descriptors.
        let mut voff = q;
        let mut coff = bio as u64 + cdata as u64;
        for slot in 0..q as u32 {
            if !area.is_desc(slot) {
                continue;
            }
            let valid = (area.node[2 * slot as usize] >> 8) as u8;
            let cmask = area.node[2 * slot as usize + 1] as u8;
            if cmask != 0 {
                let rel = coff - 2 * slot as u64;
                if rel > 0xFF_FFFF {
                    return Err(BuildError::Limit(format!(
                        "contour pointer {rel} exceeds 24 bits; use a smaller block_dwords"
                    )));
                }
                words[s + 2 * slot as usize + 1] = (rel as u32) << DESC_CONTOUR_PTR_SHIFT | cmask as u32;
                coff += cmask.count_ones() as u64;
            }
            if laid.palette {
                if voff > MAX_PALETTE_PTR as u64 {
                    return Err(BuildError::Limit(format!(
                        "palette pointer {voff} exceeds 24 bits; use a smaller block_dwords"
                    )));
                }
                words[ad + slot as usize] = encode_palette_node(voff as u32, valid);
                voff += 2 * valid.count_ones() as u64;
            } else {
                base[s / 2 + slot as usize] =
                    u32::try_from(records).map_err(|_| limit("the record index"))?;
                records += valid.count_ones() as u64;
            }
        }
        let len = (bio + data as usize + attr_len as usize) as u32;
        debug_assert_eq!(coff, bio as u64 + cdata as u64 + area.contours);
        blocks.push(BlockRange { start: area.start, len });
    }
    let mut stats = laid.stats;
    let compact = if laid.palette {
        None
    } else {
        stats.attribute_bytes = 4 * base.len() as u64 + 5 * records;
        Some(CompactAttributes { base, records: vec![[0u8; 5]; records as usize] })
    };
    let root = blocks[0].start + NODE_ALIGN;
    let tree = Octree {
        words,
        blocks,
        root,
        depth: laid.depth,
        cube: options.cube,
        attributes: options.attributes,
        compact,
        has_contours: laid.contours,
        stats,
        source: options.source_name.clone(),
        build_options: String::new(),
    };
    Ok(Building { tree, pos: laid.pos })
}

// ---------------------------------------------------------------------------------------
// Pass 4: attributes

/// What the builder keeps per voxel while folding, and how it is written.
trait Record: Copy + Default {
    fn from_source(a: &Attributes) -> Self;
    /// The LOD value of an internal voxel from its children's stored values.
    fn filter(children: &[Self]) -> Self;
    /// Write the values of the children of the descriptor at dword `n`.
    fn write(children: &[Self], tree: &mut Octree, n: u32) -> Result<(), BuildError>;
}

#[derive(Clone, Copy, Default)]
struct PaletteRec {
    colour: u32,
    normal: u32,
}

impl Record for PaletteRec {
    fn from_source(a: &Attributes) -> Self {
        let (colour, normal) = palette_value(a);
        Self { colour, normal }
    }
    fn filter(children: &[Self]) -> Self {
        let mut vals = [(0u32, 0u32); 8];
        for (v, c) in vals.iter_mut().zip(children) {
            *v = (c.colour, c.normal);
        }
        let (colour, normal) = filter_palette(&vals[..children.len()]);
        Self { colour, normal }
    }
    fn write(children: &[Self], tree: &mut Octree, n: u32) -> Result<(), BuildError> {
        // The same chain as the GPU fetch (§4.6): page header → BlockInfo → PaletteNode.
        let ch = chain(&tree.words, n, ATTACH_SLOT_ATTRIB)
            .map_err(|e| BuildError::Limit(format!("internal: {e}")))?;
        let pn = tree.words[(ch.data + ch.q) as usize];
        let v = (ch.data + (pn >> 8)) as usize;
        for (k, c) in children.iter().enumerate() {
            tree.words[v + 2 * k] = c.colour;
            tree.words[v + 2 * k + 1] = c.normal;
        }
        Ok(())
    }
}

#[derive(Clone, Copy, Default)]
struct CompactRec([u8; 5]);

impl Record for CompactRec {
    fn from_source(a: &Attributes) -> Self {
        Self(encode_compact(a))
    }
    fn filter(children: &[Self]) -> Self {
        let mut recs = [[0u8; 5]; 8];
        for (r, c) in recs.iter_mut().zip(children) {
            *r = c.0;
        }
        Self(filter_compact(&recs[..children.len()]))
    }
    fn write(children: &[Self], tree: &mut Octree, n: u32) -> Result<(), BuildError> {
        let ca =
            tree.compact.as_mut().ok_or_else(|| BuildError::Limit("internal: no compact arrays".into()))?;
        let b = ca.base[n as usize / 2] as usize;
        for (k, c) in children.iter().enumerate() {
            ca.records[b + k] = c.0;
        }
        Ok(())
    }
}

fn changed() -> BuildError {
    BuildError::Source("the voxel source yielded different voxels on the second pass".into())
}

struct AttrFold<'a, R> {
    b: &'a mut Building,
    next: Vec<u32>,
    _rec: std::marker::PhantomData<R>,
}

impl<R: Record> Fold for AttrFold<'_, R> {
    type Rec = R;
    fn close(&mut self, p: usize, o: &Open<R>) -> Result<(R, u32), BuildError> {
        let index = self.next[p];
        self.next[p] += 1;
        let n = *self.b.pos[p].get(index as usize).ok_or_else(changed)?;
        let words = &mut self.b.tree.words;
        let (x, y) = (words[n as usize], words[n as usize + 1]);
        if (x >> 8) as u8 != o.valid || x as u8 != o.non_leaf || y as u8 != o.contour_mask {
            return Err(changed());
        }
        // The contour words of the children, where the descriptor's y points (§2.3).
        let c0 = n as usize + (y >> DESC_CONTOUR_PTR_SHIFT) as usize;
        let cw = o.contour_words();
        words[c0..c0 + cw.len()].copy_from_slice(cw);
        let children = &o.recs[..o.count as usize];
        R::write(children, &mut self.b.tree, n)?;
        Ok((R::filter(children), index))
    }
}

fn fill_attributes<R: Record>(source: &dyn VoxelSource, b: &mut Building) -> Result<(), BuildError> {
    let depth = b.tree.depth;
    let d = depth as usize;
    let fold: AttrFold<R> = AttrFold { b, next: vec![0; d], _rec: std::marker::PhantomData };
    let mut folder = Folder::new(fold, d);
    let counts = stream(source, depth, &mut |n| {
        let rec = n.leaf.as_ref().map(R::from_source).unwrap_or_default();
        folder.node(n, rec)
    })?;
    folder.finish()?;
    let fold = folder.fold;
    if counts.leaves != fold.b.tree.stats.leaves
        || counts.contours != fold.b.tree.stats.contours
        || fold.next.iter().zip(&fold.b.pos).any(|(&n, p)| n as usize != p.len())
    {
        return Err(changed());
    }
    Ok(())
}
