//! Incremental flush: only the subtrees that hold edited bricks are rebuilt, and placed
//! into free space (`freelist.rs`); the rest of the words stays where it is.
//!
//! Per edited brick, the *unit* is its ancestor at level `depth − UNIT_SPAN` (a cube of
//! 32³ voxels), or the deepest descriptor on the way there. For a unit descriptor D:
//!
//! 1. the subtree below D is rebuilt on its own by the builder, from octree ∘ overlay
//!    (the same merge as the full flush, `flush.rs`): a small octree T whose root R
//!    stands for D;
//! 2. D keeps its place and takes R's masks if its attribute slots hold R's children
//!    (no more valid children than D has values for) and, when R has internal children,
//!    D has a far slot in its page: its own, a zero qword after it, or a dword the old
//!    subtree frees there. Otherwise (or when nothing is left under D) the unit becomes
//!    D's parent; at the root the whole flush falls back to the full rebuild;
//! 3. the old subtree's descriptors and far slots are zeroed (compact base entries
//!    reset); a block left without descriptors is zeroed and leaves the block list,
//!    which returns its pages to the free space;
//! 4. T's blocks are copied into the first gap that fits (or the end of the words), R
//!    is zeroed (D replaces it) and D points at R's child group through its far slot;
//! 5. D's children's values are R's, and the LOD values along the path from D to the
//!    root are filtered again from their children's stored values, as the builder does.
//!
//! What changes against a full rebuild: contours of D's children are dropped (D's y is
//! 0); inside T the builder keeps the contours of untouched nodes. Stored values, LOD
//! included, are those a full rebuild gives. The result is validated before it is used.

use super::flush::Merge;
use super::freelist::FreeList;
use super::overlay::Overlay;
use super::{rebuild_options, EditError};
use crate::constants::{
    ATTACH_SLOT_ATTRIB, ATTACH_TYPE_CONTOUR, DESC_CHILD_PTR_SHIFT, DESC_FAR_BIT, PAGE_DWORDS,
};
use crate::format::attrib::{filter_compact, filter_compact6, filter_palette};
use crate::format::block::chain;
use crate::format::descriptor::{child_base, encode_far, encode_x, non_leaf_mask, rank, shifted, valid_mask};
use crate::format::{
    build, AttributeStore, BlockRange, BuildError, BuildOptions, LeafVoxel, Octree, SourceNode, StoredAttr,
    ValidOctree, VoxelSource,
};

/// Levels between a unit and the leaves: units are cubes of 2⁵ = 32 voxels a side.
pub const UNIT_SPAN: u32 = 5;

/// What an incremental flush did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct IncrementalReport {
    /// Subtrees rebuilt.
    pub units: u64,
    /// Times a unit had to grow to its parent.
    pub escalations: u64,
    /// The flush fell back to the full rebuild (a unit reached the root).
    pub full: bool,
    /// Blocks added and freed.
    pub blocks_added: u64,
    /// Blocks freed (zeroed and returned to the free space).
    pub blocks_freed: u64,
    /// Dwords of free space between blocks afterwards.
    pub free_dwords: u64,
}

/// Child `c` of the descriptor at dword `n`.
#[derive(Clone, Copy, Debug)]
struct Step {
    n: u32,
    c: u32,
}

fn walk_err(e: impl std::fmt::Display) -> EditError {
    EditError::Stamp(format!("octree walk failed: {e}"))
}

/// The path from the root towards the node `code` at `level`: the steps taken and the
/// deepest descriptor reached (dword, level, code).
fn descend(t: &Octree, level: u32, code: u64) -> Result<(Vec<Step>, u32, u32, u64), EditError> {
    let (mut n, mut l) = (t.root, 0u32);
    let mut path = Vec::new();
    while l < level {
        let c = ((code >> (3 * (level - l - 1))) & 7) as u32;
        let x = t.words[n as usize];
        let s = shifted(x, c);
        if !(s.valid && s.non_leaf) {
            break;
        }
        path.push(Step { n, c });
        n = child_base(&t.words, n).map_err(walk_err)? + 2 * s.rank;
        l += 1;
    }
    Ok((path, n, l, code >> (3 * (level - l))))
}

/// What lies below a descriptor (the descriptor itself excluded).
#[derive(Default)]
struct Below {
    descs: Vec<u32>,
    far_slots: Vec<u32>,
    leaves: u64,
}

