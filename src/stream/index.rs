//! The block index (`BIDX`, `docs/FORMAT.md` §3.6): where each block of `BLKS` lies, its
//! CRC-32, the level of its shallowest subtree root and the block that points into it, so
//! that a streaming reader can fetch and check one block at a time.

use super::StreamError;
use crate::abi::descriptor::{child_ptr, is_far, non_leaf_mask};
use crate::constants::{PAGE_BYTES, S_MAX};
use crate::format::{AttributeStore, BlockRange, Octree};

/// Section tag of the block index.
pub const BLOCK_INDEX_TAG: [u8; 4] = *b"BIDX";
/// Bytes of one index entry.
pub const ENTRY_BYTES: usize = 24;
/// `parent` of block 0, which holds the root.
pub const NO_PARENT: u32 = u32::MAX;

/// One block of the index.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlockEntry {
    /// Byte offset of the block inside the `BLKS` section (`4·start` of its `BTAB` entry).
    pub offset: u64,
    /// Length in bytes (`4·len`).
    pub length: u32,
    /// CRC-32 of the block's bytes.
    pub crc32: u32,
    /// Level (0 = the root) of the shallowest descriptor group the block holds.
    pub level: u32,
    /// The block whose far pointer reaches that group; [`NO_PARENT`] for block 0.
    pub parent: u32,
}

/// Every block's entry, in block order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BlockIndex {
    /// The entries; entry `i` describes `Octree::blocks[i]`.
    pub entries: Vec<BlockEntry>,
}

/// The block that holds dword `n`, if any (`blocks` ascending, as the file rules ask).
pub fn block_of(blocks: &[BlockRange], n: u32) -> Option<u32> {
    let i = blocks.partition_point(|b| b.start <= n).checked_sub(1)?;
    let b = blocks[i];
    (n - b.start < b.len).then_some(i as u32)
}

impl BlockIndex {
    /// The index of `octree`: walks every descriptor once from the root and records, for
    /// each block, the shallowest group reached through a pointer from another block.
    pub fn build(octree: &Octree) -> Result<Self, StreamError> {
        let blocks = &octree.blocks;
        let bad = |m: String| StreamError::Index(m);
        let mut level = vec![u32::MAX; blocks.len()];
        let mut parent = vec![NO_PARENT; blocks.len()];
        let root_block =
            block_of(blocks, octree.root).ok_or_else(|| bad("the root lies in no block".into()))?;
        if root_block != 0 {
            return Err(bad(format!("the root lies in block {root_block}, not block 0")));
        }
        level[0] = 0;
        let word = |i: u32| octree.words.get(i as usize).copied();
        // Groups still to visit: (first descriptor dword, descriptors, level).
        let mut todo = vec![(octree.root, 1u32, 0u32)];
        let mut visited = 0u64;
        let limit = octree.words.len() as u64 / 2 + 1;
        while let Some((first, count, lvl)) = todo.pop() {
            for k in 0..count {
                visited += 1;
                if visited > limit || lvl >= S_MAX {
                    return Err(bad("the descriptors do not form a tree".into()));
                }
                let n = first.wrapping_add(2 * k);
                let x =
                    word(n).ok_or_else(|| bad(format!("descriptor at dword {n} is outside the words")))?;
                let nl = non_leaf_mask(x);
                if nl == 0 {
                    continue;
                }
                let mut ofs = child_ptr(x);
                if is_far(x) {
                    let f = n.wrapping_add(2 * ofs);
                    ofs =
                        word(f).ok_or_else(|| bad(format!("far slot at dword {f} is outside the words")))?;
                }
                let target = n.wrapping_add(ofs.wrapping_mul(2));
                let (from, to) = (block_of(blocks, n), block_of(blocks, target));
                let to = to.ok_or_else(|| bad(format!("child group at dword {target} lies in no block")))?;
                if from != Some(to) && lvl + 1 < level[to as usize] {
                    level[to as usize] = lvl + 1;
                    parent[to as usize] = from.unwrap_or(NO_PARENT);
                }
                todo.push((target, nl.count_ones(), lvl + 1));
            }
        }
        let mut entries = Vec::with_capacity(blocks.len());
        for (i, b) in blocks.iter().enumerate() {
            if level[i] == u32::MAX {
                return Err(bad(format!("block {i} is not reached from the root")));
            }
            let start = b.start as usize;
            let bytes: &[u8] = bytemuck::cast_slice(&octree.words[start..start + b.len as usize]);
            entries.push(BlockEntry {
                offset: 4 * b.start as u64,
                length: 4 * b.len,
                crc32: crc32_le(bytes),
                level: level[i],
                parent: parent[i],
            });
        }
        Ok(BlockIndex { entries })
    }

