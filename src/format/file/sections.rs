//! The section codecs of format version 1: which sections an octree becomes, and how they
//! are decoded and cross-checked (against the metadata, then [`validate`]) when read.

use super::container::{
    check_crc, check_memory, corrupt, le32, read_exact_at, read_section, read_words, zeroed, ByteSource,
    Payload, Section, BLOCKS_ALIGN, R, SECTION_ALIGN, SECTION_REQUIRED,
};
use super::{ExtraSection, FileErrorKind, SectionInfo};
use crate::constants::{COMPACT_RECORD_BYTES, PAGE_DWORDS, S_MAX};
use crate::format::attrib::COMPACT6_RECORD_BYTES;
use crate::format::{
    AttributeMode, AttributeStore, BlockRange, CompactAttributes, Cube, Octree, OctreeStats,
};
use serde::{Deserialize, Serialize};

/// A longer metadata section is corruption (a real one holds a few hundred bytes and the
/// source name and build options).
const MAX_METADATA_BYTES: u64 = 16 << 20;

/// Section tags of format version 1.
pub mod tag {
    /// JSON metadata (depth, cube, stats, ...).
    pub const METADATA: [u8; 4] = *b"META";
    /// `Octree::words`, verbatim.
    pub const BLOCKS: [u8; 4] = *b"BLKS";
    /// Block table: `(start, len)` u32 pairs in dwords.
    pub const BLOCK_TABLE: [u8; 4] = *b"BTAB";
    /// Compact attributes: base array, one u32 per qword slot of the words.
    pub const COMPACT_BASE: [u8; 4] = *b"CBAS";
    /// Compact attributes: 5-byte records.
    pub const COMPACT_RECORDS: [u8; 4] = *b"CREC";
    /// `compact6` attributes: 6-byte records (beside `CBAS`).
    pub const COMPACT6_RECORDS: [u8; 4] = *b"CRE6";
    /// SVDAG header (spec §11, `crate::dag::file`); its presence marks an SVDAG file.
    pub const DAG_HEADER: [u8; 4] = *b"DAGH";
    /// SVDAG node words, layout without prefix counts (read only, converted on load).
    pub const DAG_NODES: [u8; 4] = *b"DAGN";
    /// SVDAG node words with per-child prefix leaf counts (spec §11.1).
    pub const DAG_PREFIX_NODES: [u8; 4] = *b"DAGP";
    /// SVDAG palette colours, one u32 per leaf.
    pub const DAG_COLORS: [u8; 4] = *b"DCOL";
    /// SVDAG palette normals, one u32 per leaf.
    pub const DAG_NORMALS: [u8; 4] = *b"DNRM";
    /// SVDAG compact records, 5 bytes per leaf.
    pub const DAG_RECORDS: [u8; 4] = *b"DREC";
}

/// Every tag this build understands.
pub(super) const KNOWN: [[u8; 4]; 12] = [
    tag::METADATA,
    tag::BLOCKS,
    tag::BLOCK_TABLE,
    tag::COMPACT_BASE,
    tag::COMPACT_RECORDS,
    tag::COMPACT6_RECORDS,
    tag::DAG_HEADER,
    tag::DAG_NODES,
    tag::DAG_PREFIX_NODES,
    tag::DAG_COLORS,
    tag::DAG_NORMALS,
    tag::DAG_RECORDS,
];

/// A readable name of a section tag for messages.
pub fn section_name(t: [u8; 4]) -> String {
    match t {
        tag::METADATA => "metadata".into(),
        tag::BLOCKS => "blocks".into(),
        tag::BLOCK_TABLE => "block table".into(),
        tag::COMPACT_BASE => "compact base".into(),
        tag::COMPACT_RECORDS => "compact records".into(),
        tag::COMPACT6_RECORDS => "compact6 records".into(),
        tag::DAG_HEADER => "dag header".into(),
        tag::DAG_NODES => "dag nodes".into(),
        tag::DAG_PREFIX_NODES => "dag prefix nodes".into(),
        tag::DAG_COLORS => "dag colors".into(),
        tag::DAG_NORMALS => "dag normals".into(),
        tag::DAG_RECORDS => "dag records".into(),
        other => {
            if other.iter().all(|b| b.is_ascii_graphic()) {
                String::from_utf8_lossy(&other).into_owned()
            } else {
                format!("{:02x}{:02x}{:02x}{:02x}", other[0], other[1], other[2], other[3])
            }
        }
    }
}

/// Alignment of a section's offset: the blocks start on a page so that a mapping of the
/// file can be bound as it is.
pub(super) fn section_align(t: [u8; 4]) -> u64 {
    if t == tag::BLOCKS {
        BLOCKS_ALIGN
    } else {
        SECTION_ALIGN
    }
}

/// The metadata section (JSON). Field names are part of the format.
#[derive(Serialize, Deserialize)]
struct Metadata {
    format: String,
    depth: u32,
    cube: Cube,
    root: u32,
    word_count: u64,
    block_count: u64,
    attributes: AttributeMode,
    has_contours: bool,
    stats: OctreeStats,
    source: String,
    /// The build options as the builder wrote them (a JSON text, kept verbatim).
    build_options: String,
    /// Compact records, present in compact and compact6 mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    compact_records: Option<u64>,
    /// Program that wrote the file (informative).
    #[serde(default)]
    writer: String,
}

