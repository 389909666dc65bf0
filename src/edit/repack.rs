//! Repack: an octree rebuilt from its own voxels, so that the free space and the dead
//! words incremental flushes leave behind (`flush_incremental.rs`) are gone.
//!
//! The builder lays the voxels out afresh (leaves and contours kept as they are, LOD
//! values filtered again, which gives the values they had); the result is what a fresh
//! build of the same voxels gives.

use super::{flush, EditError, Overlay};
use crate::format::{AttributeStore, Octree, ValidOctree};

/// What a repack did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct RepackReport {
    /// [`memory_bytes`] before and after.
    pub bytes_before: u64,
    /// [`memory_bytes`] after.
    pub bytes_after: u64,
    /// Blocks before.
    pub blocks_before: u64,
    /// Blocks after.
    pub blocks_after: u64,
}

/// Bytes an octree holds in memory: its words and, in the compact modes, the base and
/// record arrays.
pub fn memory_bytes(t: &Octree) -> u64 {
    let attr = match &t.attributes {
        AttributeStore::Palette => 0,
        AttributeStore::Compact(c) => 4 * c.base.len() as u64 + 5 * c.records.len() as u64,
        AttributeStore::Compact6(c) => 4 * c.base.len() as u64 + 6 * c.records.len() as u64,
    };
    4 * t.words.len() as u64 + attr
}

/// Rebuild `tree` compactly (see the module comment); validated.
pub fn repack(tree: &ValidOctree) -> Result<(ValidOctree, RepackReport), EditError> {
    let out = flush(tree, &Overlay::new(tree.depth, tree.cube)?)?;
    let report = RepackReport {
        bytes_before: memory_bytes(tree),
        bytes_after: memory_bytes(&out),
        blocks_before: tree.blocks.len() as u64,
        blocks_after: out.blocks.len() as u64,
    };
    Ok((out, report))
}
