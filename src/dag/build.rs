//! The SVDAG builder (spec §11.3): a streaming bottom-up reduction of a Morton-ordered
//! voxel source, merging identical nodes level by level.
//!
//! Voxels arrive in Morton order, which is the leaf order, so one *open* node per level is
//! enough: a voxel whose brick differs from the open brick closes it (and, through its
//! parent, every open node of an earlier subtree). Closing a node looks its words up in the
//! level's hash table; a node seen before is not stored again and its parent points to the
//! first copy. Memory is therefore the unique nodes, their hash tables (one `u32` per slot)
//! and the attribute arrays (leaf order is arrival order), never the whole tree.

use super::{interior_words, DagAttributes, DagError, Svdag, BRICK_WORDS, INTERIOR_HEADER_WORDS, MIN_DEPTH};
use crate::format::attrib::{encode_compact, palette_value};
use crate::format::{AttributeMode, Attributes, BuildError, Cube, VoxelSource};
use crate::progress::Progress;

/// Voxels between two progress reports.
const PROGRESS_STEP: u64 = 1 << 16;

/// Build an SVDAG from a voxel source (visited once) in the world cube `cube`.
///
/// Depth must be `MIN_DEPTH..=format::MAX_DEPTH` (the Morton codes of a source hold 21
/// bits a coordinate; the layout itself allows 23). Progress is reported in voxels.
pub fn from_source(
    src: &dyn VoxelSource,
    cube: Cube,
    attributes: AttributeMode,
    progress: Option<&dyn Progress>,
) -> Result<Svdag, DagError> {
    let mut sink = match attributes {
        AttributeMode::Palette => DagAttributes::Palette { color: Vec::new(), normal: Vec::new() },
        AttributeMode::Compact => DagAttributes::Compact { records: Vec::new() },
        AttributeMode::Compact6 => return Err(DagError::Compact6),
    };
    let g = reduce(src, &mut sink, progress)?;
    Ok(Svdag {
        words: g.words,
        root: g.root,
        depth: g.depth,
        leaf_count: g.leaf_count,
        cube,
        attributes: sink,
    })
}

/// Where the builder puts the attributes of each leaf, in leaf order.
pub trait AttributeSink {
    /// The next leaf's attributes.
    fn push(&mut self, a: &Attributes) -> Result<(), DagError>;
}

impl AttributeSink for DagAttributes {
    fn push(&mut self, a: &Attributes) -> Result<(), DagError> {
        match self {
            DagAttributes::Palette { color, normal } => {
                let (c, n) = palette_value(a);
                color.push(c);
                normal.push(n);
            }
            DagAttributes::Compact { records } => records.push(encode_compact(a)),
        }
        Ok(())
    }
}

/// The geometry of a DAG whose attributes went to an [`AttributeSink`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Geometry {
    /// The node array.
    pub words: Vec<u32>,
    /// Word index of the root.
    pub root: u32,
    /// Levels below the root.
    pub depth: u32,
    /// Leaf voxels (attributes pushed).
    pub leaf_count: u64,
}

/// The reduction of [`from_source`], with the attributes handed to `sink` in leaf order
/// (so that they can go to disk while the nodes stay in memory).
pub fn reduce(
    src: &dyn VoxelSource,
    sink: &mut dyn AttributeSink,
    progress: Option<&dyn Progress>,
) -> Result<Geometry, DagError> {
    let depth = src.depth();
    if !(MIN_DEPTH..=crate::format::MAX_DEPTH).contains(&depth) {
        return Err(DagError::BadDepth { depth, max: crate::format::MAX_DEPTH });
    }
    if let Some(p) = progress {
        p.start("merging subtrees", 0);
    }
    let mut r = Reducer::new(depth, sink);
    // The sink can only return a `BuildError`; the real error waits here.
    let mut failed: Option<DagError> = None;
    let mut prev: Option<u64> = None;
    let visited = src.visit(&mut |v| {
        if v.morton >> (3 * depth) != 0 {
            failed = Some(DagError::OutOfRange(v.morton, depth));
        } else if let Some(p) = prev.filter(|&p| v.morton <= p) {
            failed = Some(DagError::Unsorted(v.morton, p));
        } else if let Err(e) = r.voxel(v.morton, &v.attr) {
            failed = Some(e);
        }
        if failed.is_some() {
            return Err(BuildError::Source("stopped".into()));
        }
        prev = Some(v.morton);
        if let Some(p) = progress {
            if r.leaves.is_multiple_of(PROGRESS_STEP) {
                p.advance(PROGRESS_STEP);
            }
        }
        Ok(())
    });
    if let Some(e) = failed {
        return Err(e);
    }
    visited?;
    if r.leaves == 0 {
        return Err(DagError::Empty);
    }
    let root = r.finish()?;
    Ok(Geometry { words: r.words, root, depth, leaf_count: r.leaves })
}

