//! Sparse voxel DAGs: the octree with identical subtrees stored once (spec §11).
//!
//! # The SVDAG layout
//!
//! One array of `u32` words; every pointer is an absolute word index into it. The voxel
//! cube is the octree's: octree space `[1, 2)³`, depth `D` levels below the root, leaves at
//! level `D`, child index `c = x | y << 1 | z << 2` as in the ESVO layout (and in the Morton
//! code of [`crate::format::LeafVoxel`]).
//!
//! - **Interior node** (levels `0..=D-3`) with `n` children, `2n` words: word 0 is the
//!   child mask (bits 0..=7, the rest zero); words `1..=n` are the children's word indices
//!   in ascending child index; words `n+1..=2n-1` are the *prefix leaf counts* of the
//!   children of rank `1..n`: the leaf voxels below the node's preceding children (rank 0's
//!   is 0 and not stored).
//! - **Leaf brick** (level `D-2`, a 4³ block of leaves): two words, the low and high half
//!   of a 64-bit occupancy mask. Bit `b = c₁ << 3 | c₂`, where `c₁` is the child index at
//!   level `D-1` and `c₂` at level `D`: byte `c₁` of the mask is the 2³ child mask of the
//!   level-`D-1` node `c₁`, and bit order is Morton order. Its leaf count is the mask's
//!   popcount. When `D == 2` the root itself is a leaf brick.
//!
//! Identical nodes are stored once, so a node may have many parents; the graph has no
//! cycles (every pointer leads one level down).
//!
//! # Attributes
//!
//! Attributes are not shared: leaf `i` (in Morton order of the voxels, which is the
//! depth-first order with children in ascending child index) owns entry `i` of flat arrays.
//! A ray finds `i` from the path: the sum of the prefix counts of the children it takes at
//! every interior level (one add per level), plus the popcount of the brick mask below bit
//! `b`.

/// Levels an SVDAG needs at least (the leaf brick spans the two finest).
pub const MIN_DEPTH: u32 = 2;
/// Words of an interior node before its child pointers (the mask).
pub const INTERIOR_HEADER_WORDS: u32 = 1;
/// Words of a leaf brick (the 64-bit mask).
pub const BRICK_WORDS: u32 = 2;

use crate::format::Cube;

/// Words of an interior node with `children` children (mask, pointers, prefix counts).
pub const fn interior_words(children: u32) -> u32 {
    2 * children
}

/// Word index of the prefix leaf count of the child of rank `rank` (`1..children`) of the
/// interior node at `node` (wrapping: callers bound the index).
pub const fn prefix_word(node: u32, children: u32, rank: u32) -> u32 {
    node.wrapping_add(children).wrapping_add(rank)
}

/// Per-leaf attributes in leaf order.
#[derive(Clone, Debug, PartialEq)]
pub enum DagAttributes {
    /// The ESVO palette encodings: ABGR colour ([`crate::format::attrib::pack_abgr`]) and
    /// the 32-bit normal ([`crate::format::attrib::encode_raw_normal`]), one each per leaf.
    Palette {
        /// ABGR colour per leaf.
        color: Vec<u32>,
        /// Encoded normal per leaf.
        normal: Vec<u32>,
    },
    /// The compact 5-byte record (YCoCg 8:8:8, octahedral normal 2×8, material), one per leaf.
    Compact {
        /// One record per leaf.
        records: Vec<[u8; 5]>,
    },
}

/// A sparse voxel DAG in the layout above.
#[derive(Clone, Debug, PartialEq)]
pub struct Svdag {
    /// The node array.
    pub words: Vec<u32>,
    /// Word index of the root node.
    pub root: u32,
    /// Levels below the root, `MIN_DEPTH..=23`.
    pub depth: u32,
    /// Leaf voxels below the root (the length of every attribute array).
    pub leaf_count: u64,
    /// World cube mapped onto `[1, 2)³`.
    pub cube: Cube,
    /// One entry per leaf.
    pub attributes: DagAttributes,
}

pub mod build;
pub mod count_layout;
pub mod esvo;
pub mod file;
pub mod gpu_layout;
pub mod stats;
pub mod trace;
pub mod validate;

pub use build::from_source;
pub use stats::{stats, DagStats};
pub use validate::{validate, DagSummary};

use crate::format::attrib::{decode_compact, palette_attributes};
use crate::format::{Attributes, LeafVoxel};

/// Deepest SVDAG the layout describes (levels below the root, as ESVO's scale range).
pub const MAX_DEPTH: u32 = 23;

