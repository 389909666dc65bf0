//! ESVO-DAG (spec §11.5): the exact ESVO layout of spec §2–§6 in which identical subtrees,
//! geometry, attributes and contours alike, are stored once and reached through far
//! pointers, so that the ESVO ray cast and the attachment lookup trace it unchanged.
//!
//! # Sharing unit
//!
//! A descriptor's children are reached through one pointer to its sibling group, so the
//! unit that can be shared is the **sibling group**. The builder hash-conses bottom-up:
//! a descriptor is identified by its level, masks, the attributes and contour words of
//! its children (stored with it, spec §4.6, §6) and the identity of its child group; a
//! group by the identities of its descriptors in ascending child index. Two descriptors
//! with the same identity have the same subtree, attributes and contours included, so
//! every parent of equal groups can point at one copy.
//!
//! # Layout
//!
//! Unique groups are placed in depth-first pre-order of their first parent (the root's
//! group of one first), with the page padding rule of spec §4.4, into blocks of at most
//! [`BLOCK_DWORDS`] node-area dwords. A pointer to a group placed later in the same block
//! and within reach is near; a pointer back to a group placed earlier (a shared one), to
//! another block, or beyond the near reach is far, through a slot after the group
//! (spec §3.4). Which members need a slot depends on the placement, which depends on the
//! slots, so the layout is repeated, adding a slot for every member found to need one,
//! until nothing changes (the set only grows, so this ends). Slots reserved by an earlier
//! round whose pointer turned out near stay zero.

use super::DagError;
use crate::constants::{
    ATTACH_TYPE_CONTOUR, ATTACH_TYPE_PALETTE, ATTACH_TYPE_VOID, DESC_CONTOUR_PTR_SHIFT, PAGE_DWORDS,
};
use crate::format::attrib::encode_palette_node;
use crate::format::block::{
    block_info_words, place_group, round_up, write_page_headers, ATTACH_DATA_OFS, NODE_ALIGN,
};
use crate::format::descriptor::{child_base, encode_far, encode_near, pointer_kind, PointerKind};
use crate::format::walk::StoredAttr;
use crate::format::{AttributeStore, BlockRange, CompactAttributes, Octree, OctreeStats};
use std::collections::HashMap;

/// Node-area budget of one block in dwords (as the octree builder's default): keeps the
/// palette and contour pointers of a block far inside their 24 bits.
pub const BLOCK_DWORDS: u32 = 256 * 1024;

/// No child group.
const NONE: u32 = u32::MAX;

/// A unique descriptor: its masks, its child group, and where its children's attribute
/// words (two per valid child) and contour words (one per contourMask bit) start.
#[derive(Clone, Copy)]
struct Node {
    valid: u8,
    non_leaf: u8,
    contour: u8,
    group: u32,
    attr: u32,
    contours: u32,
}

/// The hash-consed graph of an octree.
struct Graph {
    nodes: Vec<Node>,
    /// Attribute words of the unique nodes: palette (colour, normal) or a compact record
    /// as (bytes 0..4, byte 4).
    attrs: Vec<u32>,
    contours: Vec<u32>,
    node_ids: HashMap<Vec<u32>, u32>,
    /// Unique groups as ranges of `members`.
    groups: Vec<(u32, u32)>,
    members: Vec<u32>,
    group_ids: HashMap<Vec<u32>, u32>,
    /// Descriptors visited (of the tree, before sharing).
    tree_nodes: u64,
}

fn bad(what: impl std::fmt::Display) -> DagError {
    DagError::Source(what.to_string())
}

impl Graph {
    fn new() -> Self {
        Graph {
            nodes: Vec::new(),
            attrs: Vec::new(),
            contours: Vec::new(),
            node_ids: HashMap::new(),
            groups: Vec::new(),
            members: Vec::new(),
            group_ids: HashMap::new(),
            tree_nodes: 0,
        }
    }

