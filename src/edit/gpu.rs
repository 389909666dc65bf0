//! The overlay as the GPU reads it (`glsl/include/overlay.glsl`), kept on the host and
//! updated brick by brick: what changed since the last [`OverlayMirror::sync`] is all a
//! renderer uploads.
//!
//! - **Table**: open addressing with linear probing over a power-of-two number of slots,
//!   each `[bx, by, bz, brick]` (`bx = OVERLAY_NONE`: empty). Every brick is found within
//!   [`OVERLAY_MAX_PROBES`] slots of its hash ([`brick_hash`]); the table doubles until so.
//! - **Bricks**: [`OVERLAY_BRICK_WORDS`] dwords per brick slot: the added, removed and
//!   painted masks (16 dwords each; bit `i` = Morton index `i` inside the brick), then 512
//!   colours (RGBA8, R in the low byte) and 512 normals (the palette's raw normal, spec
//!   §5.3, so a frame shades an added voxel exactly as the flushed octree's palette value).
//!   Freed slots are reused.
//! - **Grid**: two bits per cell over the box of the bricks ([`OverlayMirror::grid`]): bit 0
//!   "a brick lies in the cell", bit 1 "a brick with added voxels does", so that most rays
//!   skip the table probe; a cell is one brick, or 2ˢ bricks per axis when the box would
//!   need more than [`GRID_MAX_CELLS`] cells. The bricks with added voxels have their own
//!   box ([`OverlayMirror::added_box`]): only there does the trace run its brick DDA.
//!
//! GPU-free: the renderer (`render::overlay`) copies the dirty ranges into its buffers.

use super::overlay::{Overlay, BRICK_VOXELS};
use crate::constants::{OVERLAY_BRICK_WORDS, OVERLAY_MAX_PROBES, OVERLAY_NONE};
use crate::format::attrib::encode_raw_normal;
use crate::format::morton_decode;
use std::collections::{HashMap, HashSet};

/// Most cells of the occupancy grid (2 bits each: 64 KiB, allocated once).
pub const GRID_MAX_CELLS: u64 = 1 << 18;
const GRID_WORDS: usize = (GRID_MAX_CELLS / 16) as usize;

const MASK_WORDS: usize = 16;
const COLOUR_AT: usize = 3 * MASK_WORDS;
const NORMAL_AT: usize = COLOUR_AT + BRICK_VOXELS;
const _: () = assert!(NORMAL_AT + BRICK_VOXELS == OVERLAY_BRICK_WORDS as usize);
// glsl/include/overlay_attrib.glsl reads the colours and normals at these offsets.
const _: () = assert!(COLOUR_AT == 48 && NORMAL_AT == 560);

/// The table slot a brick's probe sequence starts at (GLSL twin: `overlay_hash`).
pub fn brick_hash(b: [u32; 3], mask: u32) -> u32 {
    (b[0].wrapping_mul(0x8DA6_B343) ^ b[1].wrapping_mul(0xD816_3841) ^ b[2].wrapping_mul(0xCB1A_B31F)) & mask
}

/// The box of brick keys in full-depth voxels, `[min, max)`.
fn brick_box(keys: impl Iterator<Item = u64>) -> Option<([u32; 3], [u32; 3])> {
    let mut it = keys.map(morton_decode);
    let first = it.next()?;
    let (lo, hi) = it.fold((first, first), |(lo, hi), b| {
        (std::array::from_fn(|a| lo[a].min(b[a])), std::array::from_fn(|a| hi[a].max(b[a])))
    });
    Some((lo.map(|c| c * 8), hi.map(|c| c * 8 + 8)))
}

