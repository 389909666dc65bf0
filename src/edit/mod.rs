//! Editing: a writable layer of 8³ bricks over an octree, merged into the octree on flush.
//!
//! - [`Overlay`]: the bricks, hashed by brick coordinate; [`Overlay::apply`] takes a batch
//!   of [`Edit`]s (sphere, box, voxel, stamp; union, subtract, paint) in world coordinates;
//!   voxels outside the cube are clipped and counted in the [`EditReport`].
//! - [`EditedOctree`]: an octree with an overlay; its queries ([`EditedOctree::voxel`],
//!   [`EditedOctree::occupied_world`]) answer for octree ∘ overlay, and
//!   [`EditedOctree::flush`] merges the overlay into a new, validated octree;
//!   [`EditedOctree::cast_world`] is the reference ray cast of octree ∘ overlay.
//!
//! Everything here is GPU-free. The format of what is edited, and what a flush keeps,
//! is described in `docs/EDITING.md`.

pub mod brush;
mod exact;
pub mod flush;
pub mod flush_incremental;
pub mod freelist;
pub mod gpu;
pub mod overlay;
pub mod raycast;
pub mod repack;

pub use brush::{Edit, Op, Shape, Stamp, MAX_BRUSH_ROWS};
pub use exact::{base_attributes, stored_of};
pub use flush::MergedSource;
pub use flush_incremental::{flush_incremental, IncrementalReport};
pub use overlay::{Brick, Overlay, VoxelEdit, BRICK_EDGE, BRICK_VOXELS};
pub use raycast::EditHit;
pub use repack::{memory_bytes, repack, RepackReport};

use crate::format::{
    build, query, Attributes, BuildError, BuildOptions, Octree, ValidOctree, ValidateError, WalkError,
};

