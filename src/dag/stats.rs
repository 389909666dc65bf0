//! Counts of a DAG for `esvo info` and the compression table: nodes per level before and
//! after merging, the size of the same voxels as ESVO descriptors, and of the 2³-leaf
//! alternative to the 4³ bricks.

use super::validate::validate_nodes;
use super::{interior_words, validate, DagError, Svdag, INTERIOR_HEADER_WORDS};
use serde::Serialize;

/// Sizes and counts of a valid DAG.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DagStats {
    /// Levels below the root.
    pub depth: u32,
    /// Leaf voxels.
    pub leaf_count: u64,
    /// Words of the node array.
    pub words: u64,
    /// Unique (stored) nodes per level `0..=depth − 2` (the last entry: bricks).
    pub unique_per_level: Vec<u64>,
    /// Nodes per level `0..=depth − 1` of the octree the DAG stands for (before merging).
    pub tree_per_level: Vec<u64>,
    /// Bytes of the node array.
    pub dag_bytes: u64,
    /// Bytes of the attribute arrays.
    pub attribute_bytes: u64,
    /// Bytes the same voxels take as ESVO child descriptors (8 bytes per internal node of
    /// the tree, levels `0..=depth − 1`; page headers and far pointers not counted).
    pub esvo_descriptor_bytes: u64,
    /// Distinct 2³ masks at level `depth − 1` (the leaves of the 2³ alternative).
    pub unique_2x2x2: u64,
    /// Bytes of the same DAG with 2³ leaves: level `depth − 2` becomes interior nodes
    /// (mask, pointers, prefix counts) pointing to one word per distinct 2³ mask.
    pub bytes_2x2x2: u64,
    /// Bytes of the node array in the layout without prefix counts (an interior node as
    /// its mask, its own leaf count and the pointers: `2 + n` words instead of `2n`), the
    /// cost of the one-add-per-level leaf index.
    pub bytes_without_prefix_counts: u64,
}

impl DagStats {
    /// Node-array bits per leaf voxel.
    pub fn bits_per_leaf(&self) -> f64 {
        if self.leaf_count == 0 {
            return 0.0;
        }
        self.dag_bytes as f64 * 8.0 / self.leaf_count as f64
    }
}

/// Count a DAG (validated first: an invalid one gives its error).
pub fn stats(d: &Svdag) -> Result<DagStats, DagError> {
    validate(d)?;
    let mut s = geometry_stats(&d.words, d.root, d.depth, d.leaf_count)?;
    s.attribute_bytes = d.attributes.bytes();
    Ok(s)
}

/// [`stats`] of the nodes alone (`attribute_bytes` is left 0).
pub fn geometry_stats(words: &[u32], root: u32, depth: u32, leaf_count: u64) -> Result<DagStats, DagError> {
    let summary = validate_nodes(words, root, depth, leaf_count)?;
    let w = |i: u32| words[i as usize];
    let brick_level = depth - 2;
    let mut tree_per_level = vec![0u64; depth as usize];
    // The unique nodes of one level with their multiplicity in the tree, sorted by word.
    let mut level: Vec<(u32, u64)> = vec![(root, 1)];
    // Words the layout without prefix counts takes beyond this one (2 + n against 2n).
    let mut count_layout_extra: i64 = 0;
    for l in 0..brick_level {
        tree_per_level[l as usize] = level.iter().map(|&(_, m)| m).sum();
        let mut next: Vec<(u32, u64)> = Vec::new();
        for &(at, m) in &level {
            let n = (w(at) & 0xFF).count_ones();
            count_layout_extra += 2 - n as i64;
            for k in 0..n {
                next.push((w(at + INTERIOR_HEADER_WORDS + k), m));
            }
        }
        next.sort_unstable_by_key(|&(p, _)| p);
        level = Vec::with_capacity(next.len());
        for (p, m) in next {
            match level.last_mut() {
                Some((q, sum)) if *q == p => *sum += m,
                _ => level.push((p, m)),
            }
        }
    }
    let mut seen_bytes = [false; 256];
    let mut alt_brick_words = 0u64;
    let (mut tree_bricks, mut tree_fine) = (0u64, 0u64);
    for &(at, m) in &level {
        let mask = w(at) as u64 | (w(at + 1) as u64) << 32;
        let bytes = mask.to_le_bytes();
        let nz = bytes.iter().filter(|&&b| b != 0).count() as u64;
        for &b in &bytes {
            seen_bytes[b as usize] = true;
        }
        tree_bricks += m;
        tree_fine += m * nz;
        alt_brick_words += interior_words(nz as u32) as u64;
    }
    tree_per_level[brick_level as usize] = tree_bricks;
    tree_per_level[brick_level as usize + 1] = tree_fine;
    let unique_2x2x2 = seen_bytes[1..].iter().filter(|&&s| s).count() as u64;
    let bricks = level.len() as u64;
    let words = words.len() as u64;
    Ok(DagStats {
        depth,
        leaf_count,
        words,
        unique_per_level: summary.nodes_per_level,
        esvo_descriptor_bytes: 8 * tree_per_level.iter().sum::<u64>(),
        tree_per_level,
        dag_bytes: 4 * words,
        attribute_bytes: 0,
        unique_2x2x2,
        bytes_2x2x2: 4 * (words - 2 * bricks + alt_brick_words + unique_2x2x2),
        bytes_without_prefix_counts: 4 * (words as i64 + count_layout_extra) as u64,
    })
}