// ---------------------------------------------------------------------------------------
// Encoding

/// The sections of `octree` in file order, then `extra` (tags already checked).
pub(super) fn encode<'a>(octree: &'a Octree, extra: &[ExtraSection]) -> std::io::Result<Vec<Section<'a>>> {
    let meta = Metadata {
        format: "esvo".into(),
        depth: octree.depth,
        cube: octree.cube,
        root: octree.root,
        word_count: octree.words.len() as u64,
        block_count: octree.blocks.len() as u64,
        attributes: octree.attributes.mode(),
        has_contours: octree.has_contours,
        stats: octree.stats.clone(),
        source: octree.source.clone(),
        build_options: octree.build_options.clone(),
        compact_records: octree.attributes.compact_base().map(|(_, n)| n as u64),
        writer: format!("esvo {}", env!("CARGO_PKG_VERSION")),
    };
    let meta_json = serde_json::to_vec_pretty(&meta).map_err(std::io::Error::other)?;
    let mut btab = Vec::with_capacity(octree.blocks.len() * 8);
    for b in &octree.blocks {
        btab.extend_from_slice(&b.start.to_le_bytes());
        btab.extend_from_slice(&b.len.to_le_bytes());
    }
    let required = |tag, payload| Section { tag, flags: SECTION_REQUIRED, payload };
    let mut sections = vec![
        required(tag::METADATA, Payload::Bytes(meta_json)),
        required(tag::BLOCK_TABLE, Payload::Bytes(btab)),
        required(tag::BLOCKS, Payload::Words(&octree.words)),
    ];
    match &octree.attributes {
        AttributeStore::Palette => {}
        AttributeStore::Compact(c) => {
            sections.push(required(tag::COMPACT_BASE, Payload::Words(&c.base)));
            sections.push(required(tag::COMPACT_RECORDS, Payload::Records(c.records.as_flattened())));
        }
        AttributeStore::Compact6(c) => {
            sections.push(required(tag::COMPACT_BASE, Payload::Words(&c.base)));
            sections.push(required(tag::COMPACT6_RECORDS, Payload::Records(c.records.as_flattened())));
        }
    }
    for e in extra {
        let flags = if e.required { SECTION_REQUIRED } else { 0 };
        sections.push(Section { tag: e.tag, flags, payload: Payload::Bytes(e.data.clone()) });
    }
    Ok(sections)
}