    fn node(&mut self, o: &Octree, n: u32, level: u32) -> Result<u32, DagError> {
        if level >= o.depth {
            return Err(bad(format!("descriptor at dword {n} lies below the tree's depth")));
        }
        self.tree_nodes += 1;
        let x = *o.words.get(n as usize).ok_or_else(|| bad(format!("dword {n} is outside the words")))?;
        let (valid, non_leaf) = ((x >> 8) as u8, x as u8);
        let contour =
            if o.has_contours { o.words.get(n as usize + 1).copied().unwrap_or(0) as u8 } else { 0 };
        let group = if non_leaf != 0 {
            let base = child_base(&o.words, n).map_err(bad)?;
            let mut ids = Vec::with_capacity(8);
            for r in 0..non_leaf.count_ones() {
                ids.push(self.node(o, base + 2 * r, level + 1)?);
            }
            self.group(ids)
        } else {
            NONE
        };
        let mut key = vec![level, valid as u32 | (non_leaf as u32) << 8 | (contour as u32) << 16, group];
        for c in (0..8).filter(|c| valid >> c & 1 != 0) {
            match o.stored_attr(n, c).map_err(bad)? {
                Some(StoredAttr::Palette { colour, normal }) => key.extend([colour, normal]),
                Some(StoredAttr::Compact(r)) => {
                    key.extend([u32::from_le_bytes([r[0], r[1], r[2], r[3]]), r[4] as u32])
                }
                Some(StoredAttr::Compact6(r)) => key.extend([
                    u32::from_le_bytes([r[0], r[1], r[2], r[3]]),
                    u32::from_le_bytes([r[4], r[5], 0, 0]),
                ]),
                None => {
                    return Err(bad(format!("child {c} of the descriptor at dword {n} has no attributes")))
                }
            }
        }
        for c in (0..8).filter(|c| contour >> c & 1 != 0) {
            key.push(o.contour_word(n, c).map_err(bad)?.unwrap_or(0));
        }
        Ok(self.intern_node(key))
    }

    /// The id of the descriptor `key` (`[level, masks, group, attribute words…, contour
    /// words…]`, as [`Self::node`] writes it): its first copy, or a new one.
    fn intern_node(&mut self, key: Vec<u32>) -> u32 {
        if let Some(&id) = self.node_ids.get(&key) {
            return id;
        }
        let (valid, non_leaf, contour) = (key[1] as u8, (key[1] >> 8) as u8, (key[1] >> 16) as u8);
        let attr_words = 2 * valid.count_ones() as usize;
        let id = self.nodes.len() as u32;
        self.nodes.push(Node {
            valid,
            non_leaf,
            contour,
            group: key[2],
            attr: self.attrs.len() as u32,
            contours: self.contours.len() as u32,
        });
        self.attrs.extend_from_slice(&key[3..3 + attr_words]);
        self.contours.extend_from_slice(&key[3 + attr_words..]);
        self.node_ids.insert(key, id);
        id
    }

    fn group(&mut self, ids: Vec<u32>) -> u32 {
        if let Some(&g) = self.group_ids.get(&ids) {
            return g;
        }
        let g = self.groups.len() as u32;
        self.groups.push((self.members.len() as u32, ids.len() as u32));
        self.members.extend_from_slice(&ids);
        self.group_ids.insert(ids, g);
        g
    }

    fn members(&self, g: u32) -> &[u32] {
        let (first, num) = self.groups[g as usize];
        &self.members[first as usize..(first + num) as usize]
    }
}

/// One block of a placement.
#[derive(Clone, Copy, Default)]
struct BlockPlan {
    start: u32,
    /// Node area length (BlockInfo offset).
    bio: u32,
    /// Palette value dwords and compact records (per valid child).
    valid_children: u64,
    contours: u64,
    len: u32,
}

/// Where every group goes, for a given set of far slots.
struct Placement {
    gpos: Vec<u32>,
    gblock: Vec<u32>,
    blocks: Vec<BlockPlan>,
    padding: u64,
    total: u64,
}

fn limit() -> DagError {
    DagError::TooManyWords
}