    /// The section's bytes (little-endian, [`ENTRY_BYTES`] per block).
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.entries.len() * ENTRY_BYTES);
        for e in &self.entries {
            out.extend_from_slice(&e.offset.to_le_bytes());
            out.extend_from_slice(&e.length.to_le_bytes());
            out.extend_from_slice(&e.crc32.to_le_bytes());
            out.extend_from_slice(&e.level.to_le_bytes());
            out.extend_from_slice(&e.parent.to_le_bytes());
        }
        out
    }

    /// Decode and check the section against the block table, the `BLKS` length in bytes
    /// and the depth: every offset, length, level and parent (hostile input).
    pub fn decode(
        bytes: &[u8],
        blocks: &[BlockRange],
        blks_bytes: u64,
        depth: u32,
    ) -> Result<Self, StreamError> {
        let bad = |m: String| StreamError::Index(m);
        if !bytes.len().is_multiple_of(ENTRY_BYTES) || bytes.len() / ENTRY_BYTES != blocks.len() {
            return Err(bad(format!(
                "block index has {} bytes, {} blocks need {}",
                bytes.len(),
                blocks.len(),
                blocks.len() * ENTRY_BYTES
            )));
        }
        let le32 = |c: &[u8], at: usize| u32::from_le_bytes([c[at], c[at + 1], c[at + 2], c[at + 3]]);
        let mut entries: Vec<BlockEntry> = Vec::with_capacity(blocks.len());
        for (i, (c, b)) in bytes.chunks_exact(ENTRY_BYTES).zip(blocks).enumerate() {
            let e = BlockEntry {
                offset: u64::from_le_bytes(std::array::from_fn(|k| c[k])),
                length: le32(c, 8),
                crc32: le32(c, 12),
                level: le32(c, 16),
                parent: le32(c, 20),
            };
            let end = e.offset.checked_add(e.length as u64);
            if e.offset != 4 * b.start as u64
                || e.length as u64 != 4 * b.len as u64
                || !e.offset.is_multiple_of(PAGE_BYTES as u64)
                || e.length == 0
                || end.is_none_or(|end| end > blks_bytes)
            {
                return Err(bad(format!(
                    "block {i}: bytes {}+{} do not match the block table or lie outside the blocks section",
                    e.offset, e.length
                )));
            }
            if e.level > depth {
                return Err(bad(format!("block {i}: level {} is below the depth {depth}", e.level)));
            }
            if i == 0 {
                if e.level != 0 || e.parent != NO_PARENT {
                    return Err(bad("block 0 must hold the root (level 0, no parent)".into()));
                }
            } else {
                // A parent holds the descriptor that points here, so it starts higher up:
                // levels strictly decrease along parents, which rules out cycles.
                let p = e.parent as usize;
                if p >= blocks.len() || p == i {
                    return Err(bad(format!("block {i}: parent {} is not another block", e.parent)));
                }
                if e.level == 0 {
                    return Err(bad(format!("block {i}: only block 0 may start at level 0")));
                }
                if p < i && entries[p].level >= e.level {
                    return Err(bad(format!("block {i}: its parent {p} does not start above it")));
                }
            }
            entries.push(e);
        }
        // Parents after their child: check now that all levels are known.
        for (i, e) in entries.iter().enumerate().skip(1) {
            if entries[e.parent as usize].level >= e.level {
                return Err(bad(format!("block {i}: its parent {} does not start above it", e.parent)));
            }
        }
        Ok(BlockIndex { entries })
    }
}

/// CRC-32 of bytes as stored (little-endian words).
pub(crate) fn crc32_le(bytes: &[u8]) -> u32 {
    if cfg!(target_endian = "little") {
        crc32fast::hash(bytes)
    } else {
        let swapped: Vec<u8> = bytes.chunks_exact(4).flat_map(|c| [c[3], c[2], c[1], c[0]]).collect();
        crc32fast::hash(&swapped)
    }
}

/// Section tag of the per-block compact record ranges (compact attribute modes only).
pub const RECORD_INDEX_TAG: [u8; 4] = *b"BREC";
/// Bytes of one record-range entry.
pub const RECORD_ENTRY_BYTES: usize = 16;

