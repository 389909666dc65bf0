//! Alternative voxel structures and traversals, measured against the ESVO loop on the same
//! rays: Revelles et al.'s parametric traversal on the same ESVO words ([`revelles`]), a
//! dense bit grid with an Amanatides–Woo DDA ([`grid`]), a two-level brickmap of 8³
//! bitmask bricks ([`brickmap`]) and a VDB-style 5-4-3 tree with a hierarchical DDA ([`vdb`]).
//!
//! Every structure takes the octree-space ray of the ESVO CPU cast
//! ([`crate::format::raycast::Ray`]: the cube is [1,2)³, t in `[0, 1]`; world rays map onto
//! it with [`crate::format::raycast::world_ray`]) and returns the first occupied leaf as
//! integer coordinates at a level, with the entry t, so that results compare voxel for
//! voxel with [`crate::format::raycast::cast_ray`].

pub mod brickmap;
pub mod compare;
pub mod grid;
pub mod revelles;
pub mod vdb;

use crate::constants::S_MAX;
use crate::format::raycast::{cast_ray, voxel_coords, world_ray, CastOptions, Footprint, Ray, RaycastError};
use crate::format::{BuildError, Cube, Octree};
use glam::{DVec3, Vec3};

pub use brickmap::Brickmap;
pub use grid::DenseGrid;
pub use revelles::{cast_revelles, RevellesHit};