/// What one [`OverlayMirror::sync`] changed, for the renderer to copy.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct OverlayChanges {
    /// The brick capacity or the table size changed: every buffer is new, upload all.
    pub resized: bool,
    /// The whole table was rebuilt (a brick was removed, or it grew): upload all of it.
    pub table_rebuilt: bool,
    /// Table slots written (when not rebuilt), ascending.
    pub table_slots: Vec<u32>,
    /// Brick slots written, ascending.
    pub bricks: Vec<u32>,
    /// The grid's geometry changed: upload its used words ([`OverlayMirror::grid_used`]).
    pub grid_rebuilt: bool,
    /// Grid words written (when not rebuilt), ascending.
    pub grid_words: Vec<u32>,
}

impl OverlayChanges {
    /// Bytes a renderer copies for these changes, given the mirror they came from.
    pub fn bytes(&self, mirror: &OverlayMirror) -> u64 {
        let table =
            if self.resized || self.table_rebuilt { mirror.table.len() } else { self.table_slots.len() };
        let bricks = if self.resized { mirror.capacity() as usize } else { self.bricks.len() };
        let grid = if self.grid_rebuilt { mirror.grid_used() } else { self.grid_words.len() };
        (table * 16 + bricks * OVERLAY_BRICK_WORDS as usize * 4 + grid * 4) as u64
    }
}

/// The host copy of the GPU overlay: table, brick words and the bounding box of the bricks.
#[derive(Clone, Debug)]
pub struct OverlayMirror {
    table: Vec<[u32; 4]>,
    slots: HashMap<u64, u32>,
    free: Vec<u32>,
    words: Vec<u32>,
    /// Keys of the bricks that hold added voxels.
    added: HashSet<u64>,
    grid: Vec<u32>,
    grid_dims: [u32; 4],
}

impl Default for OverlayMirror {
    fn default() -> Self {
        Self::new()
    }
}

impl OverlayMirror {
    /// An empty mirror (a 64-slot table, room for 16 bricks).
    pub fn new() -> Self {
        Self {
            table: vec![[OVERLAY_NONE; 4]; 64],
            slots: HashMap::new(),
            free: (0..16).rev().collect(),
            words: vec![0; 16 * OVERLAY_BRICK_WORDS as usize],
            added: HashSet::new(),
            grid: vec![0; GRID_WORDS],
            grid_dims: [0; 4],
        }
    }

    /// Words of [`OverlayMirror::grid`] its cells use (the rest is zero).
    pub fn grid_used(&self) -> usize {
        let cells: u64 = self.grid_dims[..3].iter().map(|&d| d as u64).product();
        cells.div_ceil(16) as usize
    }

    /// The occupancy grid: cell `c = x + dx·(y + dy·z)` (cells counted from the box's
    /// minimum brick) has its bits at `2·(c mod 16)` of word `c / 16`: bit 0 any brick, bit
    /// 1 a brick with added voxels. Always [`GRID_MAX_CELLS`] / 16 words, so that its GPU
    /// buffer never grows.
    pub fn grid(&self) -> &[u32] {
        &self.grid
    }

    /// The grid's cells per axis and, in `w`, the cell size in bricks as a power of two
    /// (`[0; 4]`: no brick).
    pub fn grid_dims(&self) -> [u32; 4] {
        self.grid_dims
    }

    /// The box of the bricks that hold added voxels, in full-depth voxels, `[min, max)`.
    pub fn added_box(&self) -> Option<([u32; 3], [u32; 3])> {
        brick_box(self.added.iter().copied())
    }

    /// Grid bits (bit 0 any brick, bit 1 added voxels) of brick coordinates `b`, as the GPU
    /// reads them (`overlay_cell`).
    pub fn cell(&self, b: [u32; 3]) -> u32 {
        let Some((lo, _)) = self.voxel_box() else { return 0 };
        let d = self.grid_dims;
        let mut c = [0u64; 3];
        for a in 0..3 {
            let Some(r) = b[a].checked_sub(lo[a] / 8) else { return 0 };
            c[a] = (r >> d[3]) as u64;
            if c[a] >= d[a] as u64 {
                return 0;
            }
        }
        let i = c[0] + d[0] as u64 * (c[1] + d[1] as u64 * c[2]);
        self.grid.get((i / 16) as usize).map_or(0, |w| (w >> (2 * (i % 16))) & 3)
    }

