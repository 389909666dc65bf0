//! A two-level brickmap: a top grid of brick indices over `2^depth / 8` cells per axis,
//! each non-empty cell pointing at an 8³ brick of 512 occupancy bits. Rays walk the top
//! grid with a DDA and, inside each present brick, the brick's cells with a second DDA.

use super::grid::{Dda, MAX_GRID_DEPTH};
use super::{clip_ray, Hit, Memory, StructureError, Traversal, MAX_DDA_ITERATIONS};
use crate::format::raycast::Ray;
use crate::format::{morton_decode, Cube, VoxelSource};
use glam::DVec3;

/// Leaves per brick edge.
pub const BRICK_EDGE: u32 = 8;
/// A top cell without a brick.
const EMPTY: u32 = u32::MAX;

/// One brick: bit `x + 8·(y + 8·z)` set when that leaf is occupied.
pub type Brick = [u64; 8];

/// A two-level brickmap: a top grid of brick indices over 8³ bitmask bricks.
#[derive(Clone, Debug)]
pub struct Brickmap {
    depth: u32,
    /// Leaves per axis.
    n: u32,
    /// Top cells per axis (`max(1, n / 8)`).
    top_n: u32,
    top: Vec<u32>,
    bricks: Vec<Brick>,
    voxels: u64,
    cube: Cube,
}

fn brick_bit(l: [u32; 3]) -> usize {
    (l[0] + BRICK_EDGE * (l[1] + BRICK_EDGE * l[2])) as usize
}

impl Brickmap {
    /// The brickmap of every voxel of `source` (its full-depth view), refused as soon as
    /// the top grid and the bricks would need more than `limit` bytes.
    pub fn build(source: &dyn VoxelSource, cube: Cube, limit: u64) -> Result<Self, StructureError> {
        let depth = source.depth();
        if !(1..=MAX_GRID_DEPTH).contains(&depth) {
            return Err(StructureError::BadDepth { structure: "brickmap", depth, max: MAX_GRID_DEPTH });
        }
        let n = 1u32 << depth;
        let top_n = (n / BRICK_EDGE).max(1);
        let top_cells = (top_n as u64).pow(3);
        let top_bytes = top_cells * 4;
        if top_bytes > limit {
            return Err(StructureError::TooLarge { structure: "brickmap", depth, bytes: top_bytes, limit });
        }
        let brick_bytes = std::mem::size_of::<Brick>() as u64;
        let mut map = Self {
            depth,
            n,
            top_n,
            top: vec![EMPTY; top_cells as usize],
            bricks: Vec::new(),
            voxels: 0,
            cube,
        };
        let mut bad = None;
        let mut over = None;
        source.visit(&mut |v| {
            let c = morton_decode(v.morton);
            let Some(ti) = map.top_index(c.map(|v| v / BRICK_EDGE)).filter(|_| c.iter().all(|&v| v < n))
            else {
                bad = bad.or(Some(c));
                return Ok(());
            };
            if map.top[ti] == EMPTY {
                let bytes = top_bytes + (map.bricks.len() as u64 + 1) * brick_bytes;
                if bytes > limit {
                    over = over.or(Some(bytes));
                    return Ok(());
                }
                map.top[ti] = map.bricks.len() as u32;
                map.bricks.push([0; 8]);
            }
            let bit = brick_bit(c.map(|v| v % BRICK_EDGE));
            if let Some(brick) = map.bricks.get_mut(map.top[ti] as usize) {
                if brick[bit / 64] >> (bit % 64) & 1 == 0 {
                    map.voxels += 1;
                }
                brick[bit / 64] |= 1 << (bit % 64);
            }
            Ok(())
        })?;
        if let Some(bytes) = over {
            return Err(StructureError::TooLarge { structure: "brickmap", depth, bytes, limit });
        }
        match bad {
            Some(coords) => Err(StructureError::OutOfGrid { coords, n }),
            None => Ok(map),
        }
    }

    /// Levels of the voxel grid (leaves per side: `2^depth`).
    pub fn depth(&self) -> u32 {
        self.depth
    }

    /// Bricks allocated.
    pub fn bricks(&self) -> usize {
        self.bricks.len()
    }

    /// The top grid: brick index of every top cell (x fastest), `u32::MAX` where empty.
    pub fn top(&self) -> &[u32] {
        &self.top
    }

    /// The bricks' bit words: bit `x + 8·(y + 8·z)` of brick `b` is bit `i % 64` of word
    /// `8·b + i / 64`.
    pub fn brick_words(&self) -> &[u64] {
        self.bricks.as_flattened()
    }

    fn top_index(&self, b: [u32; 3]) -> Option<usize> {
        if b.iter().any(|&v| v >= self.top_n) {
            return None;
        }
        let n = self.top_n as usize;
        Some(b[0] as usize + n * (b[1] as usize + n * b[2] as usize))
    }

