//! Built-in procedural scenes: voxel sources at any depth, in strictly increasing Morton
//! order, with a world cube and a suggested camera.
//!
//! Surface scenes are unions of shapes ([`shape`]) voxelised by a pruned descent
//! ([`descent`]): a voxel is occupied when its half-open box meets the inside of a shape
//! and its closed box meets the outside, i.e. when the surface passes through it. That
//! gives a closed shell one voxel thick, and a one-voxel-thick shape stays exactly one
//! voxel thick.

pub mod camera;
pub mod camera_path;
pub mod descent;
pub mod scenes;
pub mod shape;
pub mod tessellate;

use crate::format::{Cube, VoxelSource, MAX_DEPTH};

pub use camera::{Camera, CameraError, RayGen};
pub use scenes::{DefaultScene, ThinFeatures};

/// A built-in scene: a voxel source that also knows its place in the world.
pub trait Scene: VoxelSource + Send + Sync {
    /// Registry name (`default`, `sphere`, ...).
    fn name(&self) -> &str;
    /// The world cube that the voxel grid fills.
    fn cube(&self) -> Cube;
    /// A camera from which the scene looks as intended.
    fn camera(&self) -> Camera {
        Camera::overview(self.cube())
    }
    /// The scene as a world-space triangle mesh (a fixed model: features sized for this
    /// scene's depth, see [`tessellate`]); `None` for scenes defined voxel by voxel.
    fn mesh(&self) -> Option<crate::voxelize::Mesh> {
        None
    }
}

/// Errors of the scene registry.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("unknown scene '{name}' (built-in scenes: {})", names().join(", "))]
    /// No built-in scene has this name.
    Unknown {
        /// The name asked for.
        name: String,
    },
    #[error("depth {depth} is out of range for scene '{name}' (1..={max})")]
    /// The scene cannot be built at this depth.
    BadDepth {
        /// The scene.
        name: String,
        /// The depth asked for.
        depth: u32,
        /// The deepest it supports.
        max: u32,
    },
}

/// One registry entry.
#[derive(Clone, Copy, Debug)]
pub struct SceneEntry {
    /// Name on the command line.
    pub name: &'static str,
    /// What the scene holds, in one line.
    pub description: &'static str,
    /// Depth `esvo build` uses when `--depth` is not given.
    pub default_depth: u32,
    /// Deepest depth accepted (dense test scenes grow as 8^depth).
    pub max_depth: u32,
    make: fn(u32) -> Box<dyn Scene>,
    /// Leaves at a depth, estimated (within a small factor, from below) so that a build
    /// can be sized before it starts.
    leaves: fn(u32) -> f64,
}

impl SceneEntry {
    /// Estimated number of leaves at `depth`.
    pub fn estimated_leaves(&self, depth: u32) -> f64 {
        (self.leaves)(depth)
    }
}

/// Voxels per axis at a depth, squared: the scale of a surface's voxel count.
fn area(depth: u32) -> f64 {
    4f64.powi(depth as i32)
}

const ENTRIES: &[SceneEntry] = &[
    SceneEntry {
        name: "default",
        description: "terrain plateau and hills, spheres, a stepped pyramid, one-voxel walls and poles",
        default_depth: 10,
        max_depth: 16,
        make: |d| Box::new(scenes::DefaultScene::new(d)),
        leaves: |d| 1.5 * area(d),
    },
    SceneEntry {
        name: "one-voxel",
        description: "a single voxel at the centre of the grid",
        default_depth: 3,
        max_depth: MAX_DEPTH,
        make: |d| Box::new(scenes::OneVoxel::new(d)),
        leaves: |_| 1.0,
    },
    SceneEntry {
        name: "full-cube",
        description: "every voxel of the grid (8^depth voxels)",
        default_depth: 4,
        max_depth: 8,
        make: |d| Box::new(scenes::full_cube(d)),
        leaves: |d| 8f64.powi(d as i32),
    },
    SceneEntry {
        name: "checkerboard",
        description: "3-D checkerboard: voxels with an even x+y+z (8^depth/2 voxels)",
        default_depth: 4,
        max_depth: 8,
        make: |d| Box::new(scenes::checkerboard(d)),
        leaves: |d| 8f64.powi(d as i32) / 2.0,
    },
    SceneEntry {
        name: "wall",
        description: "a one-voxel-thick wall x = 2^depth/2 over the middle half of y and z",
        default_depth: 6,
        max_depth: MAX_DEPTH,
        make: |d| Box::new(scenes::wall(d)),
        leaves: |d| area(d) / 4.0,
    },
    SceneEntry {
        name: "sphere",
        description: "the shell of a sphere of radius 0.4 at the centre",
        default_depth: 8,
        max_depth: MAX_DEPTH,
        make: |d| Box::new(scenes::sphere(d)),
        // Surface 4π·0.4² of the unit grid.
        leaves: |d| 2.0 * area(d),
    },
    SceneEntry {
        name: "far-pointers",
        description:
            "a dense 64^3 block in the lowest corner and a distant cluster: needs far pointers at depth >= 7",
        default_depth: 8,
        max_depth: MAX_DEPTH,
        make: |d| Box::new(scenes::far_pointers(d)),
        leaves: |d| (scenes::far_block_edge(d) as f64).powi(3) + 8.0,
    },
];

/// Every registry entry, in a fixed order.
pub fn entries() -> &'static [SceneEntry] {
    ENTRIES
}

/// Names of the built-in scenes.
pub fn names() -> Vec<&'static str> {
    ENTRIES.iter().map(|e| e.name).collect()
}

/// The registry entry called `name`.
pub fn entry(name: &str) -> Result<&'static SceneEntry, SceneError> {
    ENTRIES.iter().find(|e| e.name == name).ok_or_else(|| SceneError::Unknown { name: name.to_string() })
}

/// The built-in scene `name` at `depth` levels below the root.
pub fn by_name(name: &str, depth: u32) -> Result<Box<dyn Scene>, SceneError> {
    let e = entry(name)?;
    if depth == 0 || depth > e.max_depth {
        return Err(SceneError::BadDepth { name: name.to_string(), depth, max: e.max_depth });
    }
    Ok((e.make)(depth))
}