    /// Rebuilds the grid from the bricks and records what changed.
    fn rebuild_grid(&mut self, ch: &mut OverlayChanges) {
        let (dims, cells) = match self.voxel_box() {
            None => ([0; 4], Vec::new()),
            Some((lo, hi)) => {
                let ext: [u64; 3] = std::array::from_fn(|a| ((hi[a] - lo[a]) / 8) as u64);
                let mut shift = 0u32;
                let count = |s: u32| ext.map(|e| e.div_ceil(1 << s));
                while count(shift).iter().product::<u64>() > GRID_MAX_CELLS {
                    shift += 1;
                }
                let n = count(shift);
                let dims = [n[0] as u32, n[1] as u32, n[2] as u32, shift];
                let cells: Vec<(u64, u32)> = self
                    .slots
                    .keys()
                    .map(|&k| {
                        let b = morton_decode(k);
                        let c: [u64; 3] = std::array::from_fn(|a| ((b[a] - lo[a] / 8) >> shift) as u64);
                        let bits = if self.added.contains(&k) { 3 } else { 1 };
                        (c[0] + n[0] * (c[1] + n[1] * c[2]), bits)
                    })
                    .collect();
                (dims, cells)
            }
        };
        let mut grid = vec![0u32; GRID_WORDS];
        for (i, bits) in cells {
            grid[(i / 16) as usize] |= bits << (2 * (i % 16));
        }
        if dims != self.grid_dims {
            ch.grid_rebuilt = true;
        } else {
            ch.grid_words
                .extend((0..grid.len() as u32).filter(|&w| grid[w as usize] != self.grid[w as usize]));
        }
        self.grid = grid;
        self.grid_dims = dims;
    }

    /// The hash table, `[bx, by, bz, brick slot]` per slot.
    pub fn table(&self) -> &[[u32; 4]] {
        &self.table
    }

    /// The brick words, [`OVERLAY_BRICK_WORDS`] per brick slot.
    pub fn words(&self) -> &[u32] {
        &self.words
    }

    /// Brick slots the words have room for.
    pub fn capacity(&self) -> u32 {
        (self.words.len() / OVERLAY_BRICK_WORDS as usize) as u32
    }

    /// Bricks mirrored.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether no brick is mirrored.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// The box of the mirrored bricks in full-depth voxels, `[min, max)` per axis; `None`
    /// when there is no brick.
    pub fn voxel_box(&self) -> Option<([u32; 3], [u32; 3])> {
        brick_box(self.slots.keys().copied())
    }

    /// Brings the mirror up to date with `overlay`'s changed bricks
    /// ([`Overlay::take_changed`], which this consumes) and says what it wrote.
    pub fn sync(&mut self, overlay: &mut Overlay) -> OverlayChanges {
        let mut ch = OverlayChanges::default();
        let mut removed = false;
        for key in overlay.take_changed() {
            match overlay.brick(key) {
                Some(brick) => {
                    let slot = match self.slots.get(&key) {
                        Some(&s) => s,
                        None => {
                            let s = self.alloc(&mut ch);
                            self.slots.insert(key, s);
                            // A failed insert (load or probe bound) rebuilds the table below.
                            if !ch.table_rebuilt && !self.insert(key, s, &mut ch.table_slots) {
                                ch.table_rebuilt = true;
                            }
                            s
                        }
                    };
                    let at = slot as usize * OVERLAY_BRICK_WORDS as usize;
                    let w = &mut self.words[at..at + OVERLAY_BRICK_WORDS as usize];
                    let (added, rem, painted) = brick.masks();
                    if added.iter().any(|&q| q != 0) {
                        self.added.insert(key);
                    } else {
                        self.added.remove(&key);
                    }
                    for (m, mask) in [added, rem, painted].iter().enumerate() {
                        for (j, &q) in mask.iter().enumerate() {
                            w[m * MASK_WORDS + 2 * j] = q as u32;
                            w[m * MASK_WORDS + 2 * j + 1] = (q >> 32) as u32;
                        }
                    }
                    for i in 0..BRICK_VOXELS {
                        let a = brick.attr(i);
                        w[COLOUR_AT + i] = u32::from_le_bytes(a.rgba);
                        w[NORMAL_AT + i] = encode_raw_normal(a.normal);
                    }
                    ch.bricks.push(slot);
                }
                None => {
                    self.added.remove(&key);
                    if let Some(s) = self.slots.remove(&key) {
                        self.free.push(s);
                        removed = true;
                    }
                }
            }
        }
        if removed || ch.table_rebuilt {
            self.rebuild_table();
            ch.table_rebuilt = true;
        }
        if ch.resized || ch.table_rebuilt {
            ch.table_slots.clear();
        }
        ch.table_slots.sort_unstable();
        ch.table_slots.dedup();
        ch.bricks.sort_unstable();
        ch.bricks.dedup();
        if !ch.bricks.is_empty() || removed {
            self.rebuild_grid(&mut ch);
        }
        // (The grid's buffer never grows: a resize of the others leaves its words to copy.)
        if ch.grid_rebuilt {
            ch.grid_words.clear();
        }
        ch
    }