fn place(g: &Graph, order: &[u32], reserve: &[u8], palette: bool) -> Result<Placement, DagError> {
    let mut p = Placement {
        gpos: vec![0; g.groups.len()],
        gblock: vec![0; g.groups.len()],
        blocks: Vec::new(),
        padding: 0,
        total: 0,
    };
    let mut cur = BlockPlan::default();
    let mut o = 0u32;
    let finish = |cur: &mut BlockPlan, o: u32, p: &mut Placement| -> Result<(), DagError> {
        cur.bio = round_up(o, NODE_ALIGN);
        let attr =
            if palette { (cur.bio as u64 / 2 + 2 * cur.valid_children).next_multiple_of(2) } else { 0 };
        let len = cur.bio as u64 + ATTACH_DATA_OFS as u64 + cur.contours.next_multiple_of(2) + attr;
        cur.len = u32::try_from(len).map_err(|_| limit())?;
        p.total = cur.start as u64 + len;
        p.blocks.push(*cur);
        let next = p.total.next_multiple_of(PAGE_DWORDS as u64);
        *cur = BlockPlan { start: u32::try_from(next).map_err(|_| limit())?, ..BlockPlan::default() };
        Ok(())
    };
    for &gi in order {
        let num = g.groups[gi as usize].1;
        let n = 2 * num + 2 * reserve[gi as usize].count_ones();
        let (mut start, mut next) = place_group(o, n, NODE_ALIGN);
        if o > 0 && next > BLOCK_DWORDS {
            finish(&mut cur, o, &mut p)?;
            o = 0;
            (start, next) = place_group(o, n, NODE_ALIGN);
        }
        let header = start & !(PAGE_DWORDS - 1);
        p.padding += (start - o - if header >= o { NODE_ALIGN } else { 0 }) as u64;
        o = next;
        p.gpos[gi as usize] = cur.start.checked_add(start).ok_or_else(limit)?;
        p.gblock[gi as usize] = p.blocks.len() as u32;
        for &m in g.members(gi) {
            let node = &g.nodes[m as usize];
            cur.valid_children += node.valid.count_ones() as u64;
            cur.contours += node.contour.count_ones() as u64;
        }
    }
    finish(&mut cur, o, &mut p)?;
    Ok(p)
}

/// The pointer of member `k` of group `gi` to its child group `cg`, for a placement.
fn pointer(p: &Placement, gi: u32, k: u32, cg: u32) -> (u32, PointerKind) {
    let n = p.gpos[gi as usize] + 2 * k;
    let same_block = p.gblock[gi as usize] == p.gblock[cg as usize];
    let d = p.gpos[cg as usize] as i64 - n as i64;
    (n, if same_block { pointer_kind(d) } else { PointerKind::Far })
}

/// What the output octree takes from its source.
struct Meta<'a> {
    depth: u32,
    cube: crate::format::Cube,
    palette: bool,
    /// 6-byte records (`compact6`) rather than 5-byte ones, when not palette.
    compact6: bool,
    has_contours: bool,
    leaves: u64,
    source: &'a str,
    build_options: &'a str,
}

/// Share the identical subtrees of `o` (validated first): the ESVO-DAG of spec §11.5, an
/// [`Octree`] whose `stats.tree_nodes` counts the descriptors before sharing.
pub fn share_subtrees(o: &Octree) -> Result<Octree, DagError> {
    o.validate().map_err(|e| bad(format!("invalid octree: {e}")))?;
    let mut g = Graph::new();
    let root = g.node(o, o.root, 0)?;
    let meta = Meta {
        depth: o.depth,
        cube: o.cube,
        palette: matches!(o.attributes, AttributeStore::Palette),
        compact6: matches!(o.attributes, AttributeStore::Compact6(_)),
        has_contours: o.has_contours,
        leaves: o.stats.leaves,
        source: &o.source,
        build_options: &o.build_options,
    };
    lay_out(g, root, &meta)
}

