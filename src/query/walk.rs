//! The descent shared by the queries: a node of the tree (its descriptor and its cube)
//! and the reading of its children from the descriptor words (spec §2.3, §3).

use crate::abi::descriptor::{child_ptr, is_far, non_leaf_mask, valid_mask};
use crate::constants::S_MAX;
use crate::format::raycast::RaycastError;

/// Nodes a depth-first stack can hold: each pop pushes at most 8 children, one level
/// down, so 23 levels need at most 7 per level plus the last 8.
pub const STACK: usize = 7 * S_MAX as usize + 8;

/// An internal voxel: its descriptor and its cube (integer coordinates at `level`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Node {
    /// Dword index of its descriptor.
    pub desc: u32,
    pub level: u32,
    pub coords: [u32; 3],
    /// The query's bound for the subtree (a squared distance, a contact time, ...).
    pub key: f64,
}

/// The root cube.
pub fn root(desc: u32) -> Node {
    Node { desc, level: 0, coords: [0; 3], key: 0.0 }
}

#[inline(always)]
pub fn word(words: &[u32], index: u32) -> Result<u32, RaycastError> {
    words
        .get(index as usize)
        .copied()
        .ok_or(RaycastError::OutOfBounds { index: index as u64, len: words.len() })
}

/// One descriptor's children: which exist, which have descriptors, and where those are.
#[derive(Clone, Copy, Debug)]
pub struct Children {
    pub valid: u32,
    pub non_leaf: u32,
    /// Dword index of the first child descriptor (meaningless when `non_leaf == 0`).
    pub base: u32,
}

impl Children {
    /// Read the descriptor of `node`. A non-leaf child below the finest level is an error.
    #[inline(always)]
    pub fn read(words: &[u32], node: &Node) -> Result<Self, RaycastError> {
        Self::decode(words, node, word(words, node.desc)?)
    }

    /// The children of `node` from its descriptor word `x` (already read): the far
    /// pointer, if any, is the only further read.
    #[inline(always)]
    pub fn decode(words: &[u32], node: &Node, x: u32) -> Result<Self, RaycastError> {
        let (valid, non_leaf) = (valid_mask(x), non_leaf_mask(x));
        let mut base = 0;
        if non_leaf != 0 {
            if node.level + 1 >= S_MAX {
                return Err(RaycastError::TooDeep { node: node.desc });
            }
            let mut ofs = child_ptr(x);
            if is_far(x) {
                ofs = word(words, node.desc.wrapping_add(ofs.wrapping_mul(2)))?;
            }
            base = node.desc.wrapping_add(ofs.wrapping_mul(2));
        }
        Ok(Children { valid, non_leaf, base })
    }

    /// Child `c`'s descriptor (it must be a non-leaf child).
    #[inline(always)]
    pub fn desc(&self, c: u32) -> u32 {
        let rank = (self.non_leaf & ((1 << c) - 1)).count_ones();
        self.base.wrapping_add(rank * 2)
    }

    #[inline(always)]
    pub fn is_leaf(&self, c: u32) -> bool {
        (self.non_leaf >> c) & 1 == 0
    }
}

/// Integer coordinates of child `c` of the cube `coords` (one level down).
#[inline(always)]
pub fn child_coords(coords: [u32; 3], c: u32) -> [u32; 3] {
    [coords[0] * 2 + (c & 1), coords[1] * 2 + ((c >> 1) & 1), coords[2] * 2 + ((c >> 2) & 1)]
}

/// Edge of a cube at `level` in local octree units (`[0, 1)` is the root).
#[inline(always)]
pub fn edge(level: u32) -> f32 {
    f32::from_bits((127 - level.min(S_MAX)) << 23)
}

/// The cube `[lo, hi]` at `level` in local octree units (exact: dyadic).
#[inline(always)]
pub fn cell_bounds(level: u32, coords: [u32; 3]) -> ([f32; 3], [f32; 3]) {
    let e = edge(level);
    let lo = coords.map(|c| c as f32 * e);
    (lo, lo.map(|v| v + e))
}