    /// A free brick slot, doubling the words when none is left.
    fn alloc(&mut self, ch: &mut OverlayChanges) -> u32 {
        if let Some(s) = self.free.pop() {
            return s;
        }
        let cap = self.capacity();
        self.words.resize(2 * cap as usize * OVERLAY_BRICK_WORDS as usize, 0);
        self.free.extend((cap + 1..2 * cap).rev());
        ch.resized = true;
        cap
    }

    /// Inserts into the table; false when the probe bound or the load (½) is exceeded.
    fn insert(&mut self, key: u64, slot: u32, written: &mut Vec<u32>) -> bool {
        2 * self.slots.len() <= self.table.len() && self.insert_unchecked(key, slot, written)
    }

    /// Rebuilds the table from the slots, doubling it until every brick fits its bound.
    fn rebuild_table(&mut self) {
        let mut size = self.table.len().max(64);
        while size < 2 * self.slots.len() {
            size *= 2;
        }
        let mut entries: Vec<(u64, u32)> = self.slots.iter().map(|(&k, &s)| (k, s)).collect();
        entries.sort_unstable();
        loop {
            self.table = vec![[OVERLAY_NONE; 4]; size];
            let mut scratch = Vec::new();
            if entries.iter().all(|&(k, s)| self.insert_unchecked(k, s, &mut scratch)) {
                return;
            }
            size *= 2;
        }
    }

    /// Inserts within the probe bound; false when every probed slot is taken.
    fn insert_unchecked(&mut self, key: u64, slot: u32, written: &mut Vec<u32>) -> bool {
        let b = morton_decode(key);
        let mask = self.table.len() as u32 - 1;
        let h = brick_hash(b, mask);
        (0..OVERLAY_MAX_PROBES).any(|p| {
            let i = ((h + p) & mask) as usize;
            let free = self.table[i][0] == OVERLAY_NONE;
            if free {
                self.table[i] = [b[0], b[1], b[2], slot];
                written.push(i as u32);
            }
            free
        })
    }