/// The geometry of a valid SVDAG as an ESVO-DAG (spec §11.5) in compact mode with zero
/// records: the view through which the octree queries (`esvo::query`) and their GPU
/// kernel answer on an SVDAG. Each unique SVDAG node becomes one sibling group (the
/// descriptors of its children), a brick the group of its level-`D−1` voxels, so the
/// words stay proportional to the SVDAG's pointers, not to the tree.
pub fn from_svdag(d: &super::Svdag) -> Result<Octree, DagError> {
    super::validate(d)?;
    let mut g = Graph::new();
    // The descriptor of each SVDAG node (by word index), with its tree descriptor count.
    let mut memo: HashMap<u32, (u32, u64)> = HashMap::new();
    let root = svdag_node(d, &mut g, &mut memo, d.root, 0)?;
    g.tree_nodes = memo.get(&d.root).map_or(0, |m| m.1);
    let meta = Meta {
        depth: d.depth,
        cube: d.cube,
        palette: false,
        compact6: false,
        has_contours: false,
        leaves: d.leaf_count,
        source: "",
        build_options: "",
    };
    lay_out(g, root, &meta)
}

/// The descriptor (node id) of the SVDAG node at word `n` on `level` (a validated DAG:
/// every word read exists).
fn svdag_node(
    d: &super::Svdag,
    g: &mut Graph,
    memo: &mut HashMap<u32, (u32, u64)>,
    n: u32,
    level: u32,
) -> Result<u32, DagError> {
    if let Some(&(id, _)) = memo.get(&n) {
        return Ok(id);
    }
    let w = |i: u32| {
        d.words.get(i as usize).copied().ok_or_else(|| DagError::Dag(format!("word {i} is outside")))
    };
    let mut ids = Vec::with_capacity(8);
    let mut tree = 1u64;
    let valid = if level + 2 >= d.depth {
        // A brick: its level-(D−1) voxels are descriptors whose children are all leaves.
        let mask = w(n)? as u64 | (w(n + 1)? as u64) << 32;
        let mut m = 0u8;
        for c1 in 0..8 {
            let byte = (mask >> (8 * c1)) as u8;
            if byte != 0 {
                m |= 1 << c1;
                let mut key = vec![level + 1, byte as u32, NONE];
                key.resize(3 + 2 * byte.count_ones() as usize, 0);
                ids.push(g.intern_node(key));
                tree += 1;
            }
        }
        m
    } else {
        let mask = w(n)? as u8;
        for r in 0..mask.count_ones() {
            let child = w(n + super::INTERIOR_HEADER_WORDS + r)?;
            ids.push(svdag_node(d, g, memo, child, level + 1)?);
            tree += memo.get(&child).map_or(0, |m| m.1);
        }
        mask
    };
    let group = g.group(ids);
    let mut key = vec![level, valid as u32 | (valid as u32) << 8, group];
    key.resize(3 + 2 * valid.count_ones() as usize, 0);
    let id = g.intern_node(key);
    memo.insert(n, (id, tree));
    Ok(id)
}

/// Place the groups of `g` (the root descriptor `root` as a group of one) and assemble the
/// octree (module comment, "Layout").
fn lay_out(mut g: Graph, root: u32, meta: &Meta) -> Result<Octree, DagError> {
    let root_group = g.group(vec![root]);
    g.node_ids = HashMap::new();
    g.group_ids = HashMap::new();

    // Depth-first pre-order of first visits (each group once), as a stack visits it: a
    // group's later children are pushed first, so its first child's group follows it
    // directly (near pointers forward).
    let mut order = Vec::with_capacity(g.groups.len());
    let mut seen = vec![false; g.groups.len()];
    let mut stack = vec![root_group];
    seen[root_group as usize] = true;
    while let Some(gi) = stack.pop() {
        order.push(gi);
        for &m in g.members(gi).iter().rev() {
            let cg = g.nodes[m as usize].group;
            if cg != NONE && !std::mem::replace(&mut seen[cg as usize], true) {
                stack.push(cg);
            }
        }
    }

    let mut reserve = vec![0u8; g.groups.len()];
    let p = loop {
        let p = place(&g, &order, &reserve, meta.palette)?;
        let mut changed = false;
        for &gi in &order {
            for (k, &m) in g.members(gi).iter().enumerate() {
                let cg = g.nodes[m as usize].group;
                let far = cg != NONE && pointer(&p, gi, k as u32, cg).1 == PointerKind::Far;
                if far && reserve[gi as usize] >> k & 1 == 0 {
                    reserve[gi as usize] |= 1 << k;
                    changed = true;
                }
            }
        }
        if !changed {
            break p;
        }
    };
    assemble(meta, &g, &order, &reserve, &p)
}

