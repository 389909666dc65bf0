//! Flush: the octree with the overlay merged, as a voxel source for the builder.
//!
//! [`MergedSource`] walks the octree in pre-order and the overlay's bricks in key order
//! together (both are Morton order, see `overlay.rs`):
//!
//! - a node whose cube meets no edited brick is passed on as it is: leaves at any level
//!   with their attributes (re-encoded exactly, `exact.rs`) and contours, internal nodes
//!   with their contours;
//! - an internal node whose cube holds an edited brick is dropped: its contour no longer
//!   describes what is inside, and the builder recreates the node from its leaves;
//! - a leaf above full depth that holds an edited brick is split into its eight children,
//!   recursively, until the parts are outside every brick or inside one;
//! - the voxels inside an edited brick are resolved voxel by voxel (octree ∘ overlay,
//!   [`super::VoxelEdit::resolve`]) and passed on as full-depth leaves without contours.
//!
//! The builder recomputes every internal voxel's filtered (LOD) attributes from its
//! children, so the LOD values along every edited path are rebuilt; contours survive
//! outside the edited bricks and are dropped for the nodes that contain one.

use super::exact::base_attributes;
use super::overlay::{Overlay, BRICK_VOXELS};
use crate::format::{Attributes, BuildError, SourceNode, ValidOctree, VoxelSource};

/// The octree ∘ overlay as a builder source (see the module comment).
pub struct MergedSource<'a> {
    base: &'a ValidOctree,
    overlay: &'a Overlay,
    keys: Vec<u64>,
}

impl<'a> MergedSource<'a> {
    /// The merge of `overlay` into `base` (same depth; checked by the caller).
    pub fn new(base: &'a ValidOctree, overlay: &'a Overlay) -> Self {
        Self { base, overlay, keys: overlay.keys_sorted() }
    }
}

pub(super) type Sink<'s> = &'s mut dyn FnMut(SourceNode) -> Result<(), BuildError>;

/// The streaming merge state (also used for one subtree by the incremental flush).
pub(super) struct Merge<'a, 's> {
    depth: u32,
    overlay: &'a Overlay,
    keys: &'a [u64],
    /// Next brick not yet emitted.
    next: usize,
    /// The octree's voxels gathered for brick `keys[next]`.
    gathered: Vec<Option<Attributes>>,
    sink: Sink<'s>,
}

impl<'a, 's> Merge<'a, 's> {
    /// A merge of the bricks `keys` (sorted) of `overlay`, emitting into `sink`.
    pub(super) fn new(depth: u32, overlay: &'a Overlay, keys: &'a [u64], sink: Sink<'s>) -> Self {
        Self { depth, overlay, keys, next: 0, gathered: vec![None; BRICK_VOXELS], sink }
    }

    /// Full-depth Morton range `[lo, hi)` of a node.
    fn range(&self, level: u32, code: u64) -> (u64, u64) {
        let s = 3 * (self.depth - level);
        (code << s, (code + 1) << s)
    }

    /// Emit every brick that ends at or before `lo`.
    pub(super) fn advance(&mut self, lo: u64) -> Result<(), BuildError> {
        while let Some(&key) = self.keys.get(self.next) {
            if (key + 1) << 9 > lo {
                break;
            }
            self.emit_brick(key)?;
            self.next += 1;
        }
        Ok(())
    }

    fn emit_brick(&mut self, key: u64) -> Result<(), BuildError> {
        let grid_codes = 1u64 << (3 * self.depth);
        if let Some(brick) = self.overlay.brick(key) {
            for i in 0..BRICK_VOXELS {
                let code = key << 9 | i as u64;
                if code >= grid_codes {
                    break;
                }
                if let Some(attr) = brick.get(i).resolve(self.gathered[i]) {
                    (self.sink)(SourceNode { level: self.depth, code, leaf: Some(attr), contour: None })?;
                }
            }
        }
        self.gathered.iter_mut().for_each(|g| *g = None);
        Ok(())
    }

    /// Does the node's range meet the next brick? (Call after `advance(lo)`.)
    fn meets_brick(&self, hi: u64) -> bool {
        self.keys.get(self.next).is_some_and(|&k| k << 9 < hi)
    }

    /// Pass on one node of the octree (pre-order), merged with the bricks it meets.
    pub(super) fn node(&mut self, n: SourceNode) -> Result<(), BuildError> {
        let (lo, hi) = self.range(n.level, n.code);
        self.advance(lo)?;
        if !self.meets_brick(hi) {
            return (self.sink)(n);
        }
        let Some(attr) = n.leaf else {
            // An internal node around an edit: implied by its leaves, contour dropped.
            return Ok(());
        };
        if hi - lo <= BRICK_VOXELS as u64 {
            // Inside the brick: gather for the per-voxel merge.
            for code in lo..hi {
                self.gathered[(code & 511) as usize] = Some(attr);
            }
            return Ok(());
        }
        // A leaf larger than a brick: split it.
        for c in 0..8 {
            self.node(SourceNode {
                level: n.level + 1,
                code: n.code << 3 | c,
                leaf: Some(attr),
                contour: None,
            })?;
        }
        Ok(())
    }
}

impl VoxelSource for MergedSource<'_> {
    fn depth(&self) -> u32 {
        self.base.depth
    }

    fn visit(
        &self,
        sink: &mut dyn FnMut(crate::format::LeafVoxel) -> Result<(), BuildError>,
    ) -> Result<(), BuildError> {
        let depth = self.base.depth;
        self.visit_nodes(&mut |n| {
            let Some(attr) = n.leaf else { return Ok(()) };
            let s = 3 * (depth - n.level);
            for i in 0..1u64 << s {
                sink(crate::format::LeafVoxel { morton: n.code << s | i, attr })?;
            }
            Ok(())
        })
    }

    fn visit_nodes(
        &self,
        sink: &mut dyn FnMut(SourceNode) -> Result<(), BuildError>,
    ) -> Result<(), BuildError> {
        let mut m = Merge::new(self.base.depth, self.overlay, &self.keys, sink);
        let mut failed: Result<(), BuildError> = Ok(());
        let base = self.base;
        base.for_each_voxel(|v| {
            if failed.is_err() {
                return;
            }
            let contour = match base.contour_word(v.node, v.child) {
                Ok(c) => c,
                Err(e) => {
                    failed = Err(BuildError::Source(e.to_string()));
                    return;
                }
            };
            if !v.leaf && contour.is_none() {
                return;
            }
            let leaf = v.leaf.then(|| v.attr.map(|a| base_attributes(&a)).unwrap_or_default());
            failed = m.node(SourceNode { level: v.level, code: v.morton, leaf, contour });
        })
        .map_err(|e| BuildError::Source(e.to_string()))?;
        failed?;
        m.advance(u64::MAX)
    }
}
