//! An `.esvo` file opened for streaming: the container, the metadata, the block table and
//! the block index are read and checked; the blocks themselves are read one at a time with
//! positioned reads, each checked against its CRC-32. The file is never read whole.

use super::index::{base_slots, BlockIndex, RecordIndex, BLOCK_INDEX_TAG, RECORD_INDEX_TAG};
use super::StreamError;
use crate::constants::PAGE_BYTES;
use crate::format::file::{
    read_container, read_section, tag, ExtraSection, FileError, FileErrorKind, FileSource,
};
use crate::format::{AttributeMode, BlockRange, Cube, ValidOctree};
use serde::Deserialize;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

/// The metadata fields streaming needs (the rest of `META` is ignored here).
#[derive(Deserialize)]
struct Meta {
    depth: u32,
    cube: Cube,
    root: u32,
    word_count: u64,
    block_count: u64,
    attributes: AttributeMode,
    has_contours: bool,
    #[serde(default)]
    source: String,
    #[serde(default)]
    compact_records: Option<u64>,
}

/// What a streamed octree is, without its words.
#[derive(Clone, Debug, PartialEq)]
pub struct StreamInfo {
    /// Levels below the root.
    pub depth: u32,
    /// World cube mapped onto [1,2)^3.
    pub cube: Cube,
    /// Dword of the root descriptor (in block 0).
    pub root: u32,
    /// Dwords of the whole `BLKS` section (the virtual address space).
    pub word_count: u64,
    /// Whether descriptors carry contours.
    pub has_contours: bool,
    /// Where the voxels came from (scene name or input file).
    pub source: String,
    /// The blocks, as `BTAB` lists them.
    pub blocks: Vec<BlockRange>,
    /// Their index entries.
    pub index: BlockIndex,
    /// How attributes are stored.
    pub attributes: AttributeMode,
    /// In the compact modes: each block's `CBAS` slice and record run (`BREC`).
    pub records: Option<RecordIndex>,
}

impl StreamInfo {
    /// Bytes of one compact record (0 in palette mode).
    pub fn record_bytes(&self) -> u32 {
        match self.attributes {
            AttributeMode::Palette => 0,
            AttributeMode::Compact => crate::constants::COMPACT_RECORD_BYTES,
            AttributeMode::Compact6 => 6,
        }
    }

    /// Pool pages block `id` takes: its words and, in the compact modes, its record run,
    /// which follows the words in the pool (with room to start it on a record boundary of
    /// the pool's bytes, and a word of slack).
    pub fn unit_pages(&self, id: u32) -> u32 {
        let Some(b) = self.blocks.get(id as usize) else { return 0 };
        let rb = self.record_bytes() as u64;
        let count = self.records.as_ref().and_then(|r| r.entries.get(id as usize)).map_or(0, |e| e.count);
        if count == 0 {
            return super::pages::block_pages(b);
        }
        let bytes = 4 * b.len as u64 + rb * count as u64 + rb + 8;
        u32::try_from(bytes.div_ceil(PAGE_BYTES as u64)).unwrap_or(u32::MAX / 2)
    }

    /// Bytes block `id` brings into the pool: its words and, in the compact modes, its
    /// `CBAS` slice and its records.
    pub fn unit_bytes(&self, id: u32) -> u64 {
        let Some(b) = self.blocks.get(id as usize) else { return 0 };
        let words = 4 * b.len as u64;
        match self.records.as_ref().and_then(|r| r.entries.get(id as usize)) {
            Some(e) => words + 4 * base_slots(b).len() as u64 + self.record_bytes() as u64 * e.count as u64,
            None => words,
        }
    }
}

/// A block as read from the file: its words and, in the compact modes, its `CBAS` slice
/// and record bytes.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct BlockUnit {
    /// The block's words.
    pub words: Vec<u32>,
    /// Its `CBAS` entries (record indices of the file), one per qword slot.
    pub base: Vec<u32>,
    /// Its record run's bytes.
    pub records: Vec<u8>,
}

impl BlockUnit {
    /// Host bytes it holds.
    pub fn bytes(&self) -> u64 {
        4 * (self.words.len() + self.base.len()) as u64 + self.records.len() as u64
    }
}

/// An `.esvo` file with a block index, read block by block.
pub struct BlockFile {
    path: PathBuf,
    file: std::fs::File,
    blks_offset: u64,
    /// Byte offsets of `CBAS` and of the record section (compact modes).
    compact_offsets: Option<(u64, u64)>,
    info: StreamInfo,
}

/// Write `octree` to `path` with its block index (the `BIDX` section).
pub fn write_indexed(octree: &ValidOctree, path: &Path) -> Result<BlockIndex, StreamError> {
    let index = BlockIndex::build(octree)?;
    let mut extra = vec![ExtraSection { tag: BLOCK_INDEX_TAG, required: false, data: index.encode() }];
    if let Some(records) = RecordIndex::build(octree) {
        extra.push(ExtraSection { tag: RECORD_INDEX_TAG, required: false, data: records.encode() });
    }
    crate::format::file::write_with_extra(octree, &extra, path)?;
    Ok(index)
}