fn collect_below(t: &Octree, n: u32, out: &mut Below, first: bool) -> Result<(), EditError> {
    let x = t.words[n as usize];
    let (valid, nl) = (valid_mask(x), non_leaf_mask(x));
    out.leaves += (valid & !nl).count_ones() as u64;
    if nl == 0 {
        return Ok(());
    }
    if x & DESC_FAR_BIT != 0 && !first {
        out.far_slots.push(n + 2 * (x >> DESC_CHILD_PTR_SHIFT));
    }
    let base = child_base(&t.words, n).map_err(walk_err)?;
    for r in 0..nl.count_ones() {
        out.descs.push(base + 2 * r);
        collect_below(t, base + 2 * r, out, false)?;
    }
    Ok(())
}

/// The subtree below the descriptor `n` (at `level`, Morton `code`) merged with the
/// overlay's bricks inside it, as a builder source of its own (levels and codes relative).
struct SubtreeSource<'a> {
    tree: &'a Octree,
    overlay: &'a Overlay,
    keys: Vec<u64>,
    n: u32,
    level: u32,
    code: u64,
}

impl SubtreeSource<'_> {
    fn walk(&self, n: u32, level: u32, code: u64, m: &mut Merge) -> Result<(), BuildError> {
        let t = self.tree;
        let src = |e: crate::format::WalkError| BuildError::Source(e.to_string());
        let x = t.words[n as usize];
        let base = if non_leaf_mask(x) != 0 {
            child_base(&t.words, n).map_err(|e| BuildError::Source(e.to_string()))?
        } else {
            0
        };
        for c in 0..8u32 {
            let s = shifted(x, c);
            if !s.valid {
                continue;
            }
            let morton = code << 3 | c as u64;
            let contour = t.contour_word(n, c).map_err(src)?;
            if !s.non_leaf {
                let a =
                    t.stored_attr(n, c).map_err(src)?.map(|a| super::base_attributes(&a)).unwrap_or_default();
                m.node(SourceNode { level: level + 1, code: morton, leaf: Some(a), contour })?;
                continue;
            }
            if contour.is_some() {
                m.node(SourceNode { level: level + 1, code: morton, leaf: None, contour })?;
            }
            self.walk(base + 2 * s.rank, level + 1, morton, m)?;
        }
        Ok(())
    }
}

impl VoxelSource for SubtreeSource<'_> {
    fn depth(&self) -> u32 {
        self.tree.depth - self.level
    }

    fn visit(&self, sink: &mut dyn FnMut(LeafVoxel) -> Result<(), BuildError>) -> Result<(), BuildError> {
        let depth = self.depth();
        self.visit_nodes(&mut |n| {
            let Some(attr) = n.leaf else { return Ok(()) };
            let s = 3 * (depth - n.level);
            for i in 0..1u64 << s {
                sink(LeafVoxel { morton: n.code << s | i, attr })?;
            }
            Ok(())
        })
    }

    fn visit_nodes(
        &self,
        sink: &mut dyn FnMut(SourceNode) -> Result<(), BuildError>,
    ) -> Result<(), BuildError> {
        let (l, dcode) = (self.level, self.code);
        let mut rel = |s: SourceNode| {
            let up = s.level - l;
            sink(SourceNode { level: up, code: s.code - (dcode << (3 * up)), ..s })
        };
        let mut m = Merge::new(self.tree.depth, self.overlay, &self.keys, &mut rel);
        self.walk(self.n, l, dcode, &mut m)?;
        m.advance(u64::MAX)
    }
}

/// A unit ready to be applied.
struct Plan {
    path: Vec<Step>,
    n: u32,
    t: Octree,
    below: Below,
    /// The far slot D points through (when R has internal children).
    far: Option<u32>,
}

/// The stored values of the valid children of descriptor `n`, in child order.
fn children_values(t: &Octree, n: u32) -> Result<Vec<StoredAttr>, EditError> {
    let valid = valid_mask(t.words[n as usize]);
    let mut out = Vec::with_capacity(8);
    for c in 0..8 {
        if valid >> c & 1 != 0 {
            out.push(
                t.stored_attr(n, c).map_err(walk_err)?.ok_or_else(|| walk_err("a child without a value"))?,
            );
        }
    }
    Ok(out)
}

/// The LOD value of a voxel from its children's stored values (the builder's filters).
fn filter(children: &[StoredAttr]) -> Option<StoredAttr> {
    match children.first()? {
        StoredAttr::Palette { .. } => {
            let v: Vec<(u32, u32)> = children
                .iter()
                .filter_map(|a| match *a {
                    StoredAttr::Palette { colour, normal } => Some((colour, normal)),
                    _ => None,
                })
                .collect();
            let (colour, normal) = filter_palette(&v);
            Some(StoredAttr::Palette { colour, normal })
        }
        StoredAttr::Compact(_) => {
            let v: Vec<[u8; 5]> = children
                .iter()
                .filter_map(|a| if let StoredAttr::Compact(r) = a { Some(*r) } else { None })
                .collect();
            Some(StoredAttr::Compact(filter_compact(&v)))
        }
        StoredAttr::Compact6(_) => {
            let v: Vec<[u8; 6]> = children
                .iter()
                .filter_map(|a| if let StoredAttr::Compact6(r) = a { Some(*r) } else { None })
                .collect();
            Some(StoredAttr::Compact6(filter_compact6(&v)))
        }
    }
}