/// The open node of an interior level.
#[derive(Clone, Copy, Default)]
struct Open {
    code: u64,
    mask: u8,
    leaves: u64,
    children: [u32; 8],
    /// Leaves below each child.
    child_leaves: [u64; 8],
}

struct Reducer<'a> {
    depth: u32,
    words: Vec<u32>,
    /// Hash tables of the levels `0..=depth − 2` (the last one holds the bricks).
    tables: Vec<Table>,
    /// Open interior nodes of the levels `0..depth − 2`.
    open: Vec<Option<Open>>,
    /// The open brick: its code at level `depth − 2` and its mask.
    brick: Option<(u64, u64)>,
    sink: &'a mut dyn AttributeSink,
    leaves: u64,
}

impl<'a> Reducer<'a> {
    fn new(depth: u32, sink: &'a mut dyn AttributeSink) -> Self {
        let levels = (depth - 1) as usize;
        Self {
            depth,
            words: Vec::new(),
            tables: (0..levels).map(|_| Table::new()).collect(),
            open: vec![None; levels - 1],
            brick: None,
            sink,
            leaves: 0,
        }
    }

    fn voxel(&mut self, morton: u64, a: &Attributes) -> Result<(), DagError> {
        if self.leaves >= u32::MAX as u64 {
            return Err(DagError::TooManyLeaves(self.leaves + 1));
        }
        let code = morton >> 6;
        if let Some((open, mask)) = self.brick {
            if open != code {
                self.close_brick(open, mask)?;
            }
        }
        let (_, mask) = self.brick.get_or_insert((code, 0));
        *mask |= 1u64 << (morton & 63);
        self.sink.push(a)?;
        self.leaves += 1;
        Ok(())
    }

    fn close_brick(&mut self, code: u64, mask: u64) -> Result<u32, DagError> {
        self.brick = None;
        let level = (self.depth - 2) as usize;
        let ptr = self.intern(level, &[mask as u32, (mask >> 32) as u32])?;
        if level > 0 {
            self.push_child(level - 1, code, ptr, mask.count_ones() as u64)?;
        }
        Ok(ptr)
    }

    /// Add child `code` (at level `p + 1`) to the open node of level `p`, closing the open
    /// node first when it is another one.
    fn push_child(&mut self, p: usize, code: u64, ptr: u32, leaves: u64) -> Result<(), DagError> {
        let parent = code >> 3;
        if let Some(o) = self.open[p].filter(|o| o.code != parent) {
            self.close(p, o)?;
        }
        let o = self.open[p].get_or_insert(Open { code: parent, ..Open::default() });
        let c = (code & 7) as usize;
        o.mask |= 1 << c;
        o.children[c] = ptr;
        o.child_leaves[c] = leaves;
        o.leaves += leaves;
        Ok(())
    }

    fn close(&mut self, p: usize, o: Open) -> Result<u32, DagError> {
        self.open[p] = None;
        u32::try_from(o.leaves).map_err(|_| DagError::TooManyLeaves(o.leaves))?;
        // Mask, the pointers, then the prefix counts of ranks 1.. (spec §11.1).
        let children = o.mask.count_ones() as usize;
        let mut node = [0u32; 16];
        node[0] = o.mask as u32;
        let (mut rank, mut before) = (0usize, 0u64);
        for c in (0..8).filter(|c| o.mask & (1 << c) != 0) {
            node[INTERIOR_HEADER_WORDS as usize + rank] = o.children[c];
            if rank > 0 {
                // At most the node's count, which fits (checked above).
                node[children + rank] = before as u32;
            }
            before += o.child_leaves[c];
            rank += 1;
        }
        let ptr = self.intern(p, &node[..interior_words(children as u32) as usize])?;
        if p > 0 {
            self.push_child(p - 1, o.code, ptr, o.leaves)?;
        }
        Ok(ptr)
    }

    /// Close everything still open, deepest first; the last node closed is the root.
    fn finish(&mut self) -> Result<u32, DagError> {
        let (code, mask) = self.brick.ok_or(DagError::Empty)?;
        let mut root = self.close_brick(code, mask)?;
        for p in (0..self.open.len()).rev() {
            if let Some(o) = self.open[p] {
                root = self.close(p, o)?;
            }
        }
        Ok(root)
    }

    /// The word index of `node` at `level`: its first copy, or a new one.
    fn intern(&mut self, level: usize, node: &[u32]) -> Result<u32, DagError> {
        let words = &mut self.words;
        let brick = level as u32 + 2 == self.depth;
        self.tables[level].intern(words, node, brick)
    }
}