/// Errors of editing.
#[derive(Debug, thiserror::Error)]
pub enum EditError {
    #[error("{0} is not a finite number")]
    /// A coordinate, radius or normal is NaN or infinite (which one).
    NonFinite(&'static str),
    #[error("sphere radius {0} is negative")]
    /// A sphere with a negative radius.
    NegativeRadius(f32),
    #[error("box minimum exceeds its maximum on axis {}", ["x", "y", "z"][*.0])]
    /// A box whose minimum corner is above its maximum on an axis (0, 1, 2).
    InvertedBox(usize),
    #[error("brush too large ({0:.0} rows or voxels, at most {max})", max = MAX_BRUSH_ROWS)]
    /// A brush spans more grid rows than [`MAX_BRUSH_ROWS`], or a stamp lies absurdly far.
    TooLarge(f64),
    #[error("voxel {0:?} lies outside the depth-{1} grid")]
    /// Integer voxel coordinates outside the grid (coordinates, depth).
    OutsideGrid([u32; 3], u32),
    #[error("depth {0} is out of range (1..={max})", max = crate::format::MAX_DEPTH)]
    /// An overlay depth the builder cannot build.
    BadDepth(u32),
    #[error("stamp: {0}")]
    /// A stamp that cannot be used.
    Stamp(String),
    #[error("the overlay (depth {0}) does not match the octree (depth {1})")]
    /// An overlay made for another octree.
    Mismatch(u32, u32),
    #[error("the edits leave no voxel, and an ESVO file cannot be empty")]
    /// Everything was carved away.
    Empty,
    #[error("rebuilding the octree: {0}")]
    /// The builder refused the merged voxels.
    Build(#[from] BuildError),
    #[error("reading the octree: {0}")]
    /// The octree cannot be walked.
    Walk(#[from] WalkError),
    #[error("the flushed octree is invalid: {0}")]
    /// The flushed octree failed validation (a bug; reported, never written).
    Invalid(#[from] ValidateError),
}

/// What a batch of edits did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct EditReport {
    /// Voxels inside the grid that the brushes covered (a voxel covered twice counts twice).
    pub voxels: u64,
    /// Voxels of the brushes outside the grid, skipped.
    pub clipped: u64,
    /// Bricks in the overlay after the batch.
    pub bricks: u64,
}

/// What a flush did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct FlushReport {
    /// Bricks merged.
    pub bricks: u64,
    /// Leaves before and after.
    pub leaves_before: u64,
    /// Leaves after the flush.
    pub leaves_after: u64,
    /// Dwords of the runtime words before and after.
    pub words_before: u64,
    /// Dwords after the flush.
    pub words_after: u64,
}

/// An octree with a writable overlay.
#[derive(Clone, Debug)]
pub struct EditedOctree {
    base: ValidOctree,
    overlay: Overlay,
}

impl EditedOctree {
    /// Start editing a validated octree (empty overlay).
    pub fn new(base: ValidOctree) -> Result<Self, EditError> {
        let overlay = Overlay::new(base.depth, base.cube)?;
        Ok(Self { base, overlay })
    }

    /// The octree as of the last flush.
    pub fn base(&self) -> &ValidOctree {
        &self.base
    }

    /// The edits since the last flush.
    pub fn overlay(&self) -> &Overlay {
        &self.overlay
    }

    /// The overlay for direct voxel edits ([`Overlay::set_voxel`] ...).
    pub fn overlay_mut(&mut self) -> &mut Overlay {
        &mut self.overlay
    }

    /// Apply a batch of edits to the overlay ([`Overlay::apply`]).
    pub fn apply(&mut self, edits: &[Edit]) -> Result<EditReport, EditError> {
        self.overlay.apply(edits)
    }

    /// The octree's own leaf at full-depth integer coordinates, decoded so that it
    /// re-encodes exactly ([`base_attributes`]); `None` when empty or outside.
    pub fn base_voxel(&self, v: [u32; 3]) -> Result<Option<Attributes>, EditError> {
        let d = self.base.depth;
        if v.iter().any(|&c| c >> d != 0) {
            return Ok(None);
        }
        let inv = 1.0 / (1u64 << d) as f32;
        // Exact in f32: v + ½ needs d + 1 ≤ 22 mantissa bits.
        let p = v.map(|c| 1.0 + (c as f32 + 0.5) * inv);
        let found = query::locate(&self.base.words, self.base.root, p, d)
            .map_err(|e| EditError::Stamp(format!("octree lookup failed: {e}")))?;
        Ok(match found {
            query::Lookup::Voxel(r) if r.leaf => {
                Some(self.base.stored_attr(r.node, r.child)?.map(|a| base_attributes(&a)).unwrap_or_default())
            }
            _ => None,
        })
    }

    /// The voxel of octree ∘ overlay at integer coordinates: its attributes, or `None`.
    pub fn voxel(&self, v: [u32; 3]) -> Result<Option<Attributes>, EditError> {
        let e = self.overlay.edit_at(v);
        match e {
            VoxelEdit::Added(a) => Ok(Some(a)),
            VoxelEdit::Removed => Ok(None),
            _ => Ok(e.resolve(self.base_voxel(v)?)),
        }
    }

    /// The voxel of octree ∘ overlay containing a world point (`None` outside the cube).
    pub fn voxel_world(&self, p: [f32; 3]) -> Result<Option<Attributes>, EditError> {
        if !p.iter().all(|c| c.is_finite()) {
            return Err(EditError::NonFinite("query point"));
        }
        let n = (1u64 << self.base.depth) as f64;
        let c = self.base.cube;
        let q = ((glam::Vec3::from(p) - glam::Vec3::from(c.origin)).as_dvec3() / c.size as f64 * n).floor();
        if q.cmplt(glam::DVec3::ZERO).any() || q.cmpge(glam::DVec3::splat(n)).any() {
            return Ok(None);
        }
        self.voxel(q.to_array().map(|v| v as u32))
    }

    /// Is the world point in an occupied voxel of octree ∘ overlay?
    pub fn occupied_world(&self, p: [f32; 3]) -> Result<bool, EditError> {
        Ok(self.voxel_world(p)?.is_some())
    }

    /// Merge the overlay into a new octree (see [`flush`]), which becomes the base; the
    /// overlay is emptied. On an error nothing changes.
    pub fn flush(&mut self) -> Result<FlushReport, EditError> {
        let words_before = self.base.words.len() as u64;
        let leaves_before = self.base.summary().leaves;
        let bricks = self.overlay.len() as u64;
        if bricks > 0 {
            self.base = flush(&self.base, &self.overlay)?;
            self.overlay.clear();
        }
        Ok(FlushReport {
            bricks,
            leaves_before,
            leaves_after: self.base.summary().leaves,
            words_before,
            words_after: self.base.words.len() as u64,
        })
    }

    /// Merge the overlay into the octree incrementally ([`flush_incremental`]): only the
    /// subtrees around edited bricks are rebuilt, into free space. On an error nothing
    /// changes.
    pub fn flush_incremental(&mut self) -> Result<IncrementalReport, EditError> {
        if self.overlay.is_empty() {
            return Ok(IncrementalReport::default());
        }
        let (tree, report) = flush_incremental(&self.base, &self.overlay)?;
        self.base = tree;
        self.overlay.clear();
        Ok(report)
    }

    /// Compact the octree ([`repack`]); the overlay stays as it is.
    pub fn repack(&mut self) -> Result<RepackReport, EditError> {
        let (tree, report) = repack(&self.base)?;
        self.base = tree;
        Ok(report)
    }

    /// Give up the editor: the octree as of the last flush.
    pub fn into_base(self) -> ValidOctree {
        self.base
    }
}

/// The builder's options for rebuilding `base`: those it was built with where its
/// metadata keeps them, with its own cube and attribute mode.
pub fn rebuild_options(base: &Octree) -> BuildOptions {
    let mut o: BuildOptions = serde_json::from_str(&base.build_options).unwrap_or_default();
    o.cube = base.cube;
    o.attributes = base.attributes.mode();
    if o.source_name.is_empty() {
        o.source_name = base.source.clone();
    }
    o
}

/// Merge `overlay` into `base`: rebuild the octree from [`MergedSource`] with the base's
/// build options, then validate it.
pub fn flush(base: &ValidOctree, overlay: &Overlay) -> Result<ValidOctree, EditError> {
    if overlay.depth() != base.depth {
        return Err(EditError::Mismatch(overlay.depth(), base.depth));
    }
    let source = MergedSource::new(base, overlay);
    let options = rebuild_options(base);
    let mut tree = match build(&source, &options) {
        Ok(t) => t,
        Err(BuildError::Empty) => return Err(EditError::Empty),
        Err(e) => return Err(e.into()),
    };
    tree.source = base.source.clone();
    Ok(tree.into_valid()?)
}
