//! Free space of an octree's words (spec §4.9): the page ranges that no block covers.
//!
//! Nothing records free space separately: every dword outside the blocks is zero
//! (`Octree::validate` checks it), so the blocks themselves are the record, and a file
//! cannot hide anything in its free space. A flush frees a block by zeroing it and
//! dropping it from the block list; it takes space for a new block from the first gap
//! that fits, else from the end of the words.

use crate::constants::PAGE_DWORDS;
use crate::format::block::round_up;
use crate::format::BlockRange;

/// The gaps between blocks, in dwords, each starting on a page (first fit).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct FreeList {
    /// `(start, end)` of each gap, ascending; `start` is a multiple of `PAGE_DWORDS`.
    gaps: Vec<(u32, u32)>,
    /// First page after the last block: space from here on is the open end.
    tail: u32,
}

impl FreeList {
    /// The free space around `blocks` (sorted, non-overlapping, as validation requires).
    pub fn of_blocks(blocks: &[BlockRange]) -> Self {
        let mut gaps = Vec::new();
        let mut at = 0u32;
        for b in blocks {
            if b.start > at {
                gaps.push((at, b.start));
            }
            at = round_up(b.start + b.len, PAGE_DWORDS);
        }
        Self { gaps, tail: at }
    }

    /// Take `len` dwords: the start of the first gap that holds them, or the open end.
    pub fn take(&mut self, len: u32) -> u32 {
        let need = round_up(len, PAGE_DWORDS);
        if let Some(i) = self.gaps.iter().position(|&(s, e)| e - s >= len) {
            let (s, e) = self.gaps[i];
            if s + need >= e {
                self.gaps.remove(i);
            } else {
                self.gaps[i].0 = s + need;
            }
            return s;
        }
        let s = self.tail;
        self.tail += need;
        s
    }

    /// Dwords in the gaps between blocks (the free space a repack recovers).
    pub fn free_dwords(&self) -> u64 {
        self.gaps.iter().map(|&(s, e)| (e - s) as u64).sum()
    }

    /// Where the blocks end (page-rounded).
    pub fn tail(&self) -> u32 {
        self.tail
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_fit_then_the_end() {
        let p = PAGE_DWORDS;
        let blocks = [
            BlockRange { start: 0, len: 10 },
            BlockRange { start: 3 * p, len: p + 1 },
            BlockRange { start: 6 * p, len: 5 },
        ];
        let mut f = FreeList::of_blocks(&blocks);
        assert_eq!(f.free_dwords(), 2 * p as u64 + p as u64);
        assert_eq!(f.tail(), 7 * p);
        assert_eq!(f.take(p + 1), p, "two pages fit the first gap");
        assert_eq!(f.take(10), 5 * p, "the first gap is used up");
        assert_eq!(f.take(1), 7 * p, "then the end");
        assert_eq!(f.take(3 * p), 8 * p);
        assert_eq!(f.tail(), 11 * p);
        assert_eq!(f.free_dwords(), 0);
    }
}