    /// The brick slot of brick coordinates, probing as the GPU does (`None`: no brick).
    pub fn find(&self, b: [u32; 3]) -> Option<u32> {
        let mask = self.table.len() as u32 - 1;
        let h = brick_hash(b, mask);
        for p in 0..OVERLAY_MAX_PROBES {
            let e = self.table[((h + p) & mask) as usize];
            if e[0] == OVERLAY_NONE {
                return None;
            }
            if e[..3] == b {
                return Some(e[3]);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::format::{morton_encode, Attributes, Cube};

    #[test]
    fn sync_finds_every_brick_and_uploads_only_changes() {
        let cube = Cube { origin: [0.0; 3], size: 1.0 };
        let mut o = Overlay::new(10, cube).unwrap();
        let mut m = OverlayMirror::new();
        let a = Attributes { rgba: [9, 8, 7, 255], normal: [0.0, 1.0, 0.0], material: 0 };
        for i in 0..300u32 {
            o.set_voxel([i * 3 % 1024, i * 7 % 1024, i * 13 % 1024], a).unwrap();
        }
        let ch = m.sync(&mut o);
        assert!(ch.resized);
        assert_eq!(m.len(), o.len());
        for k in o.keys_sorted() {
            let s = m.find(morton_decode(k)).expect("brick in the table");
            let v = morton_decode(k).map(|c| c * 8);
            let (added, _, _) = o.brick(k).unwrap().masks();
            let w = &m.words()[s as usize * OVERLAY_BRICK_WORDS as usize..];
            assert_eq!(w[0] as u64 | (w[1] as u64) << 32, added[0]);
            assert!(v.iter().all(|&c| c < 1024));
        }
        assert_eq!(m.find([1000, 1000, 1000]), None);
        // One voxel in an existing brick: one brick, no table slot.
        o.clear_voxel([0, 0, 0]).unwrap();
        let ch = m.sync(&mut o);
        assert_eq!(
            (ch.resized, ch.table_rebuilt, ch.bricks.len(), ch.table_slots.len()),
            (false, false, 1, 0)
        );
        // The bricks span the cube (128³ bricks): cells of 2³ bricks. The brick lost its
        // only added voxel, but its cell holds another brick with added voxels: no grid word.
        assert_eq!(m.grid_dims()[3], 1);
        assert!(ch.grid_words.is_empty() && !ch.grid_rebuilt);
        assert_eq!(ch.bytes(&m), OVERLAY_BRICK_WORDS as u64 * 4);
        // A new brick: one brick and one table slot.
        o.clear_voxel([1023, 1023, 1023]).unwrap();
        let ch = m.sync(&mut o);
        assert_eq!((ch.bricks.len(), ch.table_slots.len()), (1, 1));
        assert_eq!(m.find([127, 127, 127]), Some(ch.bricks[0]));
        let (lo, hi) = m.voxel_box().unwrap();
        assert_eq!((lo, hi[0]), ([0, 0, 0], 1024));
        // Every brick's cell has bit 0, and bit 1 where the brick added voxels; a cell's
        // bits are those of its bricks (set bits counted against the cells' bricks).
        let lo = m.voxel_box().unwrap().0.map(|c| c / 8);
        let cell_of = |b: [u32; 3]| -> [u32; 3] { std::array::from_fn(|a| (b[a] - lo[a]) >> 1) };
        let mut want: HashMap<[u32; 3], u32> = HashMap::new();
        for k in o.keys_sorted() {
            let b = morton_decode(k);
            let added = o.brick(k).unwrap().masks().0.iter().any(|&q| q != 0);
            *want.entry(cell_of(b)).or_default() |= if added { 3 } else { 1 };
        }
        for k in o.keys_sorted() {
            let b = morton_decode(k);
            assert_eq!(m.cell(b), want[&cell_of(b)], "brick {b:?}");
        }
        let set: u32 = m.grid().iter().map(|w| (w & 0x5555_5555).count_ones()).sum();
        assert_eq!(set as usize, want.len(), "a grid bit without a brick");
        let (alo, ahi) = m.added_box().unwrap();
        assert!(alo.iter().zip(&ahi).all(|(l, h)| l < h));
        // Clearing the overlay empties the table.
        o.clear();
        let ch = m.sync(&mut o);
        assert!(ch.table_rebuilt && m.is_empty() && m.voxel_box().is_none());
        assert!(ch.grid_rebuilt && m.grid().iter().all(|&w| w == 0) && m.grid_dims() == [0; 4]);
        assert_eq!(m.find(morton_decode(morton_encode(0, 0, 0))), None);
    }
}