/// The compact attributes a block's descriptors use (`docs/FORMAT.md` §3.6.1): its slice
/// of `CBAS` (one entry per qword slot of the block) and the run of records those entries
/// reach, each with its CRC-32, so that a streaming reader fetches them with the block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RecordEntry {
    /// First record (index into `CREC` / `CRE6`).
    pub first: u32,
    /// Records in the run.
    pub count: u32,
    /// CRC-32 of the block's `CBAS` slice (little-endian `u32`s).
    pub base_crc32: u32,
    /// CRC-32 of the run's record bytes.
    pub records_crc32: u32,
}

/// The `CBAS` entries of block `b`: qword slots `start/2 .. ⌈(start+len)/2⌉`.
pub fn base_slots(b: &BlockRange) -> std::ops::Range<usize> {
    b.start as usize / 2..(b.start as usize + b.len as usize).div_ceil(2)
}

/// Every block's record range, in block order.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecordIndex {
    /// Entry `i` describes `Octree::blocks[i]`.
    pub entries: Vec<RecordEntry>,
}

impl RecordIndex {
    /// The record ranges of a compact-attribute `octree` (`None` in palette mode). The
    /// builder numbers records in block order, so each block's run is its own.
    pub fn build(octree: &Octree) -> Option<Self> {
        let (base, bytes, rb) = match &octree.attributes {
            AttributeStore::Compact(c) => (&c.base, c.records.as_flattened(), 5usize),
            AttributeStore::Compact6(c) => (&c.base, c.records.as_flattened(), 6usize),
            AttributeStore::Palette => return None,
        };
        let entries = octree
            .blocks
            .iter()
            .map(|b| {
                let slots = base_slots(b);
                let slice = base.get(slots.clone()).unwrap_or(&[]);
                let (mut lo, mut hi) = (u64::MAX, 0u64);
                for (k, &first) in slice.iter().enumerate() {
                    if first == u32::MAX {
                        continue;
                    }
                    let x = octree.words.get(2 * (slots.start + k)).copied().unwrap_or(0);
                    let n = crate::abi::descriptor::valid_mask(x).count_ones() as u64;
                    lo = lo.min(first as u64);
                    hi = hi.max(first as u64 + n);
                }
                let (first, count) = if lo == u64::MAX { (0, 0) } else { (lo, hi - lo) };
                let run = bytes.get(first as usize * rb..(first + count) as usize * rb).unwrap_or(&[]);
                let base_bytes: Vec<u8> = slice.iter().flat_map(|v| v.to_le_bytes()).collect();
                RecordEntry {
                    first: first as u32,
                    count: count as u32,
                    base_crc32: crc32fast::hash(&base_bytes),
                    records_crc32: crc32fast::hash(run),
                }
            })
            .collect();
        Some(RecordIndex { entries })
    }

    /// The section's bytes (little-endian, [`RECORD_ENTRY_BYTES`] per block).
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.entries.len() * RECORD_ENTRY_BYTES);
        for e in &self.entries {
            for v in [e.first, e.count, e.base_crc32, e.records_crc32] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out
    }

    /// Decode and check the section: one entry per block, every run inside the
    /// `records` records of the file (hostile input).
    pub fn decode(bytes: &[u8], blocks: usize, records: u64) -> Result<Self, StreamError> {
        let bad = |m: String| StreamError::Index(m);
        if bytes.len() != blocks * RECORD_ENTRY_BYTES {
            return Err(bad(format!(
                "record index has {} bytes, {blocks} blocks need {}",
                bytes.len(),
                blocks * RECORD_ENTRY_BYTES
            )));
        }
        let le32 = |c: &[u8], at: usize| u32::from_le_bytes([c[at], c[at + 1], c[at + 2], c[at + 3]]);
        let mut entries = Vec::with_capacity(blocks);
        for (i, c) in bytes.chunks_exact(RECORD_ENTRY_BYTES).enumerate() {
            let e = RecordEntry {
                first: le32(c, 0),
                count: le32(c, 4),
                base_crc32: le32(c, 8),
                records_crc32: le32(c, 12),
            };
            if e.first as u64 + e.count as u64 > records {
                return Err(bad(format!(
                    "block {i}: records {}+{} lie past the {records} records of the file",
                    e.first, e.count
                )));
            }
            entries.push(e);
        }
        Ok(RecordIndex { entries })
    }
}