fn assemble(o: &Meta, g: &Graph, order: &[u32], reserve: &[u8], p: &Placement) -> Result<Octree, DagError> {
    let total = usize::try_from(p.total).map_err(|_| limit())?;
    let palette = o.palette;
    let mut words = vec![0u32; total];
    let mut base = if palette { Vec::new() } else { vec![u32::MAX; total.div_ceil(2)] };
    // Records as 6 bytes each; the 5-byte form drops the last byte (always 0 there).
    let mut records: Vec<[u8; 6]> = Vec::new();
    let mut stats = OctreeStats { leaves: o.leaves, tree_nodes: g.tree_nodes, ..Default::default() };

    // Descriptors and far slots.
    for &gi in order {
        let start = p.gpos[gi as usize];
        let mut slot = start + 2 * g.groups[gi as usize].1;
        for (k, &m) in g.members(gi).iter().enumerate() {
            let node = g.nodes[m as usize];
            let n = start + 2 * k as u32;
            stats.nodes += 1;
            let reserved = reserve[gi as usize] >> k & 1 != 0;
            let my_slot = reserved.then(|| {
                slot += 2;
                slot - 2
            });
            let x = if node.group == NONE {
                encode_near(0, node.valid, node.non_leaf)
            } else {
                match pointer(p, gi, k as u32, node.group) {
                    (_, PointerKind::Near(q)) => {
                        stats.far_slots_unused += reserved as u64;
                        encode_near(2 * q, node.valid, node.non_leaf)
                    }
                    (_, PointerKind::Far) => {
                        let f = my_slot
                            .ok_or_else(|| DagError::Dag("internal: far pointer without a slot".into()))?;
                        let qwords = (p.gpos[node.group as usize] as i64 - n as i64) / 2;
                        words[f as usize] = i32::try_from(qwords).map_err(|_| limit())? as u32;
                        stats.far_pointers += 1;
                        encode_far(f - n, node.valid, node.non_leaf)
                    }
                }
            };
            words[n as usize] = x;
            words[n as usize + 1] = node.contour as u32;
        }
    }

    // Block records, contours and attributes, in address order of the descriptors.
    let mut blocks = Vec::with_capacity(p.blocks.len());
    let mut next_group = 0usize;
    for (bi_index, b) in p.blocks.iter().enumerate() {
        let s = b.start as usize;
        let bio = b.bio;
        write_page_headers(&mut words[s..s + bio as usize], bio);
        let bi = s + bio as usize;
        words[bi..bi + 4].copy_from_slice(&block_info_words(bio));
        let q = bio as u64 / 2;
        let cdata = ATTACH_DATA_OFS;
        let clen = b.contours.next_multiple_of(2) as u32;
        let data = cdata + clen;
        let attr_len = if palette { (q + 2 * b.valid_children).next_multiple_of(2) as u32 } else { 0 };
        let attr_kind = if palette { ATTACH_TYPE_PALETTE } else { ATTACH_TYPE_VOID };
        let contour_kind = if o.has_contours { ATTACH_TYPE_CONTOUR } else { ATTACH_TYPE_VOID };
        words[bi + 4..bi + 10].copy_from_slice(&[
            contour_kind,
            cdata,
            attr_kind,
            data,
            ATTACH_TYPE_VOID,
            data + attr_len,
        ]);
        let ad = bi + data as usize;
        let mut voff = q;
        let mut coff = bio as u64 + cdata as u64;
        while next_group < order.len() && p.gblock[order[next_group] as usize] == bi_index as u32 {
            let gi = order[next_group];
            next_group += 1;
            let start = p.gpos[gi as usize];
            for (k, &m) in g.members(gi).iter().enumerate() {
                let node = g.nodes[m as usize];
                let n = start as usize + 2 * k;
                let local = (n - s) as u64;
                if node.contour != 0 {
                    let rel = coff - local;
                    if rel > 0xFF_FFFF {
                        return Err(DagError::Dag(format!("contour pointer {rel} exceeds 24 bits")));
                    }
                    words[n + 1] = (rel as u32) << DESC_CONTOUR_PTR_SHIFT | node.contour as u32;
                    let nc = node.contour.count_ones() as usize;
                    let src = &g.contours[node.contours as usize..node.contours as usize + nc];
                    words[s + coff as usize..s + coff as usize + nc].copy_from_slice(src);
                    coff += nc as u64;
                }
                let nv = node.valid.count_ones() as usize;
                let vals = &g.attrs[node.attr as usize..node.attr as usize + 2 * nv];
                if palette {
                    if voff > crate::format::attrib::MAX_PALETTE_PTR as u64 {
                        return Err(DagError::Dag(format!("palette pointer {voff} exceeds 24 bits")));
                    }
                    words[ad + (local / 2) as usize] = encode_palette_node(voff as u32, node.valid);
                    words[ad + voff as usize..ad + voff as usize + 2 * nv].copy_from_slice(vals);
                    voff += 2 * nv as u64;
                } else {
                    base[n / 2] = u32::try_from(records.len()).map_err(|_| limit())?;
                    for v in vals.chunks_exact(2) {
                        let b = v[0].to_le_bytes();
                        let e = v[1].to_le_bytes();
                        records.push([b[0], b[1], b[2], b[3], e[0], e[1]]);
                    }
                }
            }
        }
        stats.pages += bio.div_ceil(PAGE_DWORDS) as u64;
        stats.topology_bytes += 4 * bio as u64;
        stats.attribute_bytes += 4 * attr_len as u64;
        stats.contours += b.contours;
        stats.contour_bytes += 4 * b.contours;
        blocks.push(BlockRange { start: b.start, len: b.len });
    }
    stats.padding_dwords = p.padding;
    stats.blocks = blocks.len() as u64;
    let attributes = if palette {
        AttributeStore::Palette
    } else if o.compact6 {
        stats.attribute_bytes = 4 * base.len() as u64 + 6 * records.len() as u64;
        AttributeStore::Compact6(CompactAttributes { base, records })
    } else {
        stats.attribute_bytes = 4 * base.len() as u64 + 5 * records.len() as u64;
        let records = records.iter().map(|r| [r[0], r[1], r[2], r[3], r[4]]).collect();
        AttributeStore::Compact(CompactAttributes { base, records })
    };
    let out = Octree {
        words,
        blocks,
        root: p.blocks[0].start + NODE_ALIGN,
        depth: o.depth,
        cube: o.cube,
        attributes,
        has_contours: o.has_contours,
        stats,
        source: o.source.to_string(),
        build_options: o.build_options.to_string(),
    };
    out.validate().map_err(|e| DagError::Dag(format!("internal: the ESVO-DAG does not validate: {e}")))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{build, Attributes, BuildOptions, VoxelSet};

    fn octree(coords: &[[u32; 3]], depth: u32) -> Octree {
        let set = VoxelSet::from_coords(depth, coords.iter().copied(), Attributes::default());
        build(&set, &BuildOptions::default()).unwrap()
    }

    #[test]
    fn repeated_subtrees_are_stored_once() {
        // The same 2-voxel pattern in 8 octants of a depth-4 tree.
        let mut coords = Vec::new();
        for o in 0..8u32 {
            let (x, y, z) = ((o & 1) * 8, (o >> 1 & 1) * 8, (o >> 2) * 8);
            coords.push([x, y, z]);
            coords.push([x + 1, y + 1, z + 1]);
        }
        let o = octree(&coords, 4);
        let d = share_subtrees(&o).unwrap();
        assert_eq!(d.stats.tree_nodes, o.stats.nodes);
        assert!(d.stats.nodes < o.stats.nodes, "{} vs {}", d.stats.nodes, o.stats.nodes);
        assert_eq!(d.leaves().unwrap(), o.leaves().unwrap());
        // The strict mode of validation refuses the shared groups.
        let mut strict = d.clone();
        strict.stats.tree_nodes = 0;
        assert!(strict.validate().is_err());
    }
}
