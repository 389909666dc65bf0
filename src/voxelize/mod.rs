//! Meshes and voxel models to ESVO: glTF 2.0 (`.gltf`, `.glb`), Wavefront `.obj` and
//! MagicaVoxel (`.vox`).
//!
//! - [`gltf`]: glTF scenes (node hierarchy, triangle modes, textures, factors, vertex
//!   colours) to a world-space [`Mesh`];
//! - [`overlap`]/[`raster`]: the conservative closed-cube triangle/voxel rule;
//! - [`chunks`]: out-of-core, multi-threaded voxelisation as a Morton-ordered
//!   [`crate::format::VoxelSource`];
//! - [`contours`]: adaptive octrees with contours built from triangles (spec §6.7);
//! - [`obj`]: Wavefront OBJ + MTL (flat colours) to a [`Mesh`];
//! - [`vox`]: MagicaVoxel models with their scene graph and palette;
//! - [`assets`]: where the fetched third-party models live (`scripts/fetch-assets`).

// Axis loops (`for a in 0..3`) index several per-axis arrays at once; clearer than zips.
#![allow(clippy::needless_range_loop)]

pub mod assets;
pub mod chunks;
pub mod contours;
#[cfg(feature = "voxelize")]
pub mod gltf;
pub mod mesh;
pub mod obj;
pub mod overlap;
pub mod preview;
pub mod raster;
pub mod texture;
#[cfg(feature = "voxelize")]
pub mod vox;

pub use chunks::{MeshVoxels, VoxelizeOptions};
pub use mesh::{Material, Mesh, Tri};

use crate::format::{self, AttributeMode, BuildError, BuildOptions, Cube, Octree, VoxelSet};
use std::path::{Path, PathBuf};

/// Errors of loading and voxelising an input file. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum VoxelizeError {
    #[error("{path}: {msg}")]
    Input { path: PathBuf, msg: String },
    #[error("{path}: unsupported input type (expected .gltf, .glb, .obj or .vox)")]
    Unsupported { path: PathBuf },
    #[error("{path}: no triangles or voxels to build from")]
    Empty { path: PathBuf },
    #[error("{path}: {source}")]
    Build { path: PathBuf, source: BuildError },
}

impl VoxelizeError {
    pub(crate) fn input(path: &Path, msg: impl Into<String>) -> Self {
        Self::Input { path: path.to_path_buf(), msg: msg.into() }
    }
}

/// A loaded input: triangles to voxelise, or voxels already.
pub enum Input {
    Mesh(Mesh),
    /// Voxels with their world cube and the depth they were made at.
    Voxels {
        set: VoxelSet,
        cube: Cube,
    },
}

/// Kinds of input file this module reads, by extension.
pub fn is_supported(path: &Path) -> bool {
    matches!(extension(path).as_deref(), Some("gltf" | "glb" | "obj" | "vox"))
}

fn extension(path: &Path) -> Option<String> {
    path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase)
}

/// Load a `.gltf`/`.glb`/`.obj`/`.vox` file. Non-fatal problems (skipped primitives, …) are
/// logged as warnings with `log::warn!`.
pub fn load(path: &Path) -> Result<Input, VoxelizeError> {
    match extension(path).as_deref() {
        #[cfg(feature = "voxelize")]
        Some("gltf" | "glb") => Ok(Input::Mesh(gltf::load(path)?)),
        Some("obj") => Ok(Input::Mesh(obj::load(path)?)),
        #[cfg(feature = "voxelize")]
        Some("vox") => {
            let (set, cube) = vox::load(path)?;
            Ok(Input::Voxels { set, cube })
        }
        #[cfg(not(feature = "voxelize"))]
        Some(ext @ ("gltf" | "glb" | "vox")) => {
            Err(VoxelizeError::input(path, format!(".{ext} files need the cargo feature `voxelize`")))
        }
        _ => Err(VoxelizeError::Unsupported { path: path.to_path_buf() }),
    }
}

/// Build an octree with contours (spec §6.7) from a mesh in `cube`: leaves stop refining
/// where the contoured voxel lies within the tolerance of `options.error_level`.
pub fn build_contours(
    mesh: &Mesh,
    name: &Path,
    cube: Cube,
    options: &contours::ContourOptions,
    attributes: AttributeMode,
    block_dwords: Option<u32>,
) -> Result<Octree, VoxelizeError> {
    let nodes = contours::ContourNodes::build(mesh, cube, options).map_err(|e| build_error(name, e))?;
    build_source(&nodes, name, cube, attributes, block_dwords)
}

/// Voxelise a mesh at `options.depth` in its [`Mesh::world_cube`] and build the octree.
pub fn build_mesh(
    mesh: &Mesh,
    name: &Path,
    options: &VoxelizeOptions,
    attributes: AttributeMode,
    block_dwords: Option<u32>,
) -> Result<Octree, VoxelizeError> {
    let cube = mesh.world_cube().ok_or_else(|| VoxelizeError::Empty { path: name.to_path_buf() })?;
    let opts = VoxelizeOptions { structure_first: true, ..options.clone() };
    let source = MeshVoxels::new(mesh, cube, &opts);
    build_source(&source, name, cube, attributes, block_dwords)
}

/// The builder on a source made from the file `name`, its errors naming the file.
fn build_source(
    source: &dyn format::VoxelSource,
    name: &Path,
    cube: Cube,
    attributes: AttributeMode,
    block_dwords: Option<u32>,
) -> Result<Octree, VoxelizeError> {
    let mut build =
        BuildOptions { attributes, cube, source_name: name.display().to_string(), ..Default::default() };
    if let Some(b) = block_dwords {
        build.block_dwords = b;
    }
    format::build(source, &build).map_err(|e| build_error(name, e))
}

fn build_error(name: &Path, e: BuildError) -> VoxelizeError {
    match e {
        BuildError::Empty => VoxelizeError::Empty { path: name.to_path_buf() },
        e => VoxelizeError::Build { path: name.to_path_buf(), source: e },
    }
}

/// Worker threads for a requested count: 0 means all available cores.
pub(crate) fn worker_threads(requested: usize) -> usize {
    if requested == 0 {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    } else {
        requested
    }
}
