//! Bottom-up builder: Morton-ordered voxel source → ESVO blocks (spec §2–§5).
//!
//! # Phases
//!
//! 1. **Gather** (streaming, bottom-up): the sorted leaf stream is folded level by level
//!    with one open node per level. Closing a node appends it to its level's arrays
//!    (valid mask, index of its first child in the level below, number of internal
//!    descendants, filtered attributes) and feeds it to its parent. Children of a node are
//!    therefore contiguous in the level below, in child order.
//! 2. **Layout + write**: sibling groups are placed with the page padding rule (§4.4) into
//!    blocks, descriptors written, pointers patched when the child group is placed, and
//!    attribute values appended. Each block is finalised (page headers, BlockInfo, three
//!    AttachInfos, attachment data) and appended to the output as soon as it is full.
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
//! A block is filled from a FIFO of pending groups. The members of a group taken from the
//! FIFO each keep their whole subtree in the current block if its estimated size
//! (`2·desc + desc/16 + 2` dwords) still fits `block_dwords`; otherwise their child group
//! is queued (and reached through a far pointer). Subtrees kept whole are laid out
//! without further checks. When the block's work runs out, the next pending group joins
//! the same block if it fits, else a new block starts. `block_dwords` therefore bounds the
//! node area of a block approximately (estimates are not strict); palette data comes on
//! top. The 24-bit palette pointer limit is checked exactly (`BuildError::Limit`).
//!
//! # Memory
//!
//! Peak = output + working set, where the working set is
//! - per leaf: its attribute record (8 bytes palette, 5 bytes compact);
//! - per internal node: 1 (valid) + 4 (first child) + 4 (descendants) + 8/5 (record)
//!   = 17 bytes palette, 14 bytes compact;
//! - O(depth) open nodes and a FIFO/stack of pending groups (at most a few per block and
//!   per level);
//! - the node area and palette data of the one block being written (≤ ~10·block_dwords
//!   dwords).
//!
//! The output itself (palette mode) is ~8 bytes per leaf value plus ~20 bytes per
//! internal node (descriptor, its value in the parent, PaletteNode). The output vector is
//! reserved once from an estimate, so it normally does not reallocate.

use super::attrib::{
    decode_compact, encode_compact, encode_palette_node, filter_attributes, palette_attributes,
    palette_value, MAX_PALETTE_PTR,
};
use super::block::{
    block_info_words, place_group, round_up, write_page_headers, ATTACH_DATA_OFS, NODE_ALIGN,
};
use super::descriptor::{encode_x, pointer_kind, PointerKind};
use super::voxel::{Attributes, LeafVoxel};
use super::{
    AttributeMode, BlockRange, BuildError, CompactAttributes, Cube, Octree, OctreeStats, VoxelSource,
    MAX_DEPTH,
};
use crate::constants::{ATTACH_TYPE_PALETTE, ATTACH_TYPE_VOID, PAGE_DWORDS};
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

/// Build an octree from a Morton-ordered voxel source.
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
    let mut octree = match options.attributes {
        AttributeMode::Palette => {
            let tree = gather::<PaletteRec>(source, depth)?;
            layout(tree, options)?
        }
        AttributeMode::Compact => {
            let tree = gather::<CompactRec>(source, depth)?;
            layout(tree, options)?
        }
    };
    octree.depth = depth;
    octree.cube = options.cube;
    octree.attributes = options.attributes;
    octree.source = options.source_name.clone();
    octree.build_options = serde_json::to_string(options).map_err(|e| BuildError::Limit(e.to_string()))?;
    Ok(octree)
}

// ---------------------------------------------------------------------------------------
// Attribute records held while building

/// What the builder keeps per voxel, and how it is written.
trait Record: Copy + Default {
    fn from_source(a: &Attributes) -> Self;
    /// The LOD value of an internal voxel from its children's stored values.
    fn filter(children: &[Self]) -> Self;
    /// Append the values of one node's children to the block (palette) or the global
    /// records (compact).
    fn emit(children: &[Self], out: &mut AttrOut);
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
        let mut attrs = [Attributes::default(); 8];
        for (a, c) in attrs.iter_mut().zip(children) {
            *a = palette_attributes(c.colour, c.normal);
        }
        Self::from_source(&filter_attributes(&attrs[..children.len()]))
    }
    fn emit(children: &[Self], out: &mut AttrOut) {
        for c in children {
            out.values.push(c.colour);
            out.values.push(c.normal);
        }
    }
}

#[derive(Clone, Copy, Default)]
struct CompactRec([u8; 5]);

