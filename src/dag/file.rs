//! The SVDAG in the `.esvo` container (`docs/FORMAT.md`, "SVDAG sections"): the same
//! header, section table, checksums and padding rules as an octree file, with its own
//! sections. A file is an SVDAG file exactly when it has a `DAGH` section.
//!
//! | tag    | content                                                        |
//! |--------|----------------------------------------------------------------|
//! | `DAGH` | header: depth, root, leaf count, word count, attributes, cube, source name |
//! | `DAGP` | the node words (spec §11.1), u32 little-endian                 |
//! | `DCOL` | palette colours, one u32 per leaf (palette mode)                |
//! | `DNRM` | palette normals, one u32 per leaf (palette mode)                |
//! | `DREC` | compact records, 5 bytes per leaf (compact mode)               |
//!
//! A file of the earlier node layout (section `DAGN`: interior nodes without prefix
//! counts) is read too and converted ([`super::count_layout`]); only `DAGP` is written.
//!
//! [`load`] reads and validates ([`super::validate`]); every length is checked against the
//! header and the free memory before anything large is allocated.

use super::{validate, DagAttributes, Svdag};
use crate::constants::COMPACT_RECORD_BYTES;
use crate::format::file::{
    check_memory, corrupt, read_container, read_exact_at, read_section, read_words, tag, write_container,
    zeroed, ByteSource, FileError, FileErrorKind, FileLayout, FileSource, Payload, Section, SectionInfo, R,
    SECTION_REQUIRED,
};
use crate::format::{AttributeMode, Cube};
use std::io::Write;
use std::path::Path;

/// Bytes of the fixed part of the `DAGH` section.
pub const HEADER_FIXED_BYTES: usize = 48;
/// Longest source name a header may carry.
pub const MAX_SOURCE_BYTES: usize = 4096;

/// An SVDAG read from a file, with what describes it.
#[derive(Clone, Debug)]
pub struct DagFile {
    /// The validated DAG.
    pub dag: Svdag,
    /// Where the voxels came from (scene name or input file).
    pub source: String,
    /// The container.
    pub layout: FileLayout,
}

fn header_bytes(d: &Svdag, source: &str) -> Vec<u8> {
    let mut h = Vec::with_capacity(HEADER_FIXED_BYTES + source.len());
    h.extend_from_slice(&d.depth.to_le_bytes());
    h.extend_from_slice(&d.root.to_le_bytes());
    h.extend_from_slice(&d.leaf_count.to_le_bytes());
    h.extend_from_slice(&(d.words.len() as u64).to_le_bytes());
    let mode: u32 = match d.attributes {
        DagAttributes::Palette { .. } => 0,
        DagAttributes::Compact { .. } => 1,
    };
    h.extend_from_slice(&mode.to_le_bytes());
    h.extend_from_slice(&0u32.to_le_bytes());
    for v in d.cube.origin {
        h.extend_from_slice(&v.to_le_bytes());
    }
    h.extend_from_slice(&d.cube.size.to_le_bytes());
    h.extend_from_slice(source.as_bytes());
    h
}

fn write_to(d: &Svdag, source: &str, w: &mut dyn Write) -> std::io::Result<()> {
    write_nodes_as(d, source, tag::DAG_PREFIX_NODES, &d.words, w)
}

/// [`write_to`] with the node section given (the old layout's, in tests).
fn write_nodes_as(
    d: &Svdag,
    source: &str,
    nodes_tag: [u8; 4],
    nodes: &[u32],
    w: &mut dyn Write,
) -> std::io::Result<()> {
    let section = |tag, payload| Section { tag, flags: SECTION_REQUIRED, payload };
    let mut sections = vec![
        section(tag::DAG_HEADER, Payload::Bytes(header_bytes(d, source))),
        section(nodes_tag, Payload::Words(nodes)),
    ];
    match &d.attributes {
        DagAttributes::Palette { color, normal } => {
            sections.push(section(tag::DAG_COLORS, Payload::Words(color)));
            sections.push(section(tag::DAG_NORMALS, Payload::Words(normal)));
        }
        DagAttributes::Compact { records } => {
            sections.push(section(tag::DAG_RECORDS, Payload::Records(records.as_flattened())));
        }
    }
    write_container(&sections, w)
}