/// How many children values descriptor `n` has room for.
fn value_capacity(t: &Octree, n: u32) -> Result<u32, EditError> {
    Ok(match t.attributes {
        AttributeStore::Palette => {
            let ch = chain(&t.words, n, ATTACH_SLOT_ATTRIB).map_err(walk_err)?;
            (t.words[(ch.data + ch.q) as usize] as u8).count_ones()
        }
        _ => valid_mask(t.words[n as usize]).count_ones(),
    })
}

/// Write the value of child `c` of descriptor `n` (its slot must exist: `c` valid).
fn write_value(t: &mut Octree, n: u32, c: u32, v: StoredAttr) -> Result<(), EditError> {
    let valid = valid_mask(t.words[n as usize]);
    match (&mut t.attributes, v) {
        (AttributeStore::Palette, StoredAttr::Palette { colour, normal }) => {
            let ch = chain(&t.words, n, ATTACH_SLOT_ATTRIB).map_err(walk_err)?;
            let pn = t.words[(ch.data + ch.q) as usize];
            let at = (ch.data + (pn >> 8) + 2 * rank(pn as u8, c)) as usize;
            t.words[at] = colour;
            t.words[at + 1] = normal;
        }
        (AttributeStore::Compact(ca), StoredAttr::Compact(r)) => {
            ca.records[ca.base[n as usize / 2] as usize + rank(valid, c) as usize] = r;
        }
        (AttributeStore::Compact6(ca), StoredAttr::Compact6(r)) => {
            ca.records[ca.base[n as usize / 2] as usize + rank(valid, c) as usize] = r;
        }
        _ => return Err(walk_err("a value of another attribute mode")),
    }
    Ok(())
}

fn reset_base(t: &mut Octree, n: u32) {
    match &mut t.attributes {
        AttributeStore::Palette => {}
        AttributeStore::Compact(ca) => ca.base[n as usize / 2] = u32::MAX,
        AttributeStore::Compact6(ca) => ca.base[n as usize / 2] = u32::MAX,
    }
}

/// The block holding dword `d`.
fn block_of(blocks: &[BlockRange], d: u32) -> usize {
    blocks.partition_point(|b| b.start <= d).saturating_sub(1)
}

/// A zero qword after `n` in its page and node area, or one the old subtree frees there.
fn far_slot_for(t: &Octree, n: u32, below: &Below) -> Option<u32> {
    let b = t.blocks[block_of(&t.blocks, n)];
    let node_end = b.start + t.words[b.start as usize];
    let end = ((n / PAGE_DWORDS + 1) * PAGE_DWORDS).min(node_end);
    let freed: std::collections::HashSet<u32> =
        below.descs.iter().chain(&below.far_slots).copied().filter(|&d| d > n && d < end).collect();
    (n + 2..end)
        .step_by(2)
        .find(|&q| (t.words[q as usize] == 0 && t.words[q as usize + 1] == 0) || freed.contains(&q))
}

/// Plan the unit around `code` at `level`; `None` when it reaches the root.
fn plan(
    t: &Octree,
    overlay: &Overlay,
    keys: &[u64],
    level: u32,
    code: u64,
    options: &BuildOptions,
    report: &mut IncrementalReport,
) -> Result<Option<Plan>, EditError> {
    let depth = t.depth;
    let (mut path, mut n, mut l, mut dcode) = descend(t, level, code)?;
    loop {
        if l == 0 {
            return Ok(None);
        }
        let shift = 3 * (depth - l) - 9;
        let lo = keys.partition_point(|&k| k >> shift < dcode);
        let hi = keys.partition_point(|&k| k >> shift <= dcode);
        let source =
            SubtreeSource { tree: t, overlay, keys: keys[lo..hi].to_vec(), n, level: l, code: dcode };
        let built = match build(&source, options) {
            Ok(b) => Some(b),
            Err(BuildError::Empty) => None,
            Err(e) => return Err(e.into()),
        };
        if let Some(tb) = built {
            let rx = tb.words[tb.root as usize];
            let x = t.words[n as usize];
            let mut below = Below::default();
            collect_below(t, n, &mut below, true)?;
            let fits = valid_mask(rx).count_ones() <= value_capacity(t, n)?;
            let far = if non_leaf_mask(rx) == 0 {
                None
            } else if x & DESC_FAR_BIT != 0 {
                Some(n + 2 * (x >> DESC_CHILD_PTR_SHIFT))
            } else {
                far_slot_for(t, n, &below)
            };
            if fits && (non_leaf_mask(rx) == 0 || far.is_some()) {
                return Ok(Some(Plan { path, n, t: tb, below, far }));
            }
        }
        report.escalations += 1;
        let Some(up) = path.pop() else { return Ok(None) };
        n = up.n;
        l -= 1;
        dcode >>= 3;
    }
}