impl Record for CompactRec {
    fn from_source(a: &Attributes) -> Self {
        Self(encode_compact(a))
    }
    fn filter(children: &[Self]) -> Self {
        let mut attrs = [Attributes::default(); 8];
        for (a, c) in attrs.iter_mut().zip(children) {
            *a = decode_compact(c.0);
        }
        Self::from_source(&filter_attributes(&attrs[..children.len()]))
    }
    fn emit(children: &[Self], out: &mut AttrOut) {
        out.records.extend(children.iter().map(|c| c.0));
    }
}

// ---------------------------------------------------------------------------------------
// Phase 1: gather

/// Internal nodes of one level, in Morton order (struct of arrays to avoid padding).
#[derive(Default)]
struct Level<R> {
    valid: Vec<u8>,
    /// Index of the first child in the level below (or in the leaves).
    first: Vec<u32>,
    /// Number of internal descendants (saturating).
    desc: Vec<u32>,
    rec: Vec<R>,
}

struct Tree<R> {
    depth: u32,
    /// Levels 0 (root) ..= depth − 1.
    levels: Vec<Level<R>>,
    leaves: Vec<R>,
}

#[derive(Clone, Copy)]
struct Open<R> {
    code: u64,
    valid: u8,
    count: u8,
    first: u32,
    desc: u32,
    recs: [R; 8],
}

struct Gatherer<R> {
    levels: Vec<Level<R>>,
    /// One open node per level; `count == 0` means none is open.
    open: Vec<Open<R>>,
}

impl<R: Record> Open<R> {
    fn empty() -> Self {
        Self { code: 0, valid: 0, count: 0, first: 0, desc: 0, recs: [R::default(); 8] }
    }
}

impl<R: Record> Gatherer<R> {
    /// Add a child (at level `level`, code `code`, index `index` in its level) to its
    /// parent at `level − 1`, closing the previous parent when the code changes.
    fn push_child(&mut self, level: usize, code: u64, rec: R, desc: u32, index: u32) {
        let p = level - 1;
        let pcode = code >> 3;
        if self.open[p].count > 0 && self.open[p].code != pcode {
            let o = std::mem::replace(&mut self.open[p], Open::empty());
            self.close(p, o);
        }
        let o = &mut self.open[p];
        if o.count == 0 {
            o.code = pcode;
            o.first = index;
            o.valid = 0;
            o.desc = 0;
        }
        o.valid |= 1 << (code & 7);
        o.recs[o.count as usize] = rec;
        o.count += 1;
        o.desc = o.desc.saturating_add(desc);
    }

    fn close(&mut self, p: usize, o: Open<R>) {
        let rec = R::filter(&o.recs[..o.count as usize]);
        let lvl = &mut self.levels[p];
        let index = lvl.valid.len() as u32;
        lvl.valid.push(o.valid);
        lvl.first.push(o.first);
        lvl.desc.push(o.desc);
        lvl.rec.push(rec);
        if p > 0 {
            self.push_child(p, o.code, rec, o.desc.saturating_add(1), index);
        }
    }
}

fn gather<R: Record>(source: &dyn VoxelSource, depth: u32) -> Result<Tree<R>, BuildError> {
    let d = depth as usize;
    let mut g: Gatherer<R> =
        Gatherer { levels: (0..d).map(|_| Level::default()).collect(), open: vec![Open::empty(); d] };
    let mut leaves: Vec<R> = Vec::new();
    let limit = 1u64 << (3 * depth);
    let mut prev: Option<u64> = None;
    source.visit(&mut |v: LeafVoxel| {
        if let Some(p) = prev {
            if v.morton <= p {
                return Err(BuildError::Unsorted(v.morton, p));
            }
        }
        if v.morton >= limit {
            return Err(BuildError::OutOfRange(v.morton, depth));
        }
        prev = Some(v.morton);
        let index = u32::try_from(leaves.len())
            .map_err(|_| BuildError::Limit("more than 2^32 leaf voxels".into()))?;
        let rec = R::from_source(&v.attr);
        leaves.push(rec);
        g.push_child(d, v.morton, rec, 0, index);
        Ok(())
    })?;
    if leaves.is_empty() {
        return Err(BuildError::Empty);
    }
    for p in (0..d).rev() {
        if g.open[p].count > 0 {
            let o = std::mem::replace(&mut g.open[p], Open::empty());
            g.close(p, o);
        }
    }
    Ok(Tree { depth, levels: g.levels, leaves })
}

// ---------------------------------------------------------------------------------------
// Phase 2: layout and write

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