fn check_writable(d: &Svdag, source: &str) -> Result<(), FileErrorKind> {
    validate(d).map_err(FileErrorKind::Dag)?;
    if source.len() > MAX_SOURCE_BYTES {
        return Err(FileErrorKind::Invalid(format!(
            "source name of {} bytes (at most {MAX_SOURCE_BYTES})",
            source.len()
        )));
    }
    if !(d.cube.size.is_finite() && d.cube.size > 0.0 && d.cube.origin.iter().all(|v| v.is_finite())) {
        return Err(FileErrorKind::Invalid(format!(
            "world cube {:?} is not finite with a positive size",
            d.cube
        )));
    }
    Ok(())
}

/// Write a (valid) DAG to `path` atomically (nothing is left behind on failure).
pub fn write(d: &Svdag, path: &Path) -> Result<(), FileError> {
    write_with_source(d, "", path)
}

/// [`write`] with the name of the voxels' source in the header.
pub fn write_with_source(d: &Svdag, source: &str, path: &Path) -> Result<(), FileError> {
    let err = |kind| FileError::at(Some(path), kind);
    check_writable(d, source).map_err(err)?;
    crate::output::write_file(path, |w| write_to(d, source, w)).map_err(|e| match e.kind {
        crate::output::OutputErrorKind::Io { op, source } => err(FileErrorKind::Io { op, source }),
        other => err(FileErrorKind::Output(other)),
    })
}

/// The exact bytes [`write_with_source`] puts in a file.
pub fn to_bytes(d: &Svdag, source: &str) -> Result<Vec<u8>, FileError> {
    check_writable(d, source).map_err(|k| FileError::at(None, k))?;
    let mut out = Vec::new();
    write_to(d, source, &mut out)
        .map_err(|source| FileError::at(None, FileErrorKind::Io { op: "write", source }))?;
    Ok(out)
}

/// Whether the bytes frame as an `.esvo` container with an SVDAG header section (the
/// sections themselves are not read).
pub fn is_svdag_bytes(bytes: &[u8]) -> bool {
    let mut src = bytes;
    matches!(read_container(&mut src), Ok((_, s)) if s.iter().any(|s| s.tag == tag::DAG_HEADER))
}

/// [`is_svdag_bytes`] for a file; `false` when it cannot be read or framed (the octree
/// reader then says what is wrong).
pub fn is_svdag(path: &Path) -> bool {
    match open(path) {
        Ok(mut src) => {
            matches!(read_container(&mut src), Ok((_, s)) if s.iter().any(|s| s.tag == tag::DAG_HEADER))
        }
        Err(_) => false,
    }
}

fn open(path: &Path) -> Result<FileSource, FileError> {
    let io = |op| move |source| FileError::at(Some(path), FileErrorKind::Io { op, source });
    let file = std::fs::File::open(path).map_err(io("cannot open"))?;
    let meta = file.metadata().map_err(io("cannot stat"))?;
    if !meta.is_file() {
        return Err(FileError::at(Some(path), FileErrorKind::NotAFile));
    }
    Ok(FileSource { file, len: meta.len() })
}

/// Read an SVDAG file and validate it.
pub fn load(path: &Path) -> Result<Svdag, FileError> {
    load_file(path).map(|f| f.dag)
}

/// [`load`] with the source name and the container's sections.
pub fn load_file(path: &Path) -> Result<DagFile, FileError> {
    let mut src = open(path)?;
    decode(&mut src).map_err(|k| FileError::at(Some(path), k))
}

/// [`load_file`] for bytes held in memory.
pub fn load_from_bytes(bytes: &[u8]) -> Result<DagFile, FileError> {
    let mut src = bytes;
    decode(&mut src).map_err(|k| FileError::at(None, k))
}

fn le32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn le64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(std::array::from_fn(|i| b[at + i]))
}

