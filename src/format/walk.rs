//! Reading an octree back the way a reader does: descriptors through the shifted masks,
//! near and far pointers, and attributes through the §4.6 chain (palette) or the compact
//! arrays. [`Octree::validate`] checks the invariants of §2.2 and the page rules of §4.

use super::attrib::{decode_compact, palette_attributes};
use super::block::{chain, lookup_palette, LookupError, ATTACH_DATA_OFS, NODE_ALIGN};
use super::descriptor::{child_base, shifted, AddressError};
use super::voxel::Attributes;
use super::{AttributeStore, Octree};
use crate::abi::descriptor::{child_ptr, contour_ptr, non_leaf_mask, valid_mask};
use crate::constants::{
    ATTACH_SLOT_ATTRIB, ATTACH_TYPE_CONTOUR, ATTACH_TYPE_PALETTE, ATTACH_TYPE_VOID, DESC_FAR_BIT,
    NUM_ATTACH_SLOTS, PAGE_DWORDS, S_MAX,
};

/// AO attachment type (spec §5.1); allowed in slot 2 by validation.
const ATTACH_TYPE_AO: u32 = 10;

/// The attributes of one voxel exactly as stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StoredAttr {
    /// Palette value: ABGR colour and raw normal words.
    Palette {
        /// ABGR colour word.
        colour: u32,
        /// Raw 32-bit normal word (spec §5.3).
        normal: u32,
    },
    /// Compact 5-byte record.
    Compact([u8; 5]),
    /// 6-byte record (`compact6`).
    Compact6([u8; 6]),
}

impl StoredAttr {
    /// Decode to [`Attributes`]: palette colour exactly and the normal normalised
    /// (material 0: the palette stores none); compact through its codec (alpha 255).
    pub fn decode(&self) -> Attributes {
        match *self {
            StoredAttr::Palette { colour, normal } => palette_attributes(colour, normal),
            StoredAttr::Compact(r) => decode_compact(r),
            StoredAttr::Compact6(r) => super::attrib::decode_compact6(r),
        }
    }
}

/// One occupied voxel met during a walk (internal or leaf).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct VoxelRef {
    /// Morton code of the voxel's integer coordinate at its level.
    pub morton: u64,
    /// Level below the root (1 = a child of the root); scale is `23 − level`.
    pub level: u32,
    /// Dword index of the parent descriptor (where the attributes are looked up).
    pub node: u32,
    /// Child index within the parent.
    pub child: u32,
    /// Whether the voxel is a leaf (no descriptor of its own).
    pub leaf: bool,
    /// Its attributes, `None` when the parent stores no value for it.
    pub attr: Option<StoredAttr>,
}