/// Structural consistency of an octree; the reader applies the same rules to what it
/// decodes, so a file the writer accepts always reads back.
pub(super) fn validate(o: &Octree) -> Result<(), String> {
    let nwords = o.words.len() as u64;
    if o.depth == 0 || o.depth > S_MAX {
        return Err(format!("depth {} is out of range (1..={S_MAX})", o.depth));
    }
    if !(o.cube.size.is_finite() && o.cube.size > 0.0 && o.cube.origin.iter().all(|v| v.is_finite())) {
        return Err(format!("world cube {:?} is not finite with a positive size", o.cube));
    }
    if o.blocks.is_empty() {
        return Err("no blocks".into());
    }
    let mut prev_end = 0u64;
    for (i, b) in o.blocks.iter().enumerate() {
        let (start, end) = (b.start as u64, b.start as u64 + b.len as u64);
        if b.start % PAGE_DWORDS != 0 {
            return Err(format!("block {i} starts at dword {} (not a multiple of {PAGE_DWORDS})", b.start));
        }
        if b.len == 0 || end > nwords {
            return Err(format!("block {i} (dwords {start}..{end}) lies outside the {nwords} words"));
        }
        if start < prev_end {
            return Err(format!("block {i} starts at dword {start}, inside the previous block"));
        }
        prev_end = end;
    }
    let b0 = o.blocks[0];
    let root = o.root as u64;
    if !root.is_multiple_of(2) || root < b0.start as u64 || root + 2 > b0.start as u64 + b0.len as u64 {
        return Err(format!("root dword {root} is not an even dword inside block 0"));
    }
    if let Some((base, nrec)) = o.attributes.compact_base() {
        let slots = nwords.div_ceil(2);
        if base.len() as u64 != slots {
            return Err(format!(
                "compact base has {} entries, the words have {slots} qword slots",
                base.len()
            ));
        }
        let nrec = nrec as u64;
        if let Some((i, &b)) = base.iter().enumerate().find(|(_, &b)| b != u32::MAX && b as u64 >= nrec) {
            return Err(format!("compact base[{i}] = {b} points past the {nrec} records"));
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// Decoding

/// Decode the octree from the checked section table of `src`.
pub(super) fn decode(src: &mut dyn ByteSource, sections: &[SectionInfo]) -> R<Octree> {
    let find = |t: [u8; 4]| sections.iter().find(|s| s.tag == t);
    let need = |t: [u8; 4]| find(t).ok_or_else(|| FileErrorKind::MissingSection(section_name(t)));

    // Each section is read once into its destination and checked there. Sizes come from
    // the metadata and are checked against it before anything large is allocated.
    let meta_sec = need(tag::METADATA)?;
    if meta_sec.length > MAX_METADATA_BYTES {
        return corrupt(format!(
            "metadata section has {} bytes (at most {MAX_METADATA_BYTES})",
            meta_sec.length
        ));
    }
    let meta_bytes = read_section(src, meta_sec)?;
    let meta: Metadata =
        serde_json::from_slice(&meta_bytes).map_err(|e| FileErrorKind::Metadata(e.to_string()))?;
    drop(meta_bytes);
    if meta.format != "esvo" {
        return Err(FileErrorKind::Metadata(format!("format is {:?}, expected \"esvo\"", meta.format)));
    }
    let btab_sec = need(tag::BLOCK_TABLE)?;
    if btab_sec.length % 8 != 0 {
        return corrupt(format!("block table has {} bytes, not a multiple of 8", btab_sec.length));
    }
    if btab_sec.length / 8 != meta.block_count {
        return corrupt(format!(
            "block table has {} blocks, metadata says {}",
            btab_sec.length / 8,
            meta.block_count
        ));
    }
    let blks_sec = need(tag::BLOCKS)?;
    if blks_sec.length % 4 != 0 || blks_sec.length / 4 != meta.word_count {
        return corrupt(format!(
            "blocks section has {} bytes, metadata says {} words",
            blks_sec.length, meta.word_count
        ));
    }
    let mut budget = btab_sec.length + blks_sec.length;
    let compact_secs = match meta.attributes {
        AttributeMode::Palette => None,
        AttributeMode::Compact | AttributeMode::Compact6 => {
            let (rec_tag, rec_bytes) = match meta.attributes {
                AttributeMode::Compact6 => (tag::COMPACT6_RECORDS, COMPACT6_RECORD_BYTES as u64),
                _ => (tag::COMPACT_RECORDS, COMPACT_RECORD_BYTES as u64),
            };
            let (base, rec) = (need(tag::COMPACT_BASE)?, need(rec_tag)?);
            let slots = meta.word_count.div_ceil(2);
            if base.length != 4 * slots {
                return corrupt(format!(
                    "compact base section has {} bytes, the {} words need {}",
                    base.length,
                    meta.word_count,
                    4 * slots
                ));
            }
            let want = meta.compact_records.map(|n| n.saturating_mul(rec_bytes));
            if want != Some(rec.length) {
                return corrupt(format!(
                    "{} section has {} bytes, metadata says {:?} records of {rec_bytes} bytes",
                    rec.name, rec.length, meta.compact_records
                ));
            }
            budget += base.length + rec.length;
            Some((base, rec))
        }
    };
    check_memory("the octree", budget)?;
    let btab = read_section(src, btab_sec)?;
    let blocks: Vec<BlockRange> =
        btab.chunks_exact(8).map(|c| BlockRange { start: le32(c, 0), len: le32(c, 4) }).collect();
    drop(btab);
    if blocks.len() as u64 != meta.block_count {
        return corrupt(format!(
            "block table has {} blocks, metadata says {}",
            blocks.len(),
            meta.block_count
        ));
    }
    let words = read_words(src, blks_sec)?;
    if words.len() as u64 != meta.word_count {
        return corrupt(format!(
            "blocks section has {} words, metadata says {}",
            words.len(),
            meta.word_count
        ));
    }
    let attributes = match compact_secs {
        None => AttributeStore::Palette,
        Some((base_sec, rec_sec)) => {
            let base = read_words(src, base_sec)?;
            let store = if meta.attributes == AttributeMode::Compact6 {
                AttributeStore::Compact6(CompactAttributes { base, records: read_records(src, rec_sec)? })
            } else {
                AttributeStore::Compact(CompactAttributes { base, records: read_records(src, rec_sec)? })
            };
            let n = store.compact_base().map(|(_, n)| n as u64);
            if meta.compact_records != n {
                return corrupt(format!(
                    "{} section has {n:?} records, metadata says {:?}",
                    rec_sec.name, meta.compact_records
                ));
            }
            store
        }
    };
    let octree = Octree {
        words,
        blocks,
        root: meta.root,
        depth: meta.depth,
        cube: meta.cube,
        attributes,
        has_contours: meta.has_contours,
        stats: meta.stats,
        source: meta.source,
        build_options: meta.build_options,
    };
    validate(&octree).map_err(FileErrorKind::Corrupt)?;
    Ok(octree)
}

/// A compact records section (`N`-byte records), read straight into its records.
fn read_records<const N: usize>(src: &mut dyn ByteSource, s: &SectionInfo) -> R<Vec<[u8; N]>>
where
    [u8; N]: Default,
{
    let what = format!("section '{}'", s.name);
    let mut records: Vec<[u8; N]> = zeroed((s.length / N as u64) as usize, &what)?;
    read_exact_at(src, s.offset, records.as_flattened_mut(), &what)?;
    check_crc(s, records.as_flattened())?;
    Ok(records)
}
