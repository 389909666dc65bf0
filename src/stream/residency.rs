//! Which blocks are resident in the pool, where, and which go when room is needed: LRU
//! over the frames that used a block, with the root block and every block used by the
//! current frame pinned. Requests are served nearer-root first, then by how many rays
//! asked. GPU-free: the frame loop feeds it the feedback and applies its decisions.

use super::pages::PageMap;
use super::{StreamError, StreamInfo};
use crate::constants::PAGE_BYTES;

/// The pool's bookkeeping.
#[derive(Clone, Debug)]
pub struct Residency {
    /// The page table the kernel reads.
    pub map: PageMap,
    /// Per block: its first physical page when resident.
    slot: Vec<Option<u32>>,
    /// Per block: one more than the last frame that used it (0: never; the LRU key).
    last_used: Vec<u64>,
    /// Per block: failed to load (bad checksum, unreadable, larger than the pool); never
    /// requested again.
    bad: Vec<bool>,
    /// Per block: a load is under way.
    in_flight: Vec<bool>,
    pages: Vec<u32>,
    levels: Vec<u32>,
    /// Per physical page: which block holds it.
    owner: Vec<Option<u32>>,
}

impl Residency {
    /// An empty pool of `budget_bytes` (rounded down to whole pages) for `info`. A budget
    /// smaller than the root block is an error: the root is always resident.
    pub fn new(info: &StreamInfo, budget_bytes: u64) -> Result<Self, StreamError> {
        let pool_pages = u32::try_from(Self::pool_bytes(info, budget_bytes) / PAGE_BYTES as u64)
            .unwrap_or(u32::MAX / 2)
            .min(1 << 30);
        let root_pages = info.unit_pages(0);
        if root_pages > pool_pages {
            return Err(StreamError::Budget(format!(
                "a GPU budget of {:.3} MiB is smaller than the root block ({:.3} MiB)",
                budget_bytes as f64 / (1 << 20) as f64,
                root_pages as f64 * PAGE_BYTES as f64 / (1 << 20) as f64
            )));
        }
        let n = info.blocks.len();
        Ok(Residency {
            map: PageMap::new(&info.blocks, info.word_count, pool_pages),
            slot: vec![None; n],
            last_used: vec![0; n],
            bad: vec![false; n],
            in_flight: vec![false; n],
            pages: (0..n as u32).map(|id| info.unit_pages(id)).collect(),
            levels: info.index.entries.iter().map(|e| e.level).collect(),
            owner: vec![None; pool_pages as usize],
        })
    }

    /// Bytes of the pool a budget buys: all of it in palette mode; in the compact modes
    /// two thirds, the rest being the compact base table over the pool (4 bytes per qword
    /// slot of the pool, half its size).
    pub fn pool_bytes(info: &StreamInfo, budget_bytes: u64) -> u64 {
        match info.attributes {
            crate::format::AttributeMode::Palette => budget_bytes,
            _ => budget_bytes / 3 * 2,
        }
    }

    /// Physical pages of the pool.
    pub fn pool_pages(&self) -> u32 {
        self.owner.len() as u32
    }

    /// Blocks resident now.
    pub fn resident(&self) -> usize {
        self.slot.iter().filter(|s| s.is_some()).count()
    }

    /// Whether block `id` is resident.
    pub fn is_resident(&self, id: u32) -> bool {
        self.slot.get(id as usize).is_some_and(Option::is_some)
    }

    /// Whether block `id` failed to load.
    pub fn is_bad(&self, id: u32) -> bool {
        self.bad.get(id as usize).copied().unwrap_or(true)
    }

    /// Mark the blocks holding the physical pages `used` as used by `frame`.
    pub fn touch_pages(&mut self, used: impl IntoIterator<Item = u32>, frame: u64) {
        for p in used {
            if let Some(Some(b)) = self.owner.get(p as usize) {
                self.last_used[*b as usize] = frame + 1;
            }
        }
    }