    /// The brick of top cell `b`, if any; an index past the brick array is an error.
    fn brick(&self, b: [u32; 3]) -> Result<Option<&Brick>, StructureError> {
        let Some(i) = self.top_index(b) else { return Ok(None) };
        match self.top.get(i).copied() {
            None | Some(EMPTY) => Ok(None),
            Some(bi) => self.bricks.get(bi as usize).map(Some).ok_or(StructureError::OutOfBounds {
                what: "brick",
                index: bi as u64,
                len: self.bricks.len(),
            }),
        }
    }

    /// Whether the leaf at `c` is occupied (false outside the grid).
    pub fn occupied(&self, c: [u32; 3]) -> bool {
        if c.iter().any(|&v| v >= self.n) {
            return false;
        }
        match self.brick(c.map(|v| v / BRICK_EDGE)) {
            Ok(Some(brick)) => {
                let bit = brick_bit(c.map(|v| v % BRICK_EDGE));
                brick[bit / 64] >> (bit % 64) & 1 != 0
            }
            _ => false,
        }
    }
}

impl Brickmap {
    /// Occupy (`on`) or empty the leaf at `c` in place: setting a leaf of an empty top cell
    /// appends a brick; emptying one keeps its brick (bricks are never moved).
    pub fn set(&mut self, c: [u32; 3], on: bool) -> Result<(), StructureError> {
        let ti = self
            .top_index(c.map(|v| v / BRICK_EDGE))
            .filter(|_| c.iter().all(|&v| v < self.n))
            .ok_or(StructureError::OutOfGrid { coords: c, n: self.n })?;
        let slot = self.top[ti];
        if slot == EMPTY {
            if !on {
                return Ok(());
            }
            self.top[ti] = u32::try_from(self.bricks.len()).map_err(|_| StructureError::OutOfBounds {
                what: "brick",
                index: self.bricks.len() as u64,
                len: EMPTY as usize,
            })?;
            self.bricks.push([0; 8]);
        }
        let len = self.bricks.len();
        let bi = self.top[ti];
        let brick = self.bricks.get_mut(bi as usize).ok_or(StructureError::OutOfBounds {
            what: "brick",
            index: bi as u64,
            len,
        })?;
        let bit = brick_bit(c.map(|v| v % BRICK_EDGE));
        let was = brick[bit / 64] >> (bit % 64) & 1 != 0;
        if on {
            brick[bit / 64] |= 1 << (bit % 64);
        } else {
            brick[bit / 64] &= !(1 << (bit % 64));
        }
        self.voxels = self.voxels + u64::from(on && !was) - u64::from(!on && was);
        Ok(())
    }
}

impl Traversal for Brickmap {
    fn cube(&self) -> Cube {
        self.cube
    }

    fn memory(&self) -> Memory {
        let bytes =
            self.top.len() as u64 * 4 + self.bricks.len() as u64 * std::mem::size_of::<Brick>() as u64;
        Memory { bytes, voxels: self.voxels }
    }

    fn cast(&self, ray: &Ray) -> Result<Hit, StructureError> {
        let Some(super::Clipped { o, d, t0, t1 }) = clip_ray(ray)? else { return Ok(Hit::miss(0)) };
        let h = 1.0 / self.n as f64;
        let brick_h = h * BRICK_EDGE as f64;
        let inner_dims = self.n.min(BRICK_EDGE) as i64;
        let mut top = Dda::new(o, d, t0, DVec3::ONE, brick_h, self.top_n as i64);
        let mut iterations = 0;
        while top.t <= t1 {
            iterations += 1;
            if iterations > MAX_DDA_ITERATIONS {
                return Ok(Hit::miss(iterations));
            }
            let b = top.cell.as_uvec3().to_array();
            if let Some(brick) = self.brick(b)? {
                let lo = DVec3::ONE + top.cell.as_dvec3() * brick_h;
                let mut inner = Dda::new(o, d, top.t, lo, h, inner_dims);
                while inner.t <= t1 {
                    iterations += 1;
                    if iterations > MAX_DDA_ITERATIONS {
                        return Ok(Hit::miss(iterations));
                    }
                    let l = inner.cell.as_uvec3().to_array();
                    let bit = brick_bit(l);
                    if brick[bit / 64] >> (bit % 64) & 1 != 0 {
                        let voxel = std::array::from_fn(|a| b[a] * BRICK_EDGE + l[a]);
                        return Ok(Hit {
                            hit: true,
                            t: inner.t as f32,
                            voxel,
                            level: self.depth,
                            iterations,
                        });
                    }
                    if !inner.advance() {
                        break;
                    }
                }
            }
            if !top.advance() {
                break;
            }
        }
        Ok(Hit::miss(iterations))
    }
}
