//! Streaming and paging (`docs/STREAMING.md`): octrees larger than the GPU's memory.
//!
//! The bricks are the octree's own ESVO blocks (spec §4.2): relocatable, 8 KiB-aligned,
//! joined only by far pointers. A file carries a block index (`index`, the `BIDX`
//! section) so that `file` reads single blocks with positioned reads. A pool of physical
//! pages holds the resident blocks; a page table maps each virtual page (the file's dword
//! index / 2048) to a physical page or to *absent* (`pages`). The paged cast (`cast`, the
//! CPU twin of `glsl/paged_trace.comp`) resolves far pointers through it and stops a ray
//! at an absent block, naming the block. `residency` decides what to load and evict under
//! a budget (LRU, the root pinned, nearer-root first).

pub mod cast;
pub mod file;
pub mod frame;
#[cfg(feature = "vulkan")]
pub mod gpu;
pub mod index;
pub mod loader;
pub mod pages;
pub mod residency;

pub use cast::{cast_paged, PagedHit, PagedMemory, Translation};
pub use file::{write_indexed, BlockFile, BlockUnit, StreamInfo};
pub use index::{BlockEntry, BlockIndex, RecordEntry, RecordIndex, BLOCK_INDEX_TAG, RECORD_INDEX_TAG};
pub use pages::PageMap;
pub use residency::Residency;

/// Errors of streaming.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The file could not be opened or its container is malformed.
    #[error("{0}")]
    File(#[from] crate::format::file::FileError),
    /// The file has no block index.
    #[error("{0}")]
    NoIndex(String),
    /// The block index is malformed or contradicts the block table.
    #[error("bad block index: {0}")]
    Index(String),
    /// One block could not be read or failed its checksum (run time).
    #[error("block {block}: {problem}")]
    Block {
        /// The block id.
        block: u32,
        /// What went wrong.
        problem: String,
    },
    /// The budget cannot hold what must stay resident.
    #[error("{0}")]
    Budget(String),
    /// The file uses a feature streaming does not support.
    #[error("{0}")]
    Unsupported(String),
}