/// Is the node area of block `i` free of descriptors (all zero but the page headers)?
fn block_is_empty(t: &Octree, i: usize) -> bool {
    let b = t.blocks[i];
    let bio = t.words[b.start as usize];
    (0..bio).all(|k| k % PAGE_DWORDS < 2 || t.words[(b.start + k) as usize] == 0)
}

fn apply(t: &mut Octree, p: Plan, report: &mut IncrementalReport) -> Result<(), EditError> {
    let n = p.n;
    let x_old = t.words[n as usize];
    let tb = &p.t;
    let rx = tb.words[tb.root as usize];
    let (v_new, nl_new) = (valid_mask(rx), non_leaf_mask(rx));
    // 1. The old subtree goes.
    let mut touched: Vec<usize> = Vec::new();
    for &d in p.below.descs.iter().chain(&p.below.far_slots) {
        t.words[d as usize] = 0;
        t.words[d as usize + 1] = 0;
        touched.push(block_of(&t.blocks, d));
    }
    for &d in &p.below.descs {
        reset_base(t, d);
    }
    let old_far = x_old & DESC_FAR_BIT != 0 && non_leaf_mask(x_old) != 0;
    if old_far {
        let f = n + 2 * (x_old >> DESC_CHILD_PTR_SHIFT);
        t.words[f as usize] = 0;
    }
    touched.sort_unstable();
    touched.dedup();
    for &i in touched.iter().rev() {
        if i != 0 && block_is_empty(t, i) {
            let b = t.blocks.remove(i);
            t.words[b.start as usize..(b.start + b.len) as usize].fill(0);
            report.blocks_freed += 1;
        }
    }
    // 2. R's blocks into free space (only when R has a child group to point at).
    let mut new_far = false;
    if nl_new != 0 {
        let len = tb.words.len() as u32;
        let dst = FreeList::of_blocks(&t.blocks).take(len);
        let end = (dst + len) as usize;
        if end > t.words.len() {
            t.words.resize(end, 0);
            let slots = end.div_ceil(2);
            match &mut t.attributes {
                AttributeStore::Palette => {}
                AttributeStore::Compact(ca) => ca.base.resize(slots, u32::MAX),
                AttributeStore::Compact6(ca) => ca.base.resize(slots, u32::MAX),
            }
        }
        t.words[dst as usize..end].copy_from_slice(&tb.words);
        let root = (dst + tb.root) as usize;
        let child_group = dst + child_base(&tb.words, tb.root).map_err(walk_err)?;
        if rx & DESC_FAR_BIT != 0 {
            let f = root + 2 * (rx >> DESC_CHILD_PTR_SHIFT) as usize;
            t.words[f] = 0;
            t.stats.far_pointers = t.stats.far_pointers.saturating_sub(1);
        }
        t.words[root] = 0;
        t.words[root + 1] = 0;
        let contours = t.has_contours && !tb.has_contours;
        let at = t.blocks.partition_point(|b| b.start < dst);
        for (k, b) in tb.blocks.iter().enumerate() {
            let s = dst + b.start;
            if contours {
                // Slot 0 must be a contour attachment in every block; this one is empty.
                let bi = (s + t.words[s as usize]) as usize;
                t.words[bi + 4] = ATTACH_TYPE_CONTOUR;
            }
            t.blocks.insert(at + k, BlockRange { start: s, len: b.len });
        }
        report.blocks_added += tb.blocks.len() as u64;
        let off = |base: &mut Vec<u32>, from: &[u32], records: usize| {
            for (i, &b) in from.iter().enumerate() {
                if b != u32::MAX && i as u32 != tb.root / 2 {
                    base[dst as usize / 2 + i] = b + records as u32;
                }
            }
        };
        match (&mut t.attributes, &tb.attributes) {
            (AttributeStore::Compact(ca), AttributeStore::Compact(cb)) => {
                off(&mut ca.base, &cb.base, ca.records.len());
                ca.records.extend_from_slice(&cb.records);
            }
            (AttributeStore::Compact6(ca), AttributeStore::Compact6(cb)) => {
                off(&mut ca.base, &cb.base, ca.records.len());
                ca.records.extend_from_slice(&cb.records);
            }
            (AttributeStore::Palette, AttributeStore::Palette) => {}
            _ => return Err(walk_err("the rebuilt subtree has another attribute mode")),
        }
        if let Some(f) = p.far {
            t.words[f as usize] = ((child_group as i64 - n as i64) / 2) as i32 as u32;
            t.words[f as usize + 1] = 0;
            t.words[n as usize] = encode_far(f - n, v_new, nl_new);
            new_far = true;
        }
        if block_is_empty(t, at) {
            // R's group went to another block of T: its first block holds nothing now.
            let b = t.blocks.remove(at);
            t.words[b.start as usize..(b.start + b.len) as usize].fill(0);
            report.blocks_added -= 1;
        }
    } else {
        t.words[n as usize] = encode_x(0, v_new, 0);
    }
    // 3. D's masks, contours and values.
    t.words[n as usize + 1] = 0;
    if let AttributeStore::Palette = t.attributes {
        let ch = chain(&t.words, n, ATTACH_SLOT_ATTRIB).map_err(walk_err)?;
        let pn = &mut t.words[(ch.data + ch.q) as usize];
        *pn = (*pn & !0xFF) | v_new as u32;
    }
    for c in 0..8 {
        if v_new >> c & 1 != 0 {
            let v = tb.stored_attr(tb.root, c).map_err(walk_err)?.ok_or_else(|| walk_err("no value"))?;
            write_value(t, n, c, v)?;
        }
    }
    // 4. LOD along the path.
    let mut cur = n;
    for s in p.path.iter().rev() {
        if let Some(v) = filter(&children_values(t, cur)?) {
            write_value(t, s.n, s.c, v)?;
        }
        cur = s.n;
    }
    // 5. Counts.
    let st = &mut t.stats;
    st.nodes = st.nodes + tb.stats.nodes - 1 - p.below.descs.len() as u64;
    st.leaves = st.leaves + tb.stats.leaves - p.below.leaves;
    st.far_pointers = st.far_pointers + tb.stats.far_pointers + new_far as u64
        - p.below.far_slots.len() as u64
        - old_far as u64;
    Ok(())
}