/// Errors of the structures' builders and traversals.
#[derive(Debug, thiserror::Error)]
pub enum StructureError {
    /// The structure would need more memory than the caller allows.
    #[error("{structure} at depth {depth} needs {bytes} bytes, over the limit of {limit} bytes")]
    TooLarge {
        /// Which structure.
        structure: &'static str,
        /// Levels asked for.
        depth: u32,
        /// Bytes it would need.
        bytes: u64,
        /// Bytes allowed.
        limit: u64,
    },
    /// The depth cannot be represented by this structure.
    #[error("{structure}: depth {depth} is out of range (1..={max})")]
    BadDepth {
        /// Which structure.
        structure: &'static str,
        /// Levels asked for.
        depth: u32,
        /// The most it takes.
        max: u32,
    },
    /// A voxel source delivered a voxel outside its own grid.
    #[error("voxel {coords:?} lies outside the {n}^3 grid")]
    OutOfGrid {
        /// The voxel's coordinates.
        coords: [u32; 3],
        /// Cells per side of the grid.
        n: u32,
    },
    /// An index read from the structure lies outside its buffer.
    #[error("{what} index {index} is outside the buffer of {len} entries")]
    OutOfBounds {
        /// Which buffer.
        what: &'static str,
        /// The index read.
        index: u64,
        /// Entries in the buffer.
        len: usize,
    },
    /// A chain of non-leaf descriptors deeper than the traversal stack.
    #[error("descriptor at word {node} has non-leaf children below the finest scale")]
    TooDeep {
        /// Dword index of the descriptor.
        node: u32,
    },
    /// The ray is unusable (not finite).
    #[error("bad ray: {0}")]
    BadRay(&'static str),
    /// The ESVO words could not be read.
    #[error(transparent)]
    Raycast(#[from] RaycastError),
    /// The voxel source failed.
    #[error(transparent)]
    Source(#[from] BuildError),
}

/// The first occupied leaf along a ray, in the terms every structure shares.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// False on a miss (the ray left the cube or reached the iteration cap).
    pub hit: bool,
    /// Octree-space t of the entry into the leaf, clamped to `[0, 1]`; 2.0 on a miss.
    pub t: f32,
    /// Integer coordinates of the leaf at `level` (`0..2^level` per axis).
    pub voxel: [u32; 3],
    /// Levels below the root.
    pub level: u32,
    /// Loop iterations the traversal ran (cells or nodes visited).
    pub iterations: u32,
}

impl Hit {
    /// A miss after `iterations` steps.
    pub fn miss(iterations: u32) -> Self {
        Self { hit: false, t: 2.0, voxel: [0; 3], level: 0, iterations }
    }
}

/// Memory held by a structure.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Memory {
    /// Bytes of the structure's buffers (what a GPU would upload).
    pub bytes: u64,
    /// Occupied leaves it represents.
    pub voxels: u64,
}

impl Memory {
    /// Bytes per occupied voxel (infinite for an empty structure).
    pub fn bytes_per_voxel(&self) -> f64 {
        if self.voxels == 0 {
            f64::INFINITY
        } else {
            self.bytes as f64 / self.voxels as f64
        }
    }
}

/// A structure that answers first-hit queries over a voxel grid mapped onto a world cube.
pub trait Traversal {
    /// The world cube mapped onto [1,2)³.
    fn cube(&self) -> Cube;
    /// First hit of an octree-space ray (t in `[0, 1]`).
    fn cast(&self, ray: &Ray) -> Result<Hit, StructureError>;
    /// Bytes held and voxels represented.
    fn memory(&self) -> Memory;
    /// First hit of a world ray, mapped as [`crate::format::Octree::cast_world`] maps it.
    fn cast_world(&self, origin: [f32; 3], dir: [f32; 3]) -> Result<Hit, StructureError> {
        let mapping = world_ray(&self.cube(), origin, dir, Footprint::default())?;
        self.cast(&mapping.ray)
    }
}

/// A borrowed structure traverses as its owner does (a comparison traces the structures it
/// built in place, without a copy).
impl<T: Traversal + ?Sized> Traversal for &T {
    fn cube(&self) -> Cube {
        (**self).cube()
    }
    fn cast(&self, ray: &Ray) -> Result<Hit, StructureError> {
        (**self).cast(ray)
    }
    fn memory(&self) -> Memory {
        (**self).memory()
    }
}

/// Default iteration cap of the grid walks (a ray crosses at most `3·2^depth` cells of a
/// grid; this is the cap of the largest grid the builders accept).
pub const MAX_DDA_ITERATIONS: u32 = 3 << 16;

/// A ray clipped to the cube: origin, nudged direction, and its t interval, in f64.
pub(crate) struct Clipped {
    pub o: DVec3,
    pub d: DVec3,
    pub t0: f64,
    pub t1: f64,
}

/// The ray's octree-space interval inside [1,2)³, clamped to `[0, 1]`, in f64; `None` when
/// it misses the cube. Directions below 2^-23 are nudged as the ESVO cast nudges them
/// (spec §7.2 S1), so that all structures see the same ray.
pub(crate) fn clip_ray(ray: &Ray) -> Result<Option<Clipped>, StructureError> {
    if ray.o.iter().chain(ray.d.iter()).any(|v| !v.is_finite()) {
        return Err(StructureError::BadRay("origin and direction must be finite"));
    }
    let o = Vec3::from_array(ray.o).as_dvec3();
    let d = Vec3::from_array(ray.d.map(epsilon_fix)).as_dvec3();
    let inv = d.recip();
    let (ta, tb) = ((DVec3::ONE - o) * inv, (DVec3::splat(2.0) - o) * inv);
    // The interval over the three slabs, clamped to [0, 1].
    let t0 = ta.min(tb).max_element().max(0.0);
    let t1 = ta.max(tb).min_element().min(1.0);
    Ok(if t0 <= t1 { Some(Clipped { o, d, t0, t1 }) } else { None })
}

/// Spec §7.2 S1: a component below 2^-23 in magnitude becomes ±2^-23, sign kept.
pub(crate) fn epsilon_fix(v: f32) -> f32 {
    const EPSILON: f32 = 1.0 / 8_388_608.0;
    if v.abs() < EPSILON {
        EPSILON.copysign(v)
    } else {
        v
    }
}

/// Memory of an octree's topology as both octree traversals read it: the node area
/// (descriptors, far slots, page headers, padding), without attributes or contours.
fn octree_memory(octree: &Octree) -> Memory {
    Memory { bytes: octree.stats.topology_bytes, voxels: octree.stats.leaves }
}

/// The ESVO loop (the CPU reference [`cast_ray`]) as a [`Traversal`]: contours off, no
/// LOD cut-off, the default iteration cap.
#[derive(Clone, Copy, Debug)]
pub struct EsvoLoop<'a>(pub &'a Octree);

impl Traversal for EsvoLoop<'_> {
    fn cube(&self) -> Cube {
        self.0.cube
    }

    fn memory(&self) -> Memory {
        octree_memory(self.0)
    }

    fn cast(&self, ray: &Ray) -> Result<Hit, StructureError> {
        let options = CastOptions { contours: false, ..CastOptions::default() };
        let r = cast_ray(&self.0.words, self.0.root, ray, &options)?;
        if !r.hit {
            return Ok(Hit::miss(r.iterations));
        }
        Ok(Hit {
            hit: true,
            t: r.t,
            voxel: voxel_coords(r.pos, r.scale),
            level: S_MAX - r.scale,
            iterations: r.iterations,
        })
    }
}

/// Revelles' traversal ([`cast_revelles`]) on an octree's words as a [`Traversal`].
#[derive(Clone, Copy, Debug)]
pub struct Revelles<'a>(pub &'a Octree);

impl Traversal for Revelles<'_> {
    fn cube(&self) -> Cube {
        self.0.cube
    }

    fn memory(&self) -> Memory {
        octree_memory(self.0)
    }

    fn cast(&self, ray: &Ray) -> Result<Hit, StructureError> {
        Ok(cast_revelles(self.0, ray)?.hit)
    }
}