fn decode(src: &mut dyn ByteSource) -> R<DagFile> {
    let (version, sections) = read_container(src)?;
    let len = src.len();
    let find = |t: [u8; 4]| sections.iter().find(|s| s.tag == t);
    let need = |t: [u8; 4]| {
        find(t).ok_or_else(|| FileErrorKind::MissingSection(crate::format::file::section_name(t)))
    };
    let Some(head_sec) = find(tag::DAG_HEADER) else {
        return Err(FileErrorKind::NotSvdag);
    };
    if head_sec.length < HEADER_FIXED_BYTES as u64
        || head_sec.length > (HEADER_FIXED_BYTES + MAX_SOURCE_BYTES) as u64
    {
        return corrupt(format!(
            "dag header has {} bytes ({HEADER_FIXED_BYTES}..={} allowed)",
            head_sec.length,
            HEADER_FIXED_BYTES + MAX_SOURCE_BYTES
        ));
    }
    let h = read_section(src, head_sec)?;
    let depth = le32(&h, 0);
    let root = le32(&h, 4);
    let leaf_count = le64(&h, 8);
    let word_count = le64(&h, 16);
    let mode = match le32(&h, 24) {
        0 => AttributeMode::Palette,
        1 => AttributeMode::Compact,
        m => return corrupt(format!("dag header: attribute mode {m} (0 palette, 1 compact)")),
    };
    if le32(&h, 28) != 0 {
        return corrupt("dag header: reserved word is not zero");
    }
    let f = |at| f32::from_le_bytes([h[at], h[at + 1], h[at + 2], h[at + 3]]);
    let cube = Cube { origin: [f(32), f(36), f(40)], size: f(44) };
    if !(cube.size.is_finite() && cube.size > 0.0 && cube.origin.iter().all(|v| v.is_finite())) {
        return corrupt(format!("dag header: world cube {cube:?} is not finite with a positive size"));
    }
    let source = String::from_utf8(h[HEADER_FIXED_BYTES..].to_vec())
        .map_err(|_| FileErrorKind::Corrupt("dag header: source name is not UTF-8".into()))?;
    if let Some(s) = sections.iter().find(|s| {
        ![
            tag::DAG_HEADER,
            tag::DAG_NODES,
            tag::DAG_PREFIX_NODES,
            tag::DAG_COLORS,
            tag::DAG_NORMALS,
            tag::DAG_RECORDS,
        ]
        .contains(&s.tag)
            && s.flags & SECTION_REQUIRED != 0
    }) {
        return corrupt(format!("section '{}' is required but has no place in an SVDAG file", s.name));
    }
    let (nodes, count_layout) = match (find(tag::DAG_PREFIX_NODES), find(tag::DAG_NODES)) {
        (Some(_), Some(_)) => {
            return corrupt("an SVDAG file has 'dag prefix nodes' or 'dag nodes', not both")
        }
        (Some(s), None) => (s, false),
        (None, Some(s)) => (s, true),
        (None, None) => {
            return Err(FileErrorKind::MissingSection(crate::format::file::section_name(
                tag::DAG_PREFIX_NODES,
            )))
        }
    };
    let expect = |s: &SectionInfo, count: u64, each: u64| -> R<()> {
        if count.checked_mul(each) != Some(s.length) {
            return corrupt(format!(
                "section '{}' has {} bytes, the header's {count} entries need {}",
                s.name,
                s.length,
                count.saturating_mul(each)
            ));
        }
        Ok(())
    };
    expect(nodes, word_count, 4)?;
    let attr_secs: Vec<&SectionInfo> = match mode {
        AttributeMode::Palette => vec![need(tag::DAG_COLORS)?, need(tag::DAG_NORMALS)?],
        AttributeMode::Compact | AttributeMode::Compact6 => vec![need(tag::DAG_RECORDS)?],
    };
    let each = if mode == AttributeMode::Palette { 4 } else { COMPACT_RECORD_BYTES as u64 };
    for s in &attr_secs {
        expect(s, leaf_count, each)?;
    }
    let wrong = match mode {
        AttributeMode::Palette => find(tag::DAG_RECORDS),
        AttributeMode::Compact | AttributeMode::Compact6 => find(tag::DAG_COLORS).or(find(tag::DAG_NORMALS)),
    };
    if let Some(s) = wrong {
        return corrupt(format!("section '{}' does not belong to a {mode:?} SVDAG", s.name));
    }
    check_memory("the SVDAG", nodes.length + attr_secs.iter().map(|s| s.length).sum::<u64>())?;
    let mut words = read_words(src, nodes)?;
    let mut root = root;
    if count_layout {
        (words, root) = super::count_layout::convert(&words, root, depth).map_err(FileErrorKind::Dag)?;
    }
    let attributes = match mode {
        AttributeMode::Palette => DagAttributes::Palette {
            color: read_words(src, attr_secs[0])?,
            normal: read_words(src, attr_secs[1])?,
        },
        AttributeMode::Compact | AttributeMode::Compact6 => {
            let s = attr_secs[0];
            let mut records: Vec<[u8; 5]> = zeroed(leaf_count as usize, "section 'dag records'")?;
            read_exact_at(src, s.offset, records.as_flattened_mut(), "section 'dag records'")?;
            crate::format::file::check_crc(s, records.as_flattened())?;
            DagAttributes::Compact { records }
        }
    };
    let dag = Svdag { words, root, depth, leaf_count, cube, attributes };
    validate(&dag).map_err(FileErrorKind::Dag)?;
    Ok(DagFile { dag, source, layout: FileLayout { version, file_size: len, sections } })
}