/// Merge `overlay` into `base` incrementally (see the module comment); falls back to the
/// full rebuild ([`super::flush`]) when a unit reaches the root. The result is validated.
pub fn flush_incremental(
    base: &ValidOctree,
    overlay: &Overlay,
) -> Result<(ValidOctree, IncrementalReport), EditError> {
    if overlay.depth() != base.depth {
        return Err(EditError::Mismatch(overlay.depth(), base.depth));
    }
    let mut report = IncrementalReport::default();
    let depth = base.depth;
    let level = depth.saturating_sub(UNIT_SPAN);
    let keys = overlay.keys_sorted();
    let full = |mut report: IncrementalReport| -> Result<(ValidOctree, IncrementalReport), EditError> {
        report.full = true;
        let tree = super::flush(base, overlay)?;
        report.free_dwords = FreeList::of_blocks(&tree.blocks).free_dwords();
        Ok((tree, report))
    };
    if level == 0 || keys.is_empty() {
        return if keys.is_empty() { Ok((base.clone(), report)) } else { full(report) };
    }
    let mut units: Vec<u64> = keys.iter().map(|&k| k >> (3 * (depth - level) - 9)).collect();
    units.dedup();
    let options = BuildOptions { source_name: String::new(), ..rebuild_options(base) };
    let mut t: Octree = (**base).clone();
    for &u in &units {
        let Some(p) = plan(&t, overlay, &keys, level, u, &options, &mut report)? else {
            return full(report);
        };
        report.units += 1;
        apply(&mut t, p, &mut report)?;
    }
    // Free space at the end of the words goes.
    let tail = t.blocks.last().map_or(0, |b| b.start + b.len) as usize;
    t.words.truncate(tail);
    match &mut t.attributes {
        AttributeStore::Palette => {}
        AttributeStore::Compact(ca) => ca.base.truncate(tail.div_ceil(2)),
        AttributeStore::Compact6(ca) => ca.base.truncate(tail.div_ceil(2)),
    }
    t.stats.blocks = t.blocks.len() as u64;
    report.free_dwords = FreeList::of_blocks(&t.blocks).free_dwords();
    Ok((t.into_valid()?, report))
}
