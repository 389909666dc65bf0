//! The overlay: 8³ bricks of edits, hashed by brick coordinate.
//!
//! A brick covers the voxels `8·b .. 8·b + 8` per axis. Because a brick is aligned to 8,
//! its voxels are exactly the 512 consecutive Morton codes `key·512 .. key·512 + 512`
//! with `key = morton(b)`: the brick key is the voxel's Morton code shifted right by 9 and
//! the index inside the brick its low 9 bits. Sorting the keys therefore sorts the bricks
//! in the octree's Morton (pre-)order, which is what the flush merges in.
//!
//! Each voxel of a brick is in one of four states ([`VoxelEdit`]); `added` wins over the
//! octree, `removed` hides the octree's voxel, `painted` recolours it if the octree has one.

use super::brush::{check_size, rasterise, validate, Covered, Edit, Grid, Op, Shape};
use super::{EditError, EditReport};
use crate::format::{morton_encode, Attributes, Cube, MAX_DEPTH};
use std::collections::{HashMap, HashSet};

/// Voxels per brick edge.
pub const BRICK_EDGE: u32 = 8;
/// Voxels per brick.
pub const BRICK_VOXELS: usize = 512;

/// The edit state of one voxel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum VoxelEdit {
    /// Not edited: the octree decides.
    Untouched,
    /// Occupied with these attributes, whatever the octree holds.
    Added(Attributes),
    /// Empty, whatever the octree holds.
    Removed,
    /// The octree's voxel, if any, with this colour.
    Painted([u8; 4]),
}

impl VoxelEdit {
    /// The voxel's attributes given the octree's (`None`: empty there).
    pub fn resolve(self, base: Option<Attributes>) -> Option<Attributes> {
        match self {
            VoxelEdit::Untouched => base,
            VoxelEdit::Added(a) => Some(a),
            VoxelEdit::Removed => None,
            VoxelEdit::Painted(rgba) => base.map(|b| Attributes { rgba, ..b }),
        }
    }
}

/// 8³ voxel edits: three masks of 512 bits (bit `i` = Morton index `i` inside the brick)
/// and the attributes of added and painted voxels.
#[derive(Clone, Debug)]
pub struct Brick {
    added: [u64; 8],
    removed: [u64; 8],
    painted: [u64; 8],
    attrs: Box<[Attributes]>,
}

impl Default for Brick {
    fn default() -> Self {
        Self {
            added: [0; 8],
            removed: [0; 8],
            painted: [0; 8],
            attrs: vec![Attributes::default(); BRICK_VOXELS].into_boxed_slice(),
        }
    }
}

fn bit(mask: &[u64; 8], i: usize) -> bool {
    mask[i >> 6] >> (i & 63) & 1 != 0
}

fn put(mask: &mut [u64; 8], i: usize, on: bool) {
    if on {
        mask[i >> 6] |= 1 << (i & 63);
    } else {
        mask[i >> 6] &= !(1 << (i & 63));
    }
}

impl Brick {
    /// The state of voxel `i` (Morton index inside the brick, `0..512`).
    pub fn get(&self, i: usize) -> VoxelEdit {
        let i = i & (BRICK_VOXELS - 1);
        if bit(&self.added, i) {
            VoxelEdit::Added(self.attrs[i])
        } else if bit(&self.removed, i) {
            VoxelEdit::Removed
        } else if bit(&self.painted, i) {
            VoxelEdit::Painted(self.attrs[i].rgba)
        } else {
            VoxelEdit::Untouched
        }
    }

    fn set(&mut self, i: usize, a: Attributes) {
        put(&mut self.added, i, true);
        put(&mut self.removed, i, false);
        put(&mut self.painted, i, false);
        self.attrs[i] = a;
    }

    fn clear(&mut self, i: usize) {
        put(&mut self.added, i, false);
        put(&mut self.removed, i, true);
        put(&mut self.painted, i, false);
    }

    fn paint(&mut self, i: usize, rgba: [u8; 4]) {
        if bit(&self.added, i) {
            self.attrs[i].rgba = rgba;
        } else if !bit(&self.removed, i) {
            put(&mut self.painted, i, true);
            self.attrs[i].rgba = rgba;
        }
    }

    /// The three masks (added, removed, painted), 512 bits each: what the GPU reads.
    pub fn masks(&self) -> ([u64; 8], [u64; 8], [u64; 8]) {
        (self.added, self.removed, self.painted)
    }

    /// The attributes slot of voxel `i` (meaningful for added and painted voxels).
    pub fn attr(&self, i: usize) -> Attributes {
        self.attrs[i & (BRICK_VOXELS - 1)]
    }
}

/// The writable layer over an octree of a given depth and cube.
#[derive(Clone, Debug)]
pub struct Overlay {
    depth: u32,
    cube: Cube,
    bricks: HashMap<u64, Brick>,
    /// Bricks changed since the last [`Overlay::take_changed`] (what a renderer uploads).
    changed: HashSet<u64>,
}

impl Overlay {
    /// An empty overlay for an octree of `depth` (1..=21) in `cube`.
    pub fn new(depth: u32, cube: Cube) -> Result<Self, EditError> {
        if !(1..=MAX_DEPTH).contains(&depth) {
            return Err(EditError::BadDepth(depth));
        }
        if !(cube.size.is_finite() && cube.size > 0.0 && cube.origin.iter().all(|c| c.is_finite())) {
            return Err(EditError::NonFinite("cube"));
        }
        Ok(Self { depth, cube, bricks: HashMap::new(), changed: HashSet::new() })
    }