/// Errors of [`build_to_file`].
#[derive(Debug, thiserror::Error)]
pub enum BuildFileError {
    /// The reduction failed (the source, or a limit).
    #[error(transparent)]
    Build(#[from] super::DagError),
    /// The file could not be written.
    #[error(transparent)]
    File(#[from] FileError),
}

/// One attribute section on its way to a temporary file, with its CRC.
struct SpillFile {
    w: std::io::BufWriter<std::fs::File>,
    crc: crc32fast::Hasher,
    len: u64,
}

impl SpillFile {
    fn put(&mut self, b: &[u8]) -> std::io::Result<()> {
        self.w.write_all(b)?;
        self.crc.update(b);
        self.len += b.len() as u64;
        Ok(())
    }
}

/// The attributes of an out-of-core build: streamed to unnamed temporary files.
struct Spill {
    mode: AttributeMode,
    parts: Vec<SpillFile>,
}

impl super::build::AttributeSink for Spill {
    fn push(&mut self, a: &crate::format::Attributes) -> Result<(), super::DagError> {
        let written = match self.mode {
            AttributeMode::Palette => {
                let (c, n) = crate::format::attrib::palette_value(a);
                self.parts[0].put(&c.to_le_bytes()).and_then(|()| self.parts[1].put(&n.to_le_bytes()))
            }
            AttributeMode::Compact | AttributeMode::Compact6 => {
                self.parts[0].put(&crate::format::attrib::encode_compact(a))
            }
        };
        written.map_err(|e| {
            super::DagError::Source(format!("cannot write the attributes to a temporary file: {e}"))
        })
    }
}

/// Build an SVDAG from `src` straight into the file at `path` (atomically): only the nodes
/// are held in memory; the attributes go to unnamed temporary files next to `path` in leaf
/// order and are copied into their sections at the end. The file is the one
/// [`write_with_source`] writes for the DAG [`super::from_source`] builds.
pub fn build_to_file(
    src: &dyn crate::format::VoxelSource,
    cube: Cube,
    mode: AttributeMode,
    source: &str,
    path: &Path,
    progress: Option<&dyn crate::Progress>,
) -> Result<super::DagStats, BuildFileError> {
    use std::io::{Seek, SeekFrom};
    let err = |kind| FileError::at(Some(path), kind);
    let io = |op: &'static str| move |source| err(FileErrorKind::Io { op, source });
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    if mode == AttributeMode::Compact6 {
        return Err(super::DagError::Compact6.into());
    }
    let parts = if mode == AttributeMode::Palette { 2 } else { 1 };
    let mut spill = Spill { mode, parts: Vec::new() };
    for _ in 0..parts {
        let f = tempfile::tempfile_in(dir).map_err(io("cannot create a temporary file"))?;
        spill.parts.push(SpillFile {
            w: std::io::BufWriter::with_capacity(1 << 20, f),
            crc: Default::default(),
            len: 0,
        });
    }
    let g = super::build::reduce(src, &mut spill, progress)?;
    let mut stats = super::stats::geometry_stats(&g.words, g.root, g.depth, g.leaf_count)?;
    let mut streams = Vec::new();
    for p in spill.parts {
        let (crc, len) = (p.crc.finalize(), p.len);
        let mut f =
            p.w.into_inner()
                .map_err(|e| err(FileErrorKind::Io { op: "temporary file", source: e.into_error() }))?;
        f.seek(SeekFrom::Start(0)).map_err(io("temporary file"))?;
        stats.attribute_bytes += len;
        streams.push((f, len, crc));
    }
    let d = Svdag {
        words: g.words,
        root: g.root,
        depth: g.depth,
        leaf_count: g.leaf_count,
        cube,
        attributes: match mode {
            AttributeMode::Palette => DagAttributes::Palette { color: Vec::new(), normal: Vec::new() },
            AttributeMode::Compact | AttributeMode::Compact6 => {
                DagAttributes::Compact { records: Vec::new() }
            }
        },
    };
    if source.len() > MAX_SOURCE_BYTES
        || !(cube.size.is_finite() && cube.size > 0.0 && cube.origin.iter().all(|v| v.is_finite()))
    {
        return Err(
            err(FileErrorKind::Invalid(format!("source name or world cube {cube:?} out of range"))).into()
        );
    }
    let tags: &[[u8; 4]] = if mode == AttributeMode::Palette {
        &[tag::DAG_COLORS, tag::DAG_NORMALS]
    } else {
        &[tag::DAG_RECORDS]
    };
    crate::output::write_file(path, |w| {
        let section = |tag, payload| Section { tag, flags: SECTION_REQUIRED, payload };
        let mut sections = vec![
            section(tag::DAG_HEADER, Payload::Bytes(header_bytes(&d, source))),
            section(tag::DAG_PREFIX_NODES, Payload::Words(&d.words)),
        ];
        for (&t, (f, len, crc)) in tags.iter().zip(streams) {
            let reader: Box<dyn std::io::Read> = Box::new(std::io::BufReader::with_capacity(1 << 20, f));
            let stream = crate::format::file::Streamed { len, crc, reader: std::cell::RefCell::new(reader) };
            sections.push(section(t, Payload::Streamed(stream)));
        }
        write_container(&sections, w)
    })
    .map_err(|e| match e.kind {
        crate::output::OutputErrorKind::Io { op, source } => err(FileErrorKind::Io { op, source }),
        other => err(FileErrorKind::Output(other)),
    })?;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn old_layout_file(d: &Svdag) -> Vec<u8> {
        let (words, root) = super::super::count_layout::to_count_layout(&d.words, d.root, d.depth);
        let old = Svdag { words: words.clone(), root, ..d.clone() };
        let mut out = Vec::new();
        write_nodes_as(&old, "sphere", tag::DAG_NODES, &words, &mut out).unwrap();
        out
    }

    #[test]
    fn files_of_the_old_node_layout_still_load() {
        let scene = crate::scene::by_name("sphere", 6).unwrap();
        let d =
            super::super::from_source(scene.as_ref(), scene.cube(), AttributeMode::Palette, None).unwrap();
        let f = load_from_bytes(&old_layout_file(&d)).unwrap();
        assert_eq!(super::super::expand(&f.dag), super::super::expand(&d));
        assert_eq!(super::super::stats(&f.dag), super::super::stats(&d));
        assert!(f.layout.sections.iter().any(|s| s.tag == tag::DAG_NODES));
    }

    #[test]
    fn both_node_sections_or_none_is_an_error() {
        let scene = crate::scene::by_name("sphere", 4).unwrap();
        let d =
            super::super::from_source(scene.as_ref(), scene.cube(), AttributeMode::Compact, None).unwrap();
        let section = |tag, payload| Section { tag, flags: SECTION_REQUIRED, payload };
        let records = match &d.attributes {
            DagAttributes::Compact { records } => records.as_flattened().to_vec(),
            DagAttributes::Palette { .. } => unreachable!(),
        };
        let head = header_bytes(&d, "");
        for nodes in [vec![tag::DAG_NODES, tag::DAG_PREFIX_NODES], vec![]] {
            let mut sections = vec![section(tag::DAG_HEADER, Payload::Bytes(head.clone()))];
            for &t in &nodes {
                sections.push(section(t, Payload::Words(&d.words)));
            }
            sections.push(section(tag::DAG_RECORDS, Payload::Records(&records)));
            let mut bytes = Vec::new();
            write_container(&sections, &mut bytes).unwrap();
            let e = load_from_bytes(&bytes).unwrap_err().to_string();
            let want = if nodes.is_empty() { "dag prefix nodes" } else { "not both" };
            assert!(e.contains(want) && e.lines().count() == 1, "{e}");
        }
    }
}
