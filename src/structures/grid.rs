//! A dense bit grid: one bit per leaf of a `2^depth`³ grid, walked with the
//! Amanatides–Woo DDA (1987) in f64.

use super::{clip_ray, Hit, Memory, StructureError, Traversal, MAX_DDA_ITERATIONS};
use crate::format::raycast::Ray;
use crate::format::{morton_decode, Cube, VoxelSource};
use glam::{DVec3, I64Vec3};

/// Deepest grid accepted (the DDA's iteration cap covers `3·2^16` cells).
pub const MAX_GRID_DEPTH: u32 = 16;

/// Default memory limit of the builders (1 GiB).
pub const DEFAULT_MEMORY_LIMIT: u64 = 1 << 30;

/// Amanatides–Woo stepping over cells of edge `h` of a grid with its low corner at `lo`.
/// The next boundary t is recomputed from the cell each step, so nothing drifts.
pub(crate) struct Dda {
    o: DVec3,
    inv: DVec3,
    lo: DVec3,
    h: f64,
    dims: i64,
    pub cell: I64Vec3,
    step: I64Vec3,
    /// t at which the walk entered `cell`.
    pub t: f64,
}

impl Dda {
    /// Start at `t` in the cell that holds `o + t·d` (clamped into the grid, which absorbs
    /// the rounding of a start on a boundary).
    pub fn new(o: DVec3, d: DVec3, t: f64, lo: DVec3, h: f64, dims: i64) -> Self {
        let cell = ((o + t * d - lo) / h).floor().as_i64vec3().clamp(I64Vec3::ZERO, I64Vec3::splat(dims - 1));
        let step = I64Vec3::select(d.cmpgt(DVec3::ZERO), I64Vec3::ONE, I64Vec3::NEG_ONE);
        Self { o, inv: d.recip(), lo, h, dims, cell, step, t }
    }

    /// The t at which the ray leaves the current cell through each axis' far side.
    fn exit_t(&self) -> DVec3 {
        let edge = self.cell + I64Vec3::select(self.step.cmpgt(I64Vec3::ZERO), I64Vec3::ONE, I64Vec3::ZERO);
        (self.lo + edge.as_dvec3() * self.h - self.o) * self.inv
    }

    /// Step into the next cell (one axis; the lowest on ties); false once outside the grid.
    pub fn advance(&mut self) -> bool {
        let ts = self.exit_t();
        let a = if ts[0] <= ts[1] && ts[0] <= ts[2] {
            0
        } else if ts[1] <= ts[2] {
            1
        } else {
            2
        };
        self.t = ts[a];
        self.cell[a] += self.step[a];
        (0..self.dims).contains(&self.cell[a])
    }
}

/// One bit per leaf, x fastest.
#[derive(Clone, Debug)]
pub struct DenseGrid {
    depth: u32,
    n: u32,
    bits: Vec<u64>,
    voxels: u64,
    cube: Cube,
}

impl DenseGrid {
    /// Bytes a grid of `depth` needs.
    pub fn bytes_for(depth: u32) -> u64 {
        let cells = 1u128 << (3 * depth.min(42));
        u64::try_from(cells.div_ceil(64) * 8).unwrap_or(u64::MAX)
    }

    /// The grid of every voxel of `source` (its full-depth view), refused when it would
    /// need more than `limit` bytes.
    pub fn build(source: &dyn VoxelSource, cube: Cube, limit: u64) -> Result<Self, StructureError> {
        let depth = source.depth();
        if !(1..=MAX_GRID_DEPTH).contains(&depth) {
            return Err(StructureError::BadDepth { structure: "dense grid", depth, max: MAX_GRID_DEPTH });
        }
        let bytes = Self::bytes_for(depth);
        if bytes > limit {
            return Err(StructureError::TooLarge { structure: "dense grid", depth, bytes, limit });
        }
        let n = 1u32 << depth;
        let mut grid = Self { depth, n, bits: vec![0; (bytes / 8) as usize], voxels: 0, cube };
        let mut bad = None;
        source.visit(&mut |v| {
            let c = morton_decode(v.morton);
            match grid.index(c) {
                Some(i) => {
                    if grid.bits[i / 64] & 1 << (i % 64) == 0 {
                        grid.voxels += 1;
                    }
                    grid.bits[i / 64] |= 1 << (i % 64);
                }
                None => bad = bad.or(Some(c)),
            }
            Ok(())
        })?;
        match bad {
            Some(coords) => Err(StructureError::OutOfGrid { coords, n }),
            None => Ok(grid),
        }
    }

    /// Levels of the voxel grid (leaves per side: `2^depth`).
    pub fn depth(&self) -> u32 {
        self.depth
    }

    fn index(&self, c: [u32; 3]) -> Option<usize> {
        if c.iter().any(|&v| v >= self.n) {
            return None;
        }
        let n = self.n as usize;
        Some(c[0] as usize + n * (c[1] as usize + n * c[2] as usize))
    }

    /// The bit words: bit `i % 64` of word `i / 64` is the leaf `i = x + n·(y + n·z)`.
    pub fn words(&self) -> &[u64] {
        &self.bits
    }

    /// Whether the leaf at `c` is occupied (false outside the grid).
    pub fn occupied(&self, c: [u32; 3]) -> bool {
        self.index(c).is_some_and(|i| self.bits.get(i / 64).is_some_and(|w| w >> (i % 64) & 1 != 0))
    }

    /// Occupy (`on`) or empty the leaf at `c`: one bit, in place.
    pub fn set(&mut self, c: [u32; 3], on: bool) -> Result<(), StructureError> {
        let i = self.index(c).ok_or(StructureError::OutOfGrid { coords: c, n: self.n })?;
        let len = self.bits.len();
        let w = self.bits.get_mut(i / 64).ok_or(StructureError::OutOfBounds {
            what: "grid word",
            index: (i / 64) as u64,
            len,
        })?;
        let was = *w >> (i % 64) & 1 != 0;
        if on {
            *w |= 1 << (i % 64);
        } else {
            *w &= !(1 << (i % 64));
        }
        self.voxels = self.voxels + u64::from(on && !was) - u64::from(!on && was);
        Ok(())
    }
}

impl Traversal for DenseGrid {
    fn cube(&self) -> Cube {
        self.cube
    }

    fn memory(&self) -> Memory {
        Memory { bytes: self.bits.len() as u64 * 8, voxels: self.voxels }
    }

    fn cast(&self, ray: &Ray) -> Result<Hit, StructureError> {
        let Some(super::Clipped { o, d, t0, t1 }) = clip_ray(ray)? else { return Ok(Hit::miss(0)) };
        let mut dda = Dda::new(o, d, t0, DVec3::ONE, 1.0 / self.n as f64, self.n as i64);
        let mut iterations = 0;
        while dda.t <= t1 {
            iterations += 1;
            if iterations > MAX_DDA_ITERATIONS {
                break;
            }
            let c = dda.cell.as_uvec3().to_array();
            if self.occupied(c) {
                return Ok(Hit { hit: true, t: dda.t as f32, voxel: c, level: self.depth, iterations });
            }
            if !dda.advance() {
                break;
            }
        }
        Ok(Hit::miss(iterations))
    }
}