/// Words of the node stored at `at` (a brick, or an interior node by its mask).
fn node_len(words: &[u32], at: u32, brick: bool) -> usize {
    if brick {
        BRICK_WORDS as usize
    } else {
        interior_words((words[at as usize] & 0xFF).count_ones()) as usize
    }
}

fn hash(node: &[u32]) -> u64 {
    // FxHash-style: cheap and good enough for table indices (the top bits are used).
    node.iter().fold(0u64, |h, &w| (h.rotate_left(5) ^ w as u64).wrapping_mul(0x517c_c1b7_2722_0a95))
}

/// Open-addressing hash set of the nodes of one level, holding only their word indices:
/// equality is checked against the words themselves.
struct Table {
    slots: Vec<u32>,
    len: usize,
}

const EMPTY: u32 = u32::MAX;

impl Table {
    fn new() -> Self {
        Self { slots: vec![EMPTY; 16], len: 0 }
    }

    fn slot_of(&self, h: u64) -> usize {
        let bits = self.slots.len().trailing_zeros();
        (h >> (64 - bits)) as usize
    }

    fn intern(&mut self, words: &mut Vec<u32>, node: &[u32], brick: bool) -> Result<u32, DagError> {
        let mask = self.slots.len() - 1;
        let mut i = self.slot_of(hash(node));
        loop {
            let s = self.slots[i];
            if s == EMPTY {
                break;
            }
            let n = node_len(words, s, brick);
            if words[s as usize..s as usize + n] == *node {
                return Ok(s);
            }
            i = (i + 1) & mask;
        }
        let at = u32::try_from(words.len()).map_err(|_| DagError::TooManyWords)?;
        if words.len() + node.len() > u32::MAX as usize {
            return Err(DagError::TooManyWords);
        }
        words.extend_from_slice(node);
        self.slots[i] = at;
        self.len += 1;
        // Load factor at most 5/8.
        if self.len * 8 > self.slots.len() * 5 {
            self.grow(words, brick);
        }
        Ok(at)
    }

    fn grow(&mut self, words: &[u32], brick: bool) {
        let bigger = vec![EMPTY; self.slots.len() * 2];
        let old = std::mem::replace(&mut self.slots, bigger);
        let mask = self.slots.len() - 1;
        for s in old.into_iter().filter(|&s| s != EMPTY) {
            let n = node_len(words, s, brick);
            let mut i = self.slot_of(hash(&words[s as usize..s as usize + n]));
            while self.slots[i] != EMPTY {
                i = (i + 1) & mask;
            }
            self.slots[i] = s;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{morton_encode, LeafVoxel, VoxelSet};

    fn set(depth: u32, coords: &[[u32; 3]]) -> VoxelSet {
        VoxelSet::from_coords(depth, coords.iter().copied(), Attributes::default())
    }

    #[test]
    fn depth_two_root_is_a_brick() {
        let d = from_source(&set(2, &[[0, 0, 0], [3, 3, 3]]), Cube::default(), AttributeMode::Palette, None)
            .unwrap();
        assert_eq!(d.words, vec![1, 1 << 31]);
        assert_eq!((d.root, d.leaf_count), (0, 2));
    }

    #[test]
    fn identical_bricks_are_stored_once() {
        // Two bricks with the same mask under one root at depth 3.
        let d = from_source(&set(3, &[[0, 0, 0], [4, 0, 0]]), Cube::default(), AttributeMode::Compact, None)
            .unwrap();
        // brick (2 words) + root (mask, two pointers to the same brick, the second
        // child's prefix count: the first brick's one leaf).
        assert_eq!(d.words, vec![1, 0, 0b11, 0, 0, 1]);
        assert_eq!(d.root, 2);
    }

    #[test]
    fn errors_are_typed() {
        let a = Attributes::default();
        let e = from_source(&set(1, &[[0, 0, 0]]), Cube::default(), AttributeMode::Palette, None);
        assert_eq!(e, Err(DagError::BadDepth { depth: 1, max: crate::format::MAX_DEPTH }));
        let e = from_source(&set(4, &[]), Cube::default(), AttributeMode::Palette, None);
        assert_eq!(e, Err(DagError::Empty));
        struct Unsorted;
        impl VoxelSource for Unsorted {
            fn depth(&self) -> u32 {
                4
            }
            fn visit(
                &self,
                sink: &mut dyn FnMut(LeafVoxel) -> Result<(), BuildError>,
            ) -> Result<(), BuildError> {
                let a = Attributes::default();
                sink(LeafVoxel { morton: morton_encode(1, 0, 0), attr: a })?;
                sink(LeafVoxel { morton: morton_encode(0, 0, 0), attr: a })
            }
        }
        assert_eq!(
            from_source(&Unsorted, Cube::default(), AttributeMode::Palette, None),
            Err(DagError::Unsorted(0, 1))
        );
        let _ = a;
    }
}
