//! Bottom-up builder: voxel source -> ESVO blocks (in progress).

use super::{AttributeMode, BuildError, Cube, Octree, VoxelSource};
use serde::{Deserialize, Serialize};

/// Options of [`build`].
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BuildOptions {
    pub attributes: AttributeMode,
    /// World cube of the source's voxel grid.
    pub cube: Cube,
    /// Name of the source, kept as metadata.
    pub source_name: String,
}

impl Default for BuildOptions {
    fn default() -> Self {
        Self { attributes: AttributeMode::Palette, cube: Cube::default(), source_name: String::new() }
    }
}

/// Build an octree from a Morton-ordered voxel source.
pub fn build(_source: &dyn VoxelSource, _options: &BuildOptions) -> Result<Octree, BuildError> {
    Err(BuildError::Limit("builder not written yet".into()))
}