/// Attribute output: the current block's palette values, or the global compact records.
#[derive(Default)]
struct AttrOut {
    values: Vec<u32>,
    records: Vec<[u8; 5]>,
}

struct Writer<'a, R> {
    tree: &'a Tree<R>,
    budget: u32,
    palette: bool,
    words: Vec<u32>,
    blocks: Vec<BlockRange>,
    /// Current block: node area, per-qword-slot value offset (palette) or record base
    /// (compact), `u32::MAX` where no descriptor is.
    node: Vec<u32>,
    slot_attr: Vec<u32>,
    o: u32,
    attr: AttrOut,
    /// Compact mode: (global qword slot, record base) of every descriptor.
    compact_base: Vec<(u32, u32)>,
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

impl<R: Record> Writer<'_, R> {
    fn cur_block(&self) -> u32 {
        self.blocks.len() as u32
    }

    /// Dword where the block being written will start in `words`.
    fn cur_block_start(&self) -> u32 {
        round_up(self.words.len() as u32, PAGE_DWORDS)
    }

    /// Place one sibling group; returns the child groups of its members, in member order,
    /// with whether each stays in this block.
    fn place(&mut self, it: Item, out: &mut Vec<(Item, bool)>) -> Result<(), BuildError> {
        let tree = self.tree;
        let d = tree.depth;
        let lvl = &tree.levels[it.level as usize];
        let leaf_parents = it.level + 1 == d;
        let num = it.num as usize;
        let first = it.first as usize;

        // Decide which members keep their subtree here, and which need a far slot.
        let mut stays = [true; 8];
        let mut reserve = [false; 8];
        if !leaf_parents {
            let mut used = self.o as u64 + 2 * num as u64 + 2;
            let mut prefix = 0u64;
            for k in 0..num {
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
        if self.node.len() < next as usize {
            self.node.resize(next as usize, 0);
            self.slot_attr.resize(next as usize / 2, u32::MAX);
        }

        // Patch the parent's pointer now that the group has an address.
        if let Some(pr) = it.parent {
            self.patch_parent(pr, start)?;
        }

        let mut slot = start + 2 * it.num;
        for k in 0..num {
            let j = first + k;
            let valid = lvl.valid[j];
            let non_leaf = if leaf_parents { 0 } else { valid };
            let pos = start + 2 * k as u32;
            self.node[pos as usize] = encode_x(0, valid, non_leaf);
            self.node[pos as usize + 1] = 0;
            self.stats.nodes += 1;

            // The values of this node's children, in child order.
            let cfirst = lvl.first[j] as usize;
            let cnum = valid.count_ones() as usize;
            let children = if leaf_parents {
                &tree.leaves[cfirst..cfirst + cnum]
            } else {
                &tree.levels[it.level as usize + 1].rec[cfirst..cfirst + cnum]
            };
            let at = if self.palette { self.attr.values.len() } else { self.attr.records.len() };
            let at =
                u32::try_from(at).map_err(|_| BuildError::Limit("attribute index exceeds 32 bits".into()))?;
            self.slot_attr[pos as usize / 2] = at;
            R::emit(children, &mut self.attr);

            if !leaf_parents {
                let my_slot = if reserve[k] {
                    let s = slot;
                    slot += 2;
                    Some(s)
                } else {
                    None
                };
                let child = Item {
                    level: it.level + 1,
                    first: lvl.first[j],
                    num: cnum as u32,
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
                    self.node[pr.n as usize] |= q << 17;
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
                    self.node[f as usize] = (dist / 2) as u32;
                    self.node[pr.n as usize] |= ((f - pr.n) | 1) << 16;
                    self.stats.far_pointers += 1;
                }
            }
        } else {
            // The parent's block is already in `words`; this block will start at
            // `cur_block_start`. Far values are relative to the referencing descriptor.
            let f = pr.slot.ok_or_else(|| {
                BuildError::Limit("internal: cross-block pointer without a far slot".into())
            })?;
            let pstart = self.blocks[pr.block as usize].start;
            let n_abs = pstart as i64 + pr.n as i64;
            let target = self.cur_block_start() as i64 + start as i64;
            let qwords = (target - n_abs) / 2;
            let far = i32::try_from(qwords)
                .map_err(|_| BuildError::Limit(format!("far pointer of {qwords} qwords exceeds 32 bits")))?;
            self.words[(pstart + f) as usize] = far as u32;
            self.words[n_abs as usize] |= ((f - pr.n) | 1) << 16;
            self.stats.far_pointers += 1;
        }
        Ok(())
    }

    /// Close the current block: page headers, BlockInfo, AttachInfos, attachment data.
    fn finish_block(&mut self) -> Result<(), BuildError> {
        let start = self.cur_block_start();
        let bio = round_up(self.o, NODE_ALIGN);
        self.node.resize(bio as usize, 0);
        self.slot_attr.resize(bio as usize / 2, u32::MAX);
        write_page_headers(&mut self.node, bio);
        let q = bio / 2;
        self.stats.pages += bio.div_ceil(PAGE_DWORDS) as u64;
        self.stats.topology_bytes += 4 * bio as u64;

        self.words.resize(start as usize, 0);
        self.words.extend_from_slice(&self.node);
        self.words.extend_from_slice(&block_info_words(bio));
        let data = ATTACH_DATA_OFS as i32;
        let attr_len = if self.palette { q + self.attr.values.len() as u32 } else { 0 };
        let attr_kind = if self.palette { ATTACH_TYPE_PALETTE } else { ATTACH_TYPE_VOID };
        // Slot 0 (contour) and slot 2 (AO) are void; their pointers name an empty range.
        let slot2 = data + round_up(attr_len, 2) as i32;
        for (kind, ptr) in [(ATTACH_TYPE_VOID, data), (attr_kind, data), (ATTACH_TYPE_VOID, slot2)] {
            self.words.push(kind);
            self.words.push(ptr as u32);
        }
        if self.palette {
            for (i, &voff) in self.slot_attr.iter().enumerate() {
                let pn = if voff == u32::MAX {
                    0
                } else {
                    let ptr = q as u64 + voff as u64;
                    if ptr > MAX_PALETTE_PTR as u64 {
                        return Err(BuildError::Limit(format!(
                            "palette pointer {ptr} exceeds 24 bits; use a smaller block_dwords"
                        )));
                    }
                    let valid = (self.node[2 * i] >> 8) as u8;
                    encode_palette_node(ptr as u32, valid)
                };
                self.words.push(pn);
            }
            self.words.extend_from_slice(&self.attr.values);
            if attr_len % 2 == 1 {
                self.words.push(0);
            }
            self.stats.attribute_bytes += 4 * attr_len as u64;
            self.attr.values.clear();
        } else {
            let start_q = start / 2;
            for (i, &base) in self.slot_attr.iter().enumerate() {
                if base != u32::MAX {
                    self.compact_base.push((start_q + i as u32, base));
                }
            }
        }
        let len = self.words.len() as u32 - start;
        self.blocks.push(BlockRange { start, len });
        self.node.clear();
        self.slot_attr.clear();
        self.o = 0;
        Ok(())
    }
}

fn layout<R: Record>(tree: Tree<R>, options: &BuildOptions) -> Result<Octree, BuildError> {
    let palette = options.attributes == AttributeMode::Palette;
    let nodes: u64 = tree.levels.iter().map(|l| l.valid.len() as u64).sum();
    let leaves = tree.leaves.len() as u64;
    // Reserve the output once: node area ~2.1 dwords per node, PaletteNodes ~1.05, values
    // 2 per voxel below the root.
    let est =
        2.1 * nodes as f64 + if palette { 1.05 * nodes as f64 + 2.0 * (nodes + leaves) as f64 } else { 0.0 };
    let mut w = Writer {
        tree: &tree,
        budget: options.block_dwords,
        palette,
        words: Vec::with_capacity(est as usize + 4 * PAGE_DWORDS as usize),
        blocks: Vec::new(),
        node: Vec::new(),
        slot_attr: Vec::new(),
        o: 0,
        attr: AttrOut::default(),
        compact_base: Vec::new(),
        stats: OctreeStats { leaves, ..Default::default() },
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
    let compact = if palette {
        None
    } else {
        let mut base = vec![u32::MAX; w.words.len().div_ceil(2)];
        for &(q, b) in &w.compact_base {
            base[q as usize] = b;
        }
        w.stats.attribute_bytes = 4 * base.len() as u64 + 5 * w.attr.records.len() as u64;
        Some(CompactAttributes { base, records: std::mem::take(&mut w.attr.records) })
    };
    w.stats.blocks = w.blocks.len() as u64;
    let root = w.blocks[0].start + NODE_ALIGN;
    Ok(Octree {
        words: w.words,
        blocks: w.blocks,
        root,
        depth: tree.depth,
        cube: options.cube,
        attributes: options.attributes,
        compact,
        has_contours: false,
        stats: w.stats,
        source: String::new(),
        build_options: String::new(),
    })
}
