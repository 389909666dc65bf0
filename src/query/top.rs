//! A dense table of one upper level: for every cell of the grid at level `k`, where a
//! descent from the root ends up there (the cell's descriptor, an empty slot, or a leaf
//! above `k`). A point descent then starts `k` levels down with one load from a small,
//! cache-resident table instead of `k` dependent loads from the descriptors; the answers
//! are those of the full descent.

use super::walk::{self, Children, Node};
use super::{Query, QueryError, VoxelRef};
use crate::format::raycast::RaycastError;

/// The level [`TopLevels::new`] tabulates by default: 64³ cells, 1 MiB.
pub const DEFAULT_LEVEL: u32 = 6;

/// Deepest level a table may have (8: 2^24 cells, 64 MiB).
pub const MAX_LEVEL: u32 = 8;

/// A cell whose path meets an empty slot at or above level `k`.
const EMPTY: u32 = u32::MAX;
/// A cell inside a leaf above level `k`: the low bits index [`TopLevels::leaves`].
const LEAF: u32 = 0x8000_0000;

/// What the table says about the cell of a point (see [`TopLevels::start`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Start {
    /// The point's path meets an empty slot at or above the table's level.
    Empty,
    /// The point lies in this leaf (at or above the table's level).
    Leaf(VoxelRef),
    /// The descriptor of the point's voxel at the table's level: the descent goes on there.
    Node(u32),
}

/// The dense table of one level of one tree, for [`Query::with_top`].
#[derive(Clone, Debug)]
pub struct TopLevels {
    level: u32,
    /// Per cell, `x + y·2^k + z·2^2k`: a descriptor index, [`EMPTY`], or [`LEAF`] | slot.
    cells: Vec<u32>,
    /// Leaves above the table's level: parent descriptor, level and child index.
    leaves: Vec<(u32, u32, u32)>,
    /// The words it was built from (address, length and root), so that it is never used
    /// on another tree.
    words: (usize, usize),
    root: u32,
}

impl TopLevels {
    /// The table of `level` (1..=[`MAX_LEVEL`]) for the tree of `q`. Reads every
    /// descriptor above `level`: malformed words give an error here.
    pub fn new(q: &Query, level: u32) -> Result<Self, QueryError> {
        if !(1..=MAX_LEVEL).contains(&level) {
            return Err(QueryError::BadInput(format!(
                "top table level {level} is out of range (1..={MAX_LEVEL})"
            )));
        }
        let words = q.words();
        if words.len() >= LEAF as usize {
            return Err(QueryError::BadInput("the tree is too large for a top table (2^31 words)".into()));
        }
        let mut t = TopLevels {
            level,
            cells: vec![EMPTY; 1 << (3 * level)],
            leaves: Vec::new(),
            words: (words.as_ptr() as usize, words.len()),
            root: q.root(),
        };
        walk::word(words, q.root())?;
        t.fill(words, walk::root(q.root()))?;
        Ok(t)
    }

    /// The tabulated level.
    pub fn level(&self) -> u32 {
        self.level
    }

    /// Bytes the table holds.
    pub fn bytes(&self) -> usize {
        self.cells.len() * 4 + self.leaves.len() * 12
    }

    /// Was the table built on these very words (the same slice) and root?
    pub fn fits(&self, words: &[u32], root: u32) -> bool {
        self.root == root && self.words == (words.as_ptr() as usize, words.len())
    }

    fn fill(&mut self, words: &[u32], node: Node) -> Result<(), RaycastError> {
        let ch = Children::read(words, &node)?;
        let level = node.level + 1;
        let mut valid = ch.valid;
        while valid != 0 {
            let c = valid.trailing_zeros();
            valid &= valid - 1;
            let coords = walk::child_coords(node.coords, c);
            if ch.is_leaf(c) {
                let entry = LEAF | self.leaves.len() as u32;
                self.leaves.push((node.desc, level, c));
                let span = 1u32 << (self.level - level);
                let first = coords.map(|v| v * span);
                for z in first[2]..first[2] + span {
                    for y in first[1]..first[1] + span {
                        for x in first[0]..first[0] + span {
                            let i = self.index([x, y, z]);
                            self.cells[i] = entry;
                        }
                    }
                }
                continue;
            }
            let desc = ch.desc(c);
            // Checked here, so that every stored index is a readable word below 2^31.
            walk::word(words, desc)?;
            if level == self.level {
                let i = self.index(coords);
                self.cells[i] = desc;
            } else {
                self.fill(words, Node { desc, level, coords, key: 0.0 })?;
            }
        }
        Ok(())
    }

    #[inline(always)]
    fn index(&self, c: [u32; 3]) -> usize {
        (c[0] | c[1] << self.level | c[2] << (2 * self.level)) as usize
    }

    /// Where the descent of the point with mantissas `m` (spec §1: the low 23 bits of
    /// each octree coordinate) stands at the table's level.
    #[inline(always)]
    pub fn start(&self, m: [u32; 3]) -> Start {
        let s = crate::constants::S_MAX - self.level;
        self.start_cell(m.map(|v| v >> s))
    }

    /// Where a descent into `cell` (integer coordinates at the table's level, each below
    /// `2^level`) stands at the table's level.
    #[inline(always)]
    pub fn start_cell(&self, cell: [u32; 3]) -> Start {
        let e = self.cells[self.index(cell)];
        if e == EMPTY {
            Start::Empty
        } else if e & LEAF != 0 {
            let (node, level, child) = self.leaves[(e & !LEAF) as usize];
            let up = self.level - level;
            Start::Leaf(VoxelRef { level, coords: cell.map(|v| v >> up), node, child, leaf: true })
        } else {
            Start::Node(e)
        }
    }
}

/// Mantissa bits of an octree-space point (spec §1), or `None` outside `[1, 2)^3`.
#[inline(always)]
pub fn mantissas(p: [f32; 3]) -> Option<[u32; 3]> {
    p.iter().all(|v| (1.0..2.0).contains(v)).then(|| p.map(|v| v.to_bits() - 0x3F80_0000))
}

/// The point descent of `format::query::locate` from descriptor `node` at `level` (the
/// voxel at `level - 1` on the path of `m`) down to `max_level`: the voxel that makes the
/// point occupied, or `None` at an empty slot.
#[inline(always)]
pub fn descend(
    words: &[u32],
    mut node: u32,
    first: u32,
    m: [u32; 3],
    max_level: u32,
) -> Result<Option<VoxelRef>, RaycastError> {
    use crate::abi::descriptor::{child_ptr, is_far, non_leaf_mask, valid_mask};
    for level in first..=max_level.min(crate::constants::S_MAX) {
        let s = crate::constants::S_MAX - level;
        let c = ((m[0] >> s) & 1) | ((m[1] >> s) & 1) << 1 | ((m[2] >> s) & 1) << 2;
        let x = walk::word(words, node)?;
        if (valid_mask(x) >> c) & 1 == 0 {
            return Ok(None);
        }
        let leaf = (non_leaf_mask(x) >> c) & 1 == 0;
        if leaf || level == max_level {
            return Ok(Some(VoxelRef { level, coords: m.map(|v| v >> s), node, child: c, leaf }));
        }
        let mut ofs = child_ptr(x);
        if is_far(x) {
            ofs = walk::word(words, node.wrapping_add(ofs.wrapping_mul(2)))?;
        }
        let rank = (non_leaf_mask(x) & ((1 << c) - 1)).count_ones();
        node = node.wrapping_add(ofs.wrapping_add(rank).wrapping_mul(2));
    }
    Ok(None)
}