    /// Levels below the root of the octree this overlay edits.
    pub fn depth(&self) -> u32 {
        self.depth
    }

    /// The world cube.
    pub fn cube(&self) -> Cube {
        self.cube
    }

    /// Apply a batch of edits in order. Every edit is checked first: on an error nothing
    /// is applied. Voxels outside the grid are skipped and counted as clipped.
    pub fn apply(&mut self, edits: &[Edit]) -> Result<EditReport, EditError> {
        edits.iter().try_for_each(validate)?;
        let grid = Grid::new(&self.cube, self.depth);
        edits.iter().try_for_each(|e| check_size(e, grid))?;
        let mut report = EditReport::default();
        for e in edits {
            let mut n = 0u64;
            let clipped = rasterise(e, grid, &mut |c: Covered| {
                n += 1;
                self.apply_voxel(e, c);
            })?;
            report.voxels += n;
            report.clipped += clipped;
        }
        report.bricks = self.bricks.len() as u64;
        Ok(report)
    }

    fn apply_voxel(&mut self, e: &Edit, c: Covered) {
        let m = morton_encode(c.v[0], c.v[1], c.v[2]);
        let key = m >> 9;
        let i = (m & 511) as usize;
        self.changed.insert(key);
        let brick = self.bricks.entry(key).or_default();
        match e.op {
            Op::Union => {
                let a = match (c.attr, &e.shape) {
                    (Some(a), Shape::Stamp { .. }) => a,
                    _ => Attributes { normal: c.normal, ..e.attr },
                };
                brick.set(i, a)
            }
            Op::Subtract => brick.clear(i),
            Op::Paint => brick.paint(i, c.attr.map_or(e.attr.rgba, |a| a.rgba)),
        }
    }

    fn index(&self, v: [u32; 3]) -> Result<u64, EditError> {
        if v.iter().any(|&c| c >> self.depth != 0) {
            return Err(EditError::OutsideGrid(v, self.depth));
        }
        Ok(morton_encode(v[0], v[1], v[2]))
    }

    fn brick_mut(&mut self, m: u64) -> (&mut Brick, usize) {
        self.changed.insert(m >> 9);
        (self.bricks.entry(m >> 9).or_default(), (m & 511) as usize)
    }

    /// Set one voxel (integer coordinates) with attributes.
    pub fn set_voxel(&mut self, v: [u32; 3], a: Attributes) -> Result<(), EditError> {
        super::brush::validate(&Edit::fill(Shape::Voxel([0.0; 3]), a))?;
        let (b, i) = self.brick_mut(self.index(v)?);
        b.set(i, a);
        Ok(())
    }

    /// Clear one voxel.
    pub fn clear_voxel(&mut self, v: [u32; 3]) -> Result<(), EditError> {
        let (b, i) = self.brick_mut(self.index(v)?);
        b.clear(i);
        Ok(())
    }

    /// Recolour one voxel (if occupied).
    pub fn paint_voxel(&mut self, v: [u32; 3], rgba: [u8; 4]) -> Result<(), EditError> {
        let (b, i) = self.brick_mut(self.index(v)?);
        b.paint(i, rgba);
        Ok(())
    }

    /// The edit state of the voxel with Morton code `m` (at full depth).
    pub fn edit_at_morton(&self, m: u64) -> VoxelEdit {
        self.bricks.get(&(m >> 9)).map_or(VoxelEdit::Untouched, |b| b.get((m & 511) as usize))
    }

    /// The edit state of a voxel (integer coordinates; outside the grid: untouched).
    pub fn edit_at(&self, v: [u32; 3]) -> VoxelEdit {
        match self.index(v) {
            Ok(m) => self.edit_at_morton(m),
            Err(_) => VoxelEdit::Untouched,
        }
    }

    /// The brick with a key, if edited.
    pub fn brick(&self, key: u64) -> Option<&Brick> {
        self.bricks.get(&key)
    }

    /// Keys of all bricks, ascending (= Morton order of the bricks).
    pub fn keys_sorted(&self) -> Vec<u64> {
        let mut k: Vec<u64> = self.bricks.keys().copied().collect();
        k.sort_unstable();
        k
    }

    /// Number of bricks.
    pub fn len(&self) -> usize {
        self.bricks.len()
    }

    /// Whether nothing was edited.
    pub fn is_empty(&self) -> bool {
        self.bricks.is_empty()
    }

    /// Keys of the bricks changed since the last call, ascending; resets the set.
    pub fn take_changed(&mut self) -> Vec<u64> {
        let mut k: Vec<u64> = self.changed.drain().collect();
        k.sort_unstable();
        k
    }

    /// Forget every edit (after a flush merged them).
    pub fn clear(&mut self) {
        self.changed.extend(self.bricks.keys().copied());
        self.bricks.clear();
    }

    /// Heap bytes the bricks hold (masks, attributes and the table entry).
    pub fn heap_bytes(&self) -> usize {
        self.bricks.capacity() * (std::mem::size_of::<(u64, Brick)>() + 1)
            + self.bricks.len() * BRICK_VOXELS * std::mem::size_of::<Attributes>()
    }
}