impl BlockFile {
    /// Open `path`: checks the container (header, section table, padding), then reads
    /// `META`, `BTAB` and `BIDX` (checksums verified) and checks them against each other.
    pub fn open(path: &Path) -> Result<Self, StreamError> {
        let at = |kind| StreamError::File(FileError { path: Some(path.to_path_buf()), kind });
        let io = |op| move |source| at(FileErrorKind::Io { op, source });
        let file = std::fs::File::open(path).map_err(io("cannot open"))?;
        let meta = file.metadata().map_err(io("cannot stat"))?;
        if !meta.is_file() {
            return Err(at(FileErrorKind::NotAFile));
        }
        let mut src = FileSource { file, len: meta.len() };
        let (_, sections) = read_container(&mut src).map_err(at)?;
        let find = |t: [u8; 4]| sections.iter().find(|s| s.tag == t);
        let need = |t: [u8; 4]| {
            find(t).ok_or_else(|| at(FileErrorKind::MissingSection(crate::format::file::section_name(t))))
        };
        let meta_sec = need(tag::METADATA)?;
        if meta_sec.length > 16 << 20 {
            return Err(at(FileErrorKind::Corrupt(format!(
                "metadata section has {} bytes",
                meta_sec.length
            ))));
        }
        let meta: Meta = serde_json::from_slice(&read_section(&mut src, meta_sec).map_err(at)?)
            .map_err(|e| at(FileErrorKind::Metadata(e.to_string())))?;
        if meta.depth == 0 || meta.depth > crate::constants::S_MAX {
            return Err(at(FileErrorKind::Corrupt(format!("depth {} is out of range", meta.depth))));
        }
        let btab_sec = need(tag::BLOCK_TABLE)?;
        let blks_sec = need(tag::BLOCKS)?;
        if btab_sec.length != 8 * meta.block_count || blks_sec.length != 4 * meta.word_count {
            return Err(at(FileErrorKind::Corrupt(
                "block table or blocks section disagree with the metadata".into(),
            )));
        }
        let btab = read_section(&mut src, btab_sec).map_err(at)?;
        let le32 = |c: &[u8], i: usize| u32::from_le_bytes([c[i], c[i + 1], c[i + 2], c[i + 3]]);
        let blocks: Vec<BlockRange> =
            btab.chunks_exact(8).map(|c| BlockRange { start: le32(c, 0), len: le32(c, 4) }).collect();
        check_blocks(&blocks, meta.word_count, meta.root).map_err(|m| at(FileErrorKind::Corrupt(m)))?;
        let bidx_sec = find(BLOCK_INDEX_TAG).ok_or_else(|| {
            StreamError::NoIndex(format!(
                "{}: has no block index (write one with `esvo stream-index {} -o OUT.esvo`)",
                path.display(),
                path.display()
            ))
        })?;
        if bidx_sec.length > 24 * (blocks.len() as u64) {
            return Err(at(FileErrorKind::Corrupt("block index longer than the block table".into())));
        }
        let bidx = read_section(&mut src, bidx_sec).map_err(at)?;
        let index = BlockIndex::decode(&bidx, &blocks, blks_sec.length, meta.depth)
            .map_err(|e| at(FileErrorKind::Corrupt(e.to_string())))?;
        let (records, compact_offsets) = match meta.attributes {
            AttributeMode::Palette => (None, None),
            mode => {
                let (rec_tag, rb) = match mode {
                    AttributeMode::Compact6 => (tag::COMPACT6_RECORDS, 6u64),
                    _ => (tag::COMPACT_RECORDS, crate::constants::COMPACT_RECORD_BYTES as u64),
                };
                let base_sec = need(tag::COMPACT_BASE)?;
                let rec_sec = need(rec_tag)?;
                let count = meta.compact_records.unwrap_or(u64::MAX);
                if base_sec.length != 4 * meta.word_count.div_ceil(2)
                    || Some(rec_sec.length) != count.checked_mul(rb)
                {
                    return Err(at(FileErrorKind::Corrupt(
                        "compact base or record section disagrees with the metadata".into(),
                    )));
                }
                let brec_sec = find(RECORD_INDEX_TAG).ok_or_else(|| {
                    StreamError::NoIndex(format!(
                        "{}: has no record index (write one with `esvo stream-index {} -o OUT.esvo`)",
                        path.display(),
                        path.display()
                    ))
                })?;
                if brec_sec.length > 16 * (blocks.len() as u64) {
                    return Err(at(FileErrorKind::Corrupt(
                        "record index longer than the block table".into(),
                    )));
                }
                let brec = read_section(&mut src, brec_sec).map_err(at)?;
                let records = RecordIndex::decode(&brec, blocks.len(), count)
                    .map_err(|e| at(FileErrorKind::Corrupt(e.to_string())))?;
                (Some(records), Some((base_sec.offset, rec_sec.offset)))
            }
        };
        let info = StreamInfo {
            attributes: meta.attributes,
            records,
            depth: meta.depth,
            cube: meta.cube,
            root: meta.root,
            word_count: meta.word_count,
            has_contours: meta.has_contours,
            source: meta.source,
            blocks,
            index,
        };
        Ok(BlockFile {
            path: path.to_path_buf(),
            file: src.file,
            blks_offset: blks_sec.offset,
            compact_offsets,
            info,
        })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// What the file holds.
    pub fn info(&self) -> &StreamInfo {
        &self.info
    }

    /// Read block `id` with one positioned read and check its CRC-32. A file that shrank
    /// or changed since it was opened gives [`StreamError::Block`], never a panic.
    pub fn read_block(&self, id: u32) -> Result<Vec<u32>, StreamError> {
        let e = *self
            .info
            .index
            .entries
            .get(id as usize)
            .ok_or(StreamError::Block { block: id, problem: "no such block".into() })?;
        let fail = |problem: String| StreamError::Block { block: id, problem };
        let mut words = vec![0u32; e.length as usize / 4];
        let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut words);
        self.file
            .read_exact_at(bytes, self.blks_offset + e.offset)
            .map_err(|err| fail(format!("read failed: {err}")))?;
        let crc = crc32fast::hash(bytes);
        if crc != e.crc32 {
            return Err(fail(format!("checksum mismatch (stored {:#010x}, computed {crc:#010x})", e.crc32)));
        }
        if cfg!(target_endian = "big") {
            words.iter_mut().for_each(|w| *w = u32::from_le(*w));
        }
        Ok(words)
    }
}