    /// The blocks of `requests` (block id, rays that asked) worth loading, in priority
    /// order: nearer the root first, then more rays; already resident, bad or in-flight
    /// ones are dropped. Marks the result in flight.
    pub fn schedule(&mut self, requests: &[(u32, u32)]) -> Vec<u32> {
        let mut want: Vec<(u32, u32, u32)> = requests
            .iter()
            .filter(|&&(b, _)| {
                let i = b as usize;
                i < self.slot.len() && self.slot[i].is_none() && !self.bad[i] && !self.in_flight[i]
            })
            .map(|&(b, n)| (self.levels[b as usize], u32::MAX - n, b))
            .collect();
        want.sort_unstable();
        want.dedup_by_key(|w| w.2);
        want.into_iter()
            .map(|(_, _, b)| {
                self.in_flight[b as usize] = true;
                b
            })
            .collect()
    }

    /// A load of block `id` failed: it stays absent and is not requested again.
    pub fn fail(&mut self, id: u32) {
        if let Some(b) = self.bad.get_mut(id as usize) {
            *b = true;
        }
        if let Some(f) = self.in_flight.get_mut(id as usize) {
            *f = false;
        }
    }

    /// A load was dropped without a result (to be asked for again).
    pub fn cancel(&mut self, id: u32) {
        if let Some(f) = self.in_flight.get_mut(id as usize) {
            *f = false;
        }
    }

    /// Room for block `id`, evicting least recently used blocks that neither the previous
    /// frame used nor `frame` loaded (never the root). Returns the first physical page and the evicted blocks, or `None`
    /// when the pinned blocks leave no run of pages long enough (the block waits).
    pub fn place(&mut self, id: u32, frame: u64) -> Option<(u32, Vec<u32>)> {
        let need = self.pages[id as usize];
        if need > self.pool_pages() {
            self.fail(id);
            return None;
        }
        let mut evicted = Vec::new();
        loop {
            if let Some(p) = self.free_run(need) {
                self.in_flight[id as usize] = false;
                self.slot[id as usize] = Some(p);
                self.last_used[id as usize] = frame + 1;
                for k in 0..need {
                    self.owner[(p + k) as usize] = Some(id);
                }
                return Some((p, evicted));
            }
            // The least recently used block not pinned (pinned: the root, what the previous
            // frame used and what this frame loads; the current frame's use is not known
            // before it is traced).
            let victim = (1..self.slot.len())
                .filter(|&b| self.slot[b].is_some() && self.last_used[b] < frame)
                .min_by_key(|&b| (self.last_used[b], std::cmp::Reverse(self.levels[b])))?;
            self.evict(victim as u32);
            evicted.push(victim as u32);
        }
    }

    /// Apply a placement to the page table (once the block's words are on their way).
    pub fn map(&mut self, id: u32, info: &StreamInfo) {
        if let Some(p) = self.slot[id as usize] {
            self.map.map(&info.blocks[id as usize], p);
        }
    }

    fn evict(&mut self, id: u32) {
        if let Some(p) = self.slot[id as usize].take() {
            for k in 0..self.pages[id as usize] {
                self.owner[(p + k) as usize] = None;
            }
            // The page table is rebuilt from the slots below.
        }
    }

    /// Make the page table agree with the slots after evictions.
    pub fn sync_table(&mut self, info: &StreamInfo) {
        for (id, b) in info.blocks.iter().enumerate() {
            let mapped = self.map.table[(b.start / crate::constants::PAGE_DWORDS) as usize];
            let resident_here = self.slot[id].is_some_and(|p| p == mapped);
            if !resident_here && mapped & crate::constants::PAGE_ABSENT_BIT == 0 {
                self.map.unmap(b, id as u32);
            }
        }
    }

    fn free_run(&self, need: u32) -> Option<u32> {
        let mut run = 0u32;
        for (p, o) in self.owner.iter().enumerate() {
            run = if o.is_none() { run + 1 } else { 0 };
            if run == need {
                return Some(p as u32 + 1 - need);
            }
        }
        None
    }
}