/// Errors of reading the words.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WalkError {
    #[error(transparent)]
    /// A child pointer could not be followed.
    Address(#[from] AddressError),
    #[error(transparent)]
    /// The attribute chain could not be read.
    Lookup(#[from] LookupError),
    #[error("descriptor at dword {0} lies outside the buffer")]
    /// A descriptor lies outside the words.
    OutOfBounds(u32),
    #[error("the tree is deeper than {0} levels at dword {1}")]
    /// The tree is deeper than its declared depth (depth, dword).
    TooDeep(u32, u32),
    #[error("compact attributes missing or too short for the descriptor at dword {0}")]
    /// The compact arrays hold no record for the descriptor.
    Compact(u32),
}

/// A broken invariant found by [`Octree::validate`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ValidateError {
    #[error(transparent)]
    /// The words cannot be read.
    Walk(#[from] WalkError),
    #[error("the octree has no blocks")]
    /// No blocks at all.
    NoBlocks,
    #[error("block {0} starts at dword {1}, not a multiple of 2048, or overlaps its neighbour")]
    /// A block starts off a page boundary or overlaps the previous one (block, start).
    BlockPlacement(usize, u32),
    #[error("block {0}: {1}")]
    /// A block's BlockInfo or AttachInfos are wrong (block, problem).
    BlockInfo(usize, String),
    #[error("page header at dword {0} reads {1}, expected {2}")]
    /// A page header points elsewhere than its BlockInfo (dword, read, expected).
    PageHeader(u32, u32, u32),
    #[error("root is at dword {0}, expected {1}")]
    /// The root is not the first descriptor of block 0 (found, expected).
    Root(u32, u32),
    #[error("descriptor at dword {0} is misplaced: {1}")]
    /// A descriptor lies where no descriptor may (dword, why).
    Placement(u32, &'static str),
    #[error("descriptor at dword {0} breaks §2.2: {1}")]
    /// A descriptor breaks an invariant of spec §2.2 (dword, which).
    Invariant(u32, &'static str),
    #[error("sibling group at dword {0} ({1} descriptors) straddles a page")]
    /// A sibling group crosses a page boundary (dword, descriptors).
    GroupStraddles(u32, u32),
    #[error("far slot of the descriptor at dword {0}: {1}")]
    /// A far slot is misplaced or points badly (dword of its descriptor, why).
    FarSlot(u32, &'static str),
    #[error("dword {0} is used twice (descriptor or far slot)")]
    /// A dword is claimed twice.
    Overlap(u32),
    #[error("dword {0} of a node area is neither descriptor, far slot nor header but not zero")]
    /// A node-area dword that nothing uses is not zero.
    Garbage(u32),
    #[error("dword {0} lies in free space (outside every block) but is not zero")]
    /// A dword outside every block (free space, spec §4.9) is not zero, or a compact base
    /// entry of a free qword slot is not `u32::MAX`.
    FreeSpace(u32),
    #[error("attribute of child {1} of the descriptor at dword {0}: {2}")]
    /// A child's attributes cannot be read (descriptor, child, why).
    Attribute(u32, u32, &'static str),
    #[error("contour words of the descriptor at dword {0} lie outside its block's contour data")]
    /// Contour words lie outside the block's contour data.
    Contour(u32),
    #[error("depth {0} is out of range (1..={max})", max = S_MAX)]
    /// Depth outside `1..=23`.
    Depth(u32),
    #[error("{0} words do not fit 32-bit dword indices")]
    /// More words than 32-bit indices reach.
    TooManyWords(usize),
    #[error("compact base has {0} entries, the words have {1} qword slots")]
    /// The compact base does not have one entry per qword slot (entries, slots).
    CompactBase(usize, usize),
    #[error("palette {what} of the descriptor at dword {node} lies at dword {at}, outside block {block}")]
    /// A palette node or its values lie outside the descriptor's block.
    Palette {
        /// Dword of the descriptor.
        node: u32,
        /// `node` or `values`.
        what: &'static str,
        /// Dword where it lies.
        at: u64,
        /// The descriptor's block.
        block: usize,
    },
}

/// What [`Octree::validate`] counted on its walk (every descriptor visited once).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ValidSummary {
    /// Descriptors (internal voxels, root included).
    pub nodes: u64,
    /// Leaf voxels.
    pub leaves: u64,
    /// Far pointers in use.
    pub far_pointers: u64,
    /// Deepest leaf level below the root.
    pub max_level: u32,
}

/// An octree that passed [`Octree::validate`]: the only way to make one, and it cannot be
/// changed afterwards (it derefs to `&Octree` only). Hosts that hand untrusted trees to a
/// GPU take this, so that validation happens once per load and cannot be skipped.
#[derive(Clone, Debug, PartialEq)]
pub struct ValidOctree {
    octree: Octree,
    summary: ValidSummary,
}

impl ValidOctree {
    /// What validation counted.
    pub fn summary(&self) -> ValidSummary {
        self.summary
    }
    /// The octree, giving up the guarantee.
    pub fn into_inner(self) -> Octree {
        self.octree
    }
}

impl std::ops::Deref for ValidOctree {
    type Target = Octree;
    fn deref(&self) -> &Octree {
        &self.octree
    }
}

/// What the validation walk has claimed: one mark per dword (descriptors and far slots)
/// and, in the DAG-aware mode, the sibling groups checked (first dword → size, level).
struct Marks {
    used: Vec<bool>,
    groups: Option<std::collections::HashMap<u32, (u32, u32)>>,
}

struct BlockGeom {
    start: u32,
    /// One past the block's last dword.
    end: u32,
    bio: u32,
    /// Absolute dword range of the contour data (slot 0), empty when void.
    contours: std::ops::Range<u32>,
}

impl Octree {
    /// Attributes of child `c` of the descriptor at dword `n`, as stored.
    pub fn stored_attr(&self, n: u32, c: u32) -> Result<Option<StoredAttr>, WalkError> {
        match &self.attributes {
            AttributeStore::Palette => Ok(lookup_palette(&self.words, n, c)?
                .map(|(colour, normal)| StoredAttr::Palette { colour, normal })),
            AttributeStore::Compact(ca) => Ok(self
                .compact_index(&ca.base, n, c)?
                .map(|i| ca.records.get(i).copied().map(StoredAttr::Compact).ok_or(WalkError::Compact(n)))
                .transpose()?),
            AttributeStore::Compact6(ca) => Ok(self
                .compact_index(&ca.base, n, c)?
                .map(|i| ca.records.get(i).copied().map(StoredAttr::Compact6).ok_or(WalkError::Compact(n)))
                .transpose()?),
        }
    }

    /// The record index of child `c` of the descriptor at dword `n` in a compact store
    /// (`None` when the child is not valid).
    fn compact_index(&self, base: &[u32], n: u32, c: u32) -> Result<Option<usize>, WalkError> {
        let x = *self.words.get(n as usize).ok_or(WalkError::OutOfBounds(n))?;
        if !shifted(x, c).valid {
            return Ok(None);
        }
        let b = *base.get(n as usize / 2).ok_or(WalkError::Compact(n))?;
        if b == u32::MAX {
            return Err(WalkError::Compact(n));
        }
        let i = b as u64 + (valid_mask(x) & ((1 << (c & 7)) - 1)).count_ones() as u64;
        usize::try_from(i).map(Some).map_err(|_| WalkError::Compact(n))
    }

    /// The contour word of child `c` of the descriptor at dword `n` (§2.3):
    /// `words[n + (y >> 8) + popc(contourMask & ((1 << c) − 1))]`, read through the
    /// shifted y as the ray cast does. `None` when the child has no contour.
    pub fn contour_word(&self, n: u32, c: u32) -> Result<Option<u32>, WalkError> {
        let y = *self.words.get(n as usize + 1).ok_or(WalkError::OutOfBounds(n))?;
        let m = y << (7 - (c & 7));
        if m & 0x80 == 0 {
            return Ok(None);
        }
        let i = n as u64 + contour_ptr(y) as u64 + (m & 0x7F).count_ones() as u64;
        let i = u32::try_from(i).map_err(|_| WalkError::OutOfBounds(u32::MAX))?;
        Ok(Some(*self.words.get(i as usize).ok_or(WalkError::OutOfBounds(i))?))
    }

    /// Visit every occupied voxel (internal voxels and leaves) in depth-first child order,
    /// reading the words as the ray cast does.
    pub fn for_each_voxel(&self, mut f: impl FnMut(&VoxelRef)) -> Result<(), WalkError> {
        self.walk_from(self.root, 0, 0, &mut |v| {
            f(v);
            Ok(())
        })
    }

    /// Visit every leaf voxel in Morton order.
    pub fn for_each_leaf(&self, mut f: impl FnMut(&VoxelRef)) -> Result<(), WalkError> {
        self.for_each_voxel(|v| {
            if v.leaf {
                f(v)
            }
        })
    }

    /// All leaves as `(morton, attributes as stored)`, in Morton order.
    pub fn leaves(&self) -> Result<Vec<(u64, Option<StoredAttr>)>, WalkError> {
        let mut out = Vec::new();
        self.for_each_leaf(|v| out.push((v.morton, v.attr)))?;
        Ok(out)
    }

    fn walk_from(
        &self,
        n: u32,
        level: u32,
        code: u64,
        f: &mut dyn FnMut(&VoxelRef) -> Result<(), WalkError>,
    ) -> Result<(), WalkError> {
        if level >= S_MAX {
            return Err(WalkError::TooDeep(S_MAX, n));
        }
        let x = *self.words.get(n as usize).ok_or(WalkError::OutOfBounds(n))?;
        let needs_base = non_leaf_mask(x) != 0;
        let base = if needs_base { child_base(&self.words, n)? } else { 0 };
        for c in 0..8u32 {
            let s = shifted(x, c);
            if !s.valid {
                continue;
            }
            let v = VoxelRef {
                morton: code << 3 | c as u64,
                level: level + 1,
                node: n,
                child: c,
                leaf: !s.non_leaf,
                attr: self.stored_attr(n, c)?,
            };
            f(&v)?;
            if s.non_leaf {
                let child = base as u64 + 2 * s.rank as u64;
                let child = u32::try_from(child).map_err(|_| WalkError::OutOfBounds(u32::MAX))?;
                self.walk_from(child, level + 1, v.morton, f)?;
            }
        }
        Ok(())
    }

    /// Check every invariant of §2.2, the page rules of §4.4 and the block records of
    /// §4.2, and that every descriptor's attributes can be read. Also checks that every
    /// other dword of a node area (padding, unused far slots) is zero.
    ///
    /// Everything a reader (the CPU walk, the GPU ray cast and attribute fetch) follows
    /// is proven to stay inside the words and the compact arrays: page headers, BlockInfo
    /// and AttachInfo pointers, near and far child pointers, palette nodes and values,
    /// contour words, compact base and record indices. One mark per dword rejects cycles
    /// and shared children; the level bound rejects non-leaf children below the finest
    /// scale. Linear in the size of the words.
    ///
    /// An ESVO-DAG (`stats.tree_nodes ≠ 0`, spec §11.5) is checked in the DAG-aware mode:
    /// a sibling group may have several parents, if every parent reaches it at the same
    /// level with the same number of descriptors; it is checked once. Levels grow by one
    /// along every pointer and a group keeps one level, so a cycle is still an error.
    pub fn validate(&self) -> Result<ValidSummary, ValidateError> {
        let words = &self.words;
        if self.blocks.is_empty() {
            return Err(ValidateError::NoBlocks);
        }
        if self.depth == 0 || self.depth > S_MAX {
            return Err(ValidateError::Depth(self.depth));
        }
        if u32::try_from(words.len()).is_err() {
            return Err(ValidateError::TooManyWords(words.len()));
        }
        if let Some((base, _)) = self.attributes.compact_base() {
            let slots = words.len().div_ceil(2);
            if base.len() != slots {
                return Err(ValidateError::CompactBase(base.len(), slots));
            }
        }
        let mut geoms = Vec::with_capacity(self.blocks.len());
        let mut prev_end = 0u64;
        for (i, b) in self.blocks.iter().enumerate() {
            let end = b.start as u64 + b.len as u64;
            if b.start % PAGE_DWORDS != 0 || (b.start as u64) < prev_end || end > words.len() as u64 {
                return Err(ValidateError::BlockPlacement(i, b.start));
            }
            prev_end = end;
            geoms.push(self.check_block(i, b.start, b.len)?);
        }
        self.check_free_space()?;
        let expect_root = self.blocks[0].start + NODE_ALIGN;
        if self.root != expect_root {
            return Err(ValidateError::Root(self.root, expect_root));
        }
        // One mark per dword of the buffer: descriptors and far slots. An ESVO-DAG
        // (spec §11.5) may reach a sibling group from several parents: each group is then
        // checked once, and must be reached at one level with one size every time.
        let mut marks = Marks {
            used: vec![false; words.len()],
            groups: (self.stats.tree_nodes != 0).then(std::collections::HashMap::new),
        };
        let mut stack: Vec<(u32, u32)> = vec![(self.root, 0)];
        let mut summary = ValidSummary::default();
        while let Some((n, level)) = stack.pop() {
            self.check_descriptor(n, level, &geoms, &mut marks, &mut stack, &mut summary)?;
        }
        let used = marks.used;
        // Everything else in the node areas must be zero.
        for g in &geoms {
            for i in g.start..g.start + g.bio {
                let local = i - g.start;
                if local % PAGE_DWORDS < NODE_ALIGN || used[i as usize] {
                    continue;
                }
                if words[i as usize] != 0 {
                    return Err(ValidateError::Garbage(i));
                }
            }
        }
        Ok(summary)
    }

    /// [`validate`](Self::validate), keeping the proof: the token GPU hosts take.
    pub fn into_valid(self) -> Result<ValidOctree, ValidateError> {
        let summary = self.validate()?;
        Ok(ValidOctree { octree: self, summary })
    }

    /// Free space (spec §4.9): every dword outside the blocks is zero and, in the compact
    /// modes, every base entry of a qword slot wholly outside them is `u32::MAX`, so that
    /// nothing can hide between blocks.
    fn check_free_space(&self) -> Result<(), ValidateError> {
        let words = &self.words;
        let base = self.attributes.compact_base().map(|(b, _)| b);
        let mut from = 0usize;
        let ends = self.blocks.iter().map(|b| (b.start as usize, (b.start + b.len) as usize));
        for (start, end) in ends.chain(std::iter::once((words.len(), words.len()))) {
            if let Some(i) = words[from..start].iter().position(|&w| w != 0) {
                return Err(ValidateError::FreeSpace((from + i) as u32));
            }
            if let Some(b) = base {
                let slots = from.div_ceil(2)..start / 2;
                if let Some(q) = slots.clone().find(|&q| b[q] != u32::MAX) {
                    return Err(ValidateError::FreeSpace(2 * q as u32));
                }
            }
            from = end;
        }
        Ok(())
    }

    fn check_block(&self, i: usize, start: u32, len: u32) -> Result<BlockGeom, ValidateError> {
        let words = &self.words;
        let bad = |s: String| ValidateError::BlockInfo(i, s);
        if len < ATTACH_DATA_OFS + NODE_ALIGN {
            return Err(bad(format!("length {len} is too short")));
        }
        let bio = words[start as usize];
        if !bio.is_multiple_of(NODE_ALIGN)
            || bio < NODE_ALIGN
            || bio as u64 + ATTACH_DATA_OFS as u64 > len as u64
        {
            return Err(bad(format!("BlockInfo offset {bio} does not fit the block")));
        }
        let mut page = 0;
        while page < bio {
            let h = words[(start + page) as usize];
            if h != bio - page {
                return Err(ValidateError::PageHeader(start + page, h, bio - page));
            }
            if words[(start + page + 1) as usize] != 0 {
                return Err(ValidateError::PageHeader(
                    start + page + 1,
                    words[(start + page + 1) as usize],
                    0,
                ));
            }
            page += PAGE_DWORDS;
        }
        let bi = (start + bio) as usize;
        if words[bi + 2] as i32 != -(bio as i32) {
            return Err(bad(format!("blockPtr {} is not -{bio}", words[bi + 2] as i32)));
        }
        if words[bi + 3] != NUM_ATTACH_SLOTS {
            return Err(bad(format!("numAttach {} is not {NUM_ATTACH_SLOTS}", words[bi + 3])));
        }
        let allowed: [&[u32]; 3] = [
            &[ATTACH_TYPE_VOID, ATTACH_TYPE_CONTOUR],
            match self.attributes {
                AttributeStore::Palette => &[ATTACH_TYPE_PALETTE],
                AttributeStore::Compact(_) | AttributeStore::Compact6(_) => &[ATTACH_TYPE_VOID],
            },
            &[ATTACH_TYPE_VOID, ATTACH_TYPE_AO],
        ];
        let mut ptrs = [0u32; 3];
        for (s, kinds) in allowed.iter().enumerate() {
            let kind = words[bi + 4 + 2 * s];
            let ptr = words[bi + 5 + 2 * s] as i32;
            if !kinds.contains(&kind) {
                return Err(bad(format!("slot {s} has type {kind}")));
            }
            if ptr < ATTACH_DATA_OFS as i32 || ptr % 2 != 0 || bio as i64 + ptr as i64 > len as i64 {
                return Err(bad(format!("slot {s} data pointer {ptr} is outside the block or odd")));
            }
            ptrs[s] = ptr as u32;
        }
        // Contour data runs from its pointer to the next non-void slot's data (slot order,
        // §4.5), or to the block's end.
        let contour = words[bi + 4] == ATTACH_TYPE_CONTOUR;
        let next = (1..3).find(|&s| words[bi + 4 + 2 * s] != ATTACH_TYPE_VOID).map_or(len - bio, |s| ptrs[s]);
        if contour != self.has_contours {
            return Err(bad(format!(
                "slot 0 has type {} but has_contours is {}",
                words[bi + 4],
                self.has_contours
            )));
        }
        let c0 = start + bio + ptrs[0];
        let c1 = if contour { start + bio + next } else { c0 };
        if c1 < c0 {
            return Err(bad("contour data ends before it starts".into()));
        }
        Ok(BlockGeom { start, end: start + len, bio, contours: c0..c1 })
    }

    fn check_descriptor(
        &self,
        n: u32,
        level: u32,
        geoms: &[BlockGeom],
        marks: &mut Marks,
        stack: &mut Vec<(u32, u32)>,
        summary: &mut ValidSummary,
    ) -> Result<(), ValidateError> {
        let words = &self.words;
        let place = |why| ValidateError::Placement(n, why);
        let inv = |why| ValidateError::Invariant(n, why);
        if level >= self.depth.min(S_MAX) {
            return Err(WalkError::TooDeep(self.depth, n).into());
        }
        if !n.is_multiple_of(2) {
            return Err(place("odd dword"));
        }
        if n % PAGE_DWORDS < NODE_ALIGN {
            return Err(place("on a page header"));
        }
        // The page header must lead to the block that holds n.
        if n as usize >= words.len() {
            return Err(place("outside the words"));
        }
        let ch = chain(words, n, ATTACH_SLOT_ATTRIB)
            .map_err(|_| place("its page header leads outside the words"))?;
        let block =
            geoms.binary_search_by_key(&ch.block_start, |g| g.start).map_err(|_| place("no block here"))?;
        let g = &geoms[block];
        if n + 2 > g.start + g.bio {
            return Err(place("outside the node area"));
        }
        for k in [n, n + 1] {
            if std::mem::replace(&mut marks.used[k as usize], true) {
                return Err(ValidateError::Overlap(k));
            }
        }
        let (x, y) = (words[n as usize], words[n as usize + 1]);
        let valid = valid_mask(x) as u8;
        let non_leaf = x as u8;
        if valid == 0 {
            return Err(inv("validMask is 0"));
        }
        if non_leaf & !valid != 0 {
            return Err(inv("nonLeafMask is not a subset of validMask"));
        }
        if (y as u8) & !valid != 0 {
            return Err(inv("contourMask is not a subset of validMask"));
        }
        if !self.has_contours && y != 0 {
            return Err(inv("y is not 0 without contours"));
        }
        let cmask = y as u8;
        if cmask == 0 && y != 0 {
            return Err(inv("a contour pointer without contourMask"));
        }
        summary.nodes += 1;
        summary.leaves += (valid & !non_leaf).count_ones() as u64;
        if valid & !non_leaf != 0 {
            summary.max_level = summary.max_level.max(level + 1);
        }
        if cmask != 0 {
            let first = n as u64 + contour_ptr(y) as u64;
            let end = first + cmask.count_ones() as u64;
            if first < g.contours.start as u64 || end > g.contours.end as u64 {
                return Err(ValidateError::Contour(n));
            }
        }
        if non_leaf == 0 {
            if x >> 16 != 0 {
                return Err(inv("a node without internal children has a child pointer"));
            }
        } else {
            let base = child_base(words, n).map_err(WalkError::from)?;
            let num = non_leaf.count_ones();
            if x & DESC_FAR_BIT != 0 {
                let f = n + 2 * child_ptr(x);
                if f / PAGE_DWORDS != n / PAGE_DWORDS || f + 2 > g.start + g.bio {
                    return Err(ValidateError::FarSlot(n, "not in the descriptor's page"));
                }
                for k in [f, f + 1] {
                    if std::mem::replace(&mut marks.used[k as usize], true) {
                        return Err(ValidateError::Overlap(k));
                    }
                }
                if words[f as usize + 1] != 0 {
                    return Err(ValidateError::FarSlot(n, "dummy dword is not 0"));
                }
                summary.far_pointers += 1;
                let same_block = base >= g.start && base < g.start + g.bio;
                if same_block && base > n && base - n <= 0xFFFE {
                    return Err(ValidateError::FarSlot(n, "far pointer where a near one fits"));
                }
            } else if base <= n {
                return Err(inv("near pointer does not point forward"));
            }
            let end = base as u64 + 2 * num as u64 - 1;
            if end >= self.words.len() as u64 {
                return Err(ValidateError::Placement(base, "child group outside the buffer"));
            }
            if base / PAGE_DWORDS != end as u32 / PAGE_DWORDS {
                return Err(ValidateError::GroupStraddles(base, num));
            }
            let first_visit = match &mut marks.groups {
                None => true,
                Some(seen) => match seen.insert(base, (num, level + 1)) {
                    None => true,
                    Some(prev) if prev == (num, level + 1) => false,
                    Some(_) => return Err(ValidateError::Overlap(base)),
                },
            };
            if first_visit {
                for r in (0..num).rev() {
                    stack.push((base + 2 * r, level + 1));
                }
            }
        }
        // Attributes: every valid child must be readable; the builder stores all of them.
        for c in 0..8 {
            if (valid >> c) & 1 == 0 {
                continue;
            }
            match self.stored_attr(n, c) {
                Ok(Some(_)) => {}
                Ok(None) => return Err(ValidateError::Attribute(n, c, "no value")),
                Err(_) => return Err(ValidateError::Attribute(n, c, "lookup failed")),
            }
        }
        if self.attributes == AttributeStore::Palette {
            // The palette node and its values lie inside the descriptor's own block.
            let outside = |what, at: u64| ValidateError::Palette { node: n, what, at, block };
            let pn_at = ch.data as u64 + ch.q as u64;
            if pn_at < g.start as u64 || pn_at >= g.end as u64 {
                return Err(outside("node", pn_at));
            }
            let pn = words[pn_at as usize];
            if (pn as u8) & !valid != 0 {
                return Err(ValidateError::Attribute(n, 0, "attribMask is not a subset of validMask"));
            }
            let first = ch.data.wrapping_add(pn >> 8) as u64;
            let end = first + 2 * (pn as u8).count_ones() as u64;
            if first < g.start as u64 || end > g.end as u64 {
                return Err(outside("values", first));
            }
        }
        Ok(())
    }
}
