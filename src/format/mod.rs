//! The ESVO format on the CPU (`docs/SPEC.md`): bit layout, blocks and pages,
//! attachments, contours, the builder, the `.esvo` file and the reference ray cast.

pub mod voxel;

pub use voxel::{morton_decode, morton_encode, Attributes, LeafVoxel, SourceNode, VoxelSet, VoxelSource};

use serde::{Deserialize, Serialize};

/// Errors of the builder.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error("voxel source is not in strictly increasing Morton order (code {0:#x} after {1:#x})")]
    /// Morton codes out of order (the code, the one before).
    Unsorted(u64, u64),
    #[error("depth {0} is out of range (1..={max})", max = MAX_DEPTH)]
    /// Depth outside `1..=MAX_DEPTH`.
    BadDepth(u32),
    #[error("voxel Morton code {0:#x} lies outside a depth-{1} grid")]
    /// A Morton code outside the grid (code, depth).
    OutOfRange(u64, u32),
    #[error("the voxel source is empty")]
    /// No voxels at all.
    Empty,
    #[error("{0}")]
    /// A size limit of the format or of the options was reached.
    Limit(String),
    #[error("voxel source failed: {0}")]
    /// The voxel source reported an error.
    Source(String),
}

/// Deepest tree the builder accepts (levels below the root). Morton codes hold 21 bits a
/// coordinate; the format itself allows 23.
pub const MAX_DEPTH: u32 = 21;

/// The world-space cube that maps onto the octree's [1,2)^3 (spec §1.1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Cube {
    /// World position of the cube's minimum corner.
    pub origin: [f32; 3],
    /// Edge length in world units.
    pub size: f32,
}

impl Default for Cube {
    fn default() -> Self {
        Self { origin: [0.0; 3], size: 1.0 }
    }
}

impl Cube {
    /// World point to octree space: `(p - origin)/size + 1`.
    pub fn to_octree(&self, p: [f32; 3]) -> [f32; 3] {
        std::array::from_fn(|a| (p[a] - self.origin[a]) / self.size + 1.0)
    }
    /// World direction to octree space (leaves t unchanged).
    pub fn dir_to_octree(&self, d: [f32; 3]) -> [f32; 3] {
        std::array::from_fn(|a| d[a] / self.size)
    }
    /// Octree point back to world space.
    pub fn to_world(&self, p: [f32; 3]) -> [f32; 3] {
        std::array::from_fn(|a| (p[a] - 1.0) * self.size + self.origin[a])
    }
}

/// How colour/normal/material are stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum AttributeMode {
    /// The exact ESVO palette colour+normal attachment (type 3) in slot 1 of every block.
    #[default]
    Palette,
    /// The compact 5-byte record in a parallel array; slot 1 of every block is void.
    Compact,
    /// The 6-byte record at the named precision (YCoCg 8:8:8, octahedral normal 8+8,
    /// material 8), arranged as `Compact`.
    Compact6,
}

pub mod attrib;
pub mod block;
pub mod builder;
pub mod contour;
pub mod descriptor;
pub mod file;
pub mod octree;
pub mod query;
pub mod raycast;
pub mod walk;

pub use builder::{build, BuildOptions};
pub use octree::{AttributeStore, BlockRange, CompactAttributes, Octree, OctreeStats};
pub use walk::{StoredAttr, ValidOctree, ValidSummary, ValidateError, VoxelRef, WalkError};
