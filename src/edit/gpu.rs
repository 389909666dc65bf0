//! The overlay as the GPU reads it (`glsl/include/overlay.glsl`), kept on the host and
//! updated brick by brick: what changed since the last [`OverlayMirror::sync`] is all a
//! renderer uploads.
//!
//! - **Table**: open addressing with linear probing over a power-of-two number of slots,
//!   each `[bx, by, bz, brick]` (`bx = OVERLAY_NONE`: empty). Every brick is found within
//!   [`OVERLAY_MAX_PROBES`] slots of its hash ([`brick_hash`]); the table doubles until so.
//! - **Bricks**: [`OVERLAY_BRICK_WORDS`] dwords per brick slot: the added, removed and
//!   painted masks (16 dwords each; bit `i` = Morton index `i` inside the brick), then 512
//!   colours (RGBA8, R in the low byte) and 512 normals (octahedral, `packSnorm2x16`).
//!   Freed slots are reused.
//!
//! GPU-free: the renderer (`render::overlay`) copies the dirty ranges into its buffers.

use super::overlay::{Overlay, BRICK_VOXELS};
use crate::constants::{OVERLAY_BRICK_WORDS, OVERLAY_MAX_PROBES, OVERLAY_NONE};
use crate::format::morton_decode;
use std::collections::HashMap;

const MASK_WORDS: usize = 16;
const COLOUR_AT: usize = 3 * MASK_WORDS;
const NORMAL_AT: usize = COLOUR_AT + BRICK_VOXELS;
const _: () = assert!(NORMAL_AT + BRICK_VOXELS == OVERLAY_BRICK_WORDS as usize);

/// The table slot a brick's probe sequence starts at (GLSL twin: `overlay_hash`).
pub fn brick_hash(b: [u32; 3], mask: u32) -> u32 {
    (b[0].wrapping_mul(0x8DA6_B343) ^ b[1].wrapping_mul(0xD816_3841) ^ b[2].wrapping_mul(0xCB1A_B31F)) & mask
}

/// A unit normal as two snorm16 of its octahedral projection, x in the low half (GLSL:
/// `unpackSnorm2x16`, then the octahedral inverse). A zero (unknown) normal is
/// [`NO_NORMAL`], which the quantiser never produces.
pub fn encode_normal(n: [f32; 3]) -> u32 {
    let l1 = n[0].abs() + n[1].abs() + n[2].abs();
    if !(l1 > 0.0 && l1.is_finite()) {
        return NO_NORMAL;
    }
    let (mut x, mut y) = (n[0] / l1, n[1] / l1);
    if n[2] < 0.0 {
        let (ox, oy) = (x, y);
        x = (1.0 - oy.abs()) * if ox >= 0.0 { 1.0 } else { -1.0 };
        y = (1.0 - ox.abs()) * if oy >= 0.0 { 1.0 } else { -1.0 };
    }
    let q = |v: f32| ((v.clamp(-1.0, 1.0) * 32767.0).round() as i16) as u16 as u32;
    q(x) | q(y) << 16
}

/// The encoded zero normal: both halves -32768 (the quantiser stays within ±32767).
pub const NO_NORMAL: u32 = 0x8000_8000;

/// The inverse of [`encode_normal`] (normalised; zero for [`NO_NORMAL`]).
pub fn decode_normal(w: u32) -> [f32; 3] {
    if w == NO_NORMAL {
        return [0.0; 3];
    }
    let f = |h: u32| ((h as u16 as i16) as f32 / 32767.0).clamp(-1.0, 1.0);
    let (x, y) = (f(w & 0xFFFF), f(w >> 16));
    let z = 1.0 - x.abs() - y.abs();
    let t = (-z).max(0.0);
    let n = [x + if x >= 0.0 { -t } else { t }, y + if y >= 0.0 { -t } else { t }, z];
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    n.map(|c| c / l)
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
}

impl OverlayChanges {
    /// Bytes a renderer copies for these changes, given the mirror they came from.
    pub fn bytes(&self, mirror: &OverlayMirror) -> u64 {
        let table =
            if self.resized || self.table_rebuilt { mirror.table.len() } else { self.table_slots.len() };
        let bricks = if self.resized { mirror.capacity() as usize } else { self.bricks.len() };
        (table * 16 + bricks * OVERLAY_BRICK_WORDS as usize * 4) as u64
    }
}

/// The host copy of the GPU overlay: table, brick words and the bounding box of the bricks.
#[derive(Clone, Debug)]
pub struct OverlayMirror {
    table: Vec<[u32; 4]>,
    slots: HashMap<u64, u32>,
    free: Vec<u32>,
    words: Vec<u32>,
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
        }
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
        let mut it = self.slots.keys().map(|&k| morton_decode(k));
        let first = it.next()?;
        let (lo, hi) = it.fold((first, first), |(lo, hi), b| {
            (std::array::from_fn(|a| lo[a].min(b[a])), std::array::from_fn(|a| hi[a].max(b[a])))
        });
        Some((lo.map(|c| c * 8), hi.map(|c| c * 8 + 8)))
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
                    for (m, mask) in [added, rem, painted].iter().enumerate() {
                        for (j, &q) in mask.iter().enumerate() {
                            w[m * MASK_WORDS + 2 * j] = q as u32;
                            w[m * MASK_WORDS + 2 * j + 1] = (q >> 32) as u32;
                        }
                    }
                    for i in 0..BRICK_VOXELS {
                        let a = brick.attr(i);
                        w[COLOUR_AT + i] = u32::from_le_bytes(a.rgba);
                        w[NORMAL_AT + i] = encode_normal(a.normal);
                    }
                    ch.bricks.push(slot);
                }
                None => {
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
    fn normals_round_trip() {
        for n in [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [0.6, -0.8, 0.0], [-0.48, 0.6, -0.64]] {
            let d = decode_normal(encode_normal(n));
            assert!((0..3).all(|a| (d[a] - n[a]).abs() < 1e-3), "{n:?} -> {d:?}");
        }
        assert_eq!(decode_normal(encode_normal([0.0; 3])), [0.0; 3]);
    }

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
        assert_eq!(ch.bytes(&m), OVERLAY_BRICK_WORDS as u64 * 4);
        // A new brick: one brick and one table slot.
        o.clear_voxel([1023, 1023, 1023]).unwrap();
        let ch = m.sync(&mut o);
        assert_eq!((ch.bricks.len(), ch.table_slots.len()), (1, 1));
        assert_eq!(m.find([127, 127, 127]), Some(ch.bricks[0]));
        let (lo, hi) = m.voxel_box().unwrap();
        assert_eq!((lo, hi[0]), ([0, 0, 0], 1024));
        // Clearing the overlay empties the table.
        o.clear();
        let ch = m.sync(&mut o);
        assert!(ch.table_rebuilt && m.is_empty() && m.voxel_box().is_none());
        assert_eq!(m.find(morton_decode(morton_encode(0, 0, 0))), None);
    }
}