impl BlockFile {
    /// Read block `id` with what it brings into the pool: its words
    /// ([`BlockFile::read_block`]) and, in the compact modes, its `CBAS` slice and record
    /// run, each with one positioned read checked against its CRC-32 in `BREC`.
    pub fn read_unit(&self, id: u32) -> Result<BlockUnit, StreamError> {
        let words = self.read_block(id)?;
        let (Some((base_at, rec_at)), Some(records)) = (self.compact_offsets, &self.info.records) else {
            return Ok(BlockUnit { words, ..Default::default() });
        };
        let fail = |problem: String| StreamError::Block { block: id, problem };
        let (b, e) = match (self.info.blocks.get(id as usize), records.entries.get(id as usize)) {
            (Some(b), Some(e)) => (b, *e),
            _ => return Err(fail("no such block".into())),
        };
        let slots = base_slots(b);
        let mut base = vec![0u32; slots.len()];
        let bytes: &mut [u8] = bytemuck::cast_slice_mut(&mut base);
        self.file
            .read_exact_at(bytes, base_at + 4 * slots.start as u64)
            .map_err(|err| fail(format!("compact base read failed: {err}")))?;
        let crc = crc32fast::hash(bytes);
        if crc != e.base_crc32 {
            return Err(fail(format!(
                "compact base checksum mismatch (stored {:#010x}, computed {crc:#010x})",
                e.base_crc32
            )));
        }
        if cfg!(target_endian = "big") {
            base.iter_mut().for_each(|w| *w = u32::from_le(*w));
        }
        let rb = self.info.record_bytes() as u64;
        let mut rec = vec![0u8; (rb * e.count as u64) as usize];
        self.file
            .read_exact_at(&mut rec, rec_at + rb * e.first as u64)
            .map_err(|err| fail(format!("records read failed: {err}")))?;
        let crc = crc32fast::hash(&rec);
        if crc != e.records_crc32 {
            return Err(fail(format!(
                "records checksum mismatch (stored {:#010x}, computed {crc:#010x})",
                e.records_crc32
            )));
        }
        Ok(BlockUnit { words, base, records: rec })
    }
}

/// The block table rules of `docs/FORMAT.md` §3.2, with the root in block 0.
fn check_blocks(blocks: &[BlockRange], word_count: u64, root: u32) -> Result<(), String> {
    if blocks.is_empty() {
        return Err("no blocks".into());
    }
    let mut prev_end = 0u64;
    for (i, b) in blocks.iter().enumerate() {
        let end = b.start as u64 + b.len as u64;
        if !b.start.is_multiple_of(crate::constants::PAGE_DWORDS)
            || b.len == 0
            || end > word_count
            || (b.start as u64) < prev_end
        {
            return Err(format!("block {i} (dwords {}..{end}) breaks the block table rules", b.start));
        }
        prev_end = end;
    }
    let b0 = blocks[0];
    if !root.is_multiple_of(2) || root < b0.start || root as u64 + 2 > b0.start as u64 + b0.len as u64 {
        return Err(format!("root dword {root} is not an even dword inside block 0"));
    }
    Ok(())
}