/// Errors of building and validating an SVDAG. Structural errors name the word index.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DagError {
    /// Depth outside what the builder or the layout supports.
    #[error("depth {depth} is out of range ({MIN_DEPTH}..={max})")]
    BadDepth {
        /// The depth given.
        depth: u32,
        /// The largest accepted depth.
        max: u32,
    },
    /// The voxel source yielded no voxel.
    #[error("the voxel source is empty")]
    Empty,
    /// The SVDAG stores palette values or 5-byte compact records only.
    #[error("an SVDAG stores palette or compact attributes, not compact6")]
    Compact6,
    /// Leaf counts are 32-bit words.
    #[error("{0} leaf voxels (an SVDAG holds at most 4294967295)")]
    TooManyLeaves(u64),
    /// The node array outgrew 32-bit word indices.
    #[error("more than 2^32 words of nodes")]
    TooManyWords,
    /// The source is not in strictly increasing Morton order.
    #[error("voxel source is not in strictly increasing Morton order (code {0:#x} after {1:#x})")]
    Unsorted(u64, u64),
    /// A voxel lies outside the source's grid.
    #[error("voxel Morton code {0:#x} lies outside a depth-{1} grid")]
    OutOfRange(u64, u32),
    /// The voxel source failed.
    #[error("voxel source failed: {0}")]
    Source(String),
    /// A node is malformed or disagrees with the nodes below it.
    #[error("word {word} (level {level}): {problem}")]
    Node {
        /// Word index of the node (or of the bad word).
        word: u64,
        /// Level of the node.
        level: u32,
        /// What is wrong.
        problem: String,
    },
    /// A problem of the DAG as a whole (root, counts, attribute arrays).
    #[error("{0}")]
    Dag(String),
}

impl From<crate::format::BuildError> for DagError {
    fn from(e: crate::format::BuildError) -> Self {
        use crate::format::BuildError as B;
        match e {
            B::Unsorted(a, b) => DagError::Unsorted(a, b),
            B::OutOfRange(m, d) => DagError::OutOfRange(m, d),
            B::Empty => DagError::Empty,
            B::BadDepth(depth) => DagError::BadDepth { depth, max: crate::format::MAX_DEPTH },
            other => DagError::Source(other.to_string()),
        }
    }
}

impl DagAttributes {
    /// Entries per array (the leaf count of a consistent DAG); `None` when the palette
    /// arrays differ in length.
    pub fn len(&self) -> Option<u64> {
        match self {
            DagAttributes::Palette { color, normal } => {
                (color.len() == normal.len()).then_some(color.len() as u64)
            }
            DagAttributes::Compact { records } => Some(records.len() as u64),
        }
    }

    /// Whether there are no entries.
    pub fn is_empty(&self) -> bool {
        self.len() == Some(0)
    }

    /// The attribute mode these arrays belong to.
    pub fn mode(&self) -> crate::format::AttributeMode {
        match self {
            DagAttributes::Palette { .. } => crate::format::AttributeMode::Palette,
            DagAttributes::Compact { .. } => crate::format::AttributeMode::Compact,
        }
    }

    /// Attributes of leaf `i`, decoded as the ESVO readers decode them
    /// ([`crate::format::StoredAttr::decode`]).
    pub fn decode(&self, i: usize) -> Option<Attributes> {
        match self {
            DagAttributes::Palette { color, normal } => {
                Some(palette_attributes(*color.get(i)?, *normal.get(i)?))
            }
            DagAttributes::Compact { records } => Some(decode_compact(*records.get(i)?)),
        }
    }

    /// Bytes the arrays take.
    pub fn bytes(&self) -> u64 {
        match self {
            DagAttributes::Palette { color, normal } => 4 * (color.len() + normal.len()) as u64,
            DagAttributes::Compact { records } => 5 * records.len() as u64,
        }
    }
}

/// Every leaf voxel of a validated DAG in Morton order, with its attributes decoded
/// (leaf `i` takes entry `i` of the arrays). A DAG that fails [`validate`] gives an error,
/// never a panic.
pub fn expand(d: &Svdag) -> Result<Vec<LeafVoxel>, DagError> {
    validate(d)?;
    let mut out = Vec::with_capacity(usize::try_from(d.leaf_count).unwrap_or(0));
    for_each_leaf(d, |morton| {
        let attr = d.attributes.decode(out.len()).unwrap_or_default();
        out.push(LeafVoxel { morton, attr });
    });
    Ok(out)
}

/// Visit the Morton codes of the leaves of a validated DAG in order (depth-first, children
/// in ascending child index). Words out of range end a branch instead of panicking.
pub fn for_each_leaf(d: &Svdag, mut f: impl FnMut(u64)) {
    let w = |i: u64| d.words.get(i as usize).copied().unwrap_or(0);
    let brick_level = d.depth.saturating_sub(2);
    // (node word, level, Morton prefix, next child index)
    let mut stack: Vec<(u32, u32, u64, u32)> = vec![(d.root, 0, 0, 0)];
    while let Some(&(n, level, code, next)) = stack.last() {
        if level >= brick_level {
            let mask = w(n as u64) as u64 | (w(n as u64 + 1) as u64) << 32;
            let mut m = mask;
            while m != 0 {
                let b = m.trailing_zeros() as u64;
                f(code << 6 | b);
                m &= m - 1;
            }
            stack.pop();
            continue;
        }
        let mask = w(n as u64) & 0xFF;
        let mut c = next;
        while c < 8 && mask & (1 << c) == 0 {
            c += 1;
        }
        if c >= 8 || stack.len() > MAX_DEPTH as usize {
            stack.pop();
            continue;
        }
        if let Some(top) = stack.last_mut() {
            top.3 = c + 1;
        }
        let rank = (mask & ((1 << c) - 1)).count_ones() as u64;
        let child = w(n as u64 + INTERIOR_HEADER_WORDS as u64 + rank);
        stack.push((child, level + 1, code << 3 | c as u64, 0));
    }
}
