//! The page table of a pool: virtual page → physical page or absent, and back.

use super::cast::PagedMemory;
use crate::constants::{PAGE_ABSENT_BIT, PAGE_DWORDS};
use crate::format::BlockRange;

/// Block id stored in the absent entries of pages that belong to no block (hostile
/// pointers into the gaps between blocks): never requested.
pub const NO_BLOCK: u32 = !PAGE_ABSENT_BIT;

/// A page table and its reverse for a pool of `pool_pages` physical pages.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct PageMap {
    /// Per virtual page: the physical page, or `PAGE_ABSENT_BIT | block id`.
    pub table: Vec<u32>,
    /// Per physical page: the virtual page it holds, or `PAGE_ABSENT_BIT` when free.
    pub reverse: Vec<u32>,
}

/// Pages a block spans.
pub fn block_pages(b: &BlockRange) -> u32 {
    b.len.div_ceil(PAGE_DWORDS)
}

impl PageMap {
    /// Everything absent: each page of each block names its block.
    pub fn new(blocks: &[BlockRange], word_count: u64, pool_pages: u32) -> Self {
        let pages = word_count.div_ceil(PAGE_DWORDS as u64) as usize;
        let mut table = vec![PAGE_ABSENT_BIT | NO_BLOCK; pages];
        for (id, b) in blocks.iter().enumerate() {
            let first = (b.start / PAGE_DWORDS) as usize;
            for e in table.iter_mut().skip(first).take(block_pages(b) as usize) {
                *e = PAGE_ABSENT_BIT | id as u32;
            }
        }
        PageMap { table, reverse: vec![PAGE_ABSENT_BIT; pool_pages as usize] }
    }

    /// Map block `id` (`b`) at physical page `phys`.
    pub fn map(&mut self, b: &BlockRange, phys: u32) {
        let first = b.start / PAGE_DWORDS;
        for k in 0..block_pages(b) {
            self.table[(first + k) as usize] = phys + k;
            self.reverse[(phys + k) as usize] = first + k;
        }
    }

    /// Mark block `id` (`b`) absent again and free its physical pages.
    pub fn unmap(&mut self, b: &BlockRange, id: u32) {
        let first = b.start / PAGE_DWORDS;
        for k in 0..block_pages(b) {
            let e = std::mem::replace(&mut self.table[(first + k) as usize], PAGE_ABSENT_BIT | id);
            if e & PAGE_ABSENT_BIT == 0 {
                self.reverse[e as usize] = PAGE_ABSENT_BIT;
            }
        }
    }

    /// The view a paged cast reads, over `pool`.
    pub fn memory<'a>(&'a self, pool: &'a [u32]) -> PagedMemory<'a> {
        PagedMemory { pool, table: &self.table, reverse: &self.reverse }
    }
}
