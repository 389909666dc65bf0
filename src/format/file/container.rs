//! The container framing: header, section table, alignment padding and checksums.
//!
//! This layer knows sections only as tagged, checksummed byte ranges; what a section holds
//! is [`super::sections`]' business. Reading checks every offset and length against the
//! file size before anything is allocated.

use super::sections::{section_align, section_name, KNOWN};
use super::{FileErrorKind, SectionInfo};
use crate::constants::PAGE_BYTES;
use std::io::{Read, Seek, SeekFrom, Write};

/// The 8 magic bytes: a NUL catches C-string handling, CR LF catches line-ending
/// conversion, 0x1A (DOS end-of-file) catches text-mode reads.
pub const MAGIC: [u8; 8] = *b"ESVO\0\r\n\x1a";
/// The only format version this build reads and writes.
pub const FORMAT_VERSION: u32 = 1;
/// Size of the fixed header in bytes.
pub const HEADER_BYTES: u32 = 64;
/// Size of one section-table entry in bytes.
pub const SECTION_ENTRY_BYTES: u32 = 32;
/// Section flag: a reader that does not know the section must reject the file.
pub const SECTION_REQUIRED: u32 = 1;
/// Alignment of every section's offset.
pub const SECTION_ALIGN: u64 = 8;
/// Alignment of the `BLKS` section (one ESVO page, spec §4.8).
pub const BLOCKS_ALIGN: u64 = PAGE_BYTES as u64;
/// More sections than this is corruption (a v1 file has at most 5).
const MAX_SECTIONS: u32 = 4096;

pub(crate) type R<T> = Result<T, FileErrorKind>;

pub(crate) fn corrupt<T>(msg: impl Into<String>) -> R<T> {
    Err(FileErrorKind::Corrupt(msg.into()))
}

pub(super) fn le32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

fn le64(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(std::array::from_fn(|i| b[at + i]))
}

// ---------------------------------------------------------------------------------------
// Writing

/// What a section holds when written. Big payloads are streamed from the octree instead of
/// copied.
pub(crate) enum Payload<'a> {
    Bytes(Vec<u8>),
    Words(&'a [u32]),
    /// Attribute records, flattened (5 or 6 bytes each).
    Records(&'a [u8]),
    /// Bytes that lie elsewhere (a temporary file), copied on emit; length and CRC known
    /// beforehand.
    Streamed(Streamed<'a>),
}

/// A section's bytes read from a stream when the file is written.
pub(crate) struct Streamed<'a> {
    pub len: u64,
    pub crc: u32,
    pub reader: std::cell::RefCell<Box<dyn Read + 'a>>,
}

/// One section to write: tag, flags, alignment of its offset and payload.
pub(crate) struct Section<'a> {
    pub tag: [u8; 4],
    pub flags: u32,
    pub payload: Payload<'a>,
}

impl Section<'_> {
    fn len(&self) -> u64 {
        match &self.payload {
            Payload::Bytes(d) => d.len() as u64,
            Payload::Words(w) => w.len() as u64 * 4,
            Payload::Records(r) => <[u8]>::len(r) as u64,
            Payload::Streamed(s) => s.len,
        }
    }
    fn crc(&self) -> u32 {
        let mut h = crc32fast::Hasher::new();
        match &self.payload {
            Payload::Bytes(d) => h.update(d),
            Payload::Words(w) => for_le_chunks(w, |b| h.update(b)),
            Payload::Records(r) => h.update(r),
            Payload::Streamed(s) => return s.crc,
        }
        h.finalize()
    }
    fn emit(&self, w: &mut dyn Write) -> std::io::Result<()> {
        match &self.payload {
            Payload::Bytes(d) => w.write_all(d),
            Payload::Words(words) => {
                let mut res = Ok(());
                for_le_chunks(words, |b| {
                    if res.is_ok() {
                        res = w.write_all(b);
                    }
                });
                res
            }
            Payload::Records(r) => w.write_all(r),
            Payload::Streamed(s) => {
                let copied = std::io::copy(&mut *s.reader.borrow_mut(), w)?;
                if copied != s.len {
                    return Err(std::io::Error::other(format!(
                        "section stream gave {copied} of {} bytes",
                        s.len
                    )));
                }
                Ok(())
            }
        }
    }
}

/// Hand `words` to `f` as little-endian bytes, in chunks (no copy on little-endian hosts).
fn for_le_chunks(words: &[u32], mut f: impl FnMut(&[u8])) {
    if cfg!(target_endian = "little") {
        f(bytemuck::cast_slice(words));
    } else {
        let mut buf = Vec::with_capacity(64 * 1024);
        for chunk in words.chunks(16 * 1024) {
            buf.clear();
            chunk.iter().for_each(|w| buf.extend_from_slice(&w.to_le_bytes()));
            f(&buf);
        }
    }
}

fn align_up(v: u64, a: u64) -> u64 {
    v.div_ceil(a) * a
}

/// Write header, section table and `sections` in order, each at its alignment
/// ([`section_align`]); gaps are zero bytes.
pub(crate) fn write_container(sections: &[Section<'_>], w: &mut dyn Write) -> std::io::Result<()> {
    let table_end = HEADER_BYTES as u64 + SECTION_ENTRY_BYTES as u64 * sections.len() as u64;
    let mut offsets = Vec::with_capacity(sections.len());
    let mut pos = table_end;
    for s in sections {
        pos = align_up(pos, section_align(s.tag));
        offsets.push(pos);
        pos += s.len();
    }
    let file_size = pos;

    let mut table = Vec::with_capacity(table_end as usize - HEADER_BYTES as usize);
    for (s, &off) in sections.iter().zip(&offsets) {
        table.extend_from_slice(&s.tag);
        table.extend_from_slice(&s.flags.to_le_bytes());
        table.extend_from_slice(&off.to_le_bytes());
        table.extend_from_slice(&s.len().to_le_bytes());
        table.extend_from_slice(&s.crc().to_le_bytes());
        table.extend_from_slice(&0u32.to_le_bytes());
    }
    let mut header = Vec::with_capacity(HEADER_BYTES as usize);
    header.extend_from_slice(&MAGIC);
    header.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    header.extend_from_slice(&HEADER_BYTES.to_le_bytes());
    header.extend_from_slice(&(sections.len() as u32).to_le_bytes());
    header.extend_from_slice(&0u32.to_le_bytes()); // flags, reserved
    header.extend_from_slice(&file_size.to_le_bytes());
    header.extend_from_slice(&(HEADER_BYTES as u64).to_le_bytes()); // section table offset
    header.resize(56, 0); // reserved
    header.extend_from_slice(&crc32fast::hash(&table).to_le_bytes());
    let hcrc = crc32fast::hash(&header);
    header.extend_from_slice(&hcrc.to_le_bytes());
    debug_assert_eq!(header.len(), HEADER_BYTES as usize);

    w.write_all(&header)?;
    w.write_all(&table)?;
    let mut pos = table_end;
    for (s, &off) in sections.iter().zip(&offsets) {
        write_zeros(w, off - pos)?;
        s.emit(w)?;
        pos = off + s.len();
    }
    Ok(())
}

fn write_zeros(w: &mut dyn Write, n: u64) -> std::io::Result<()> {
    const Z: [u8; 4096] = [0; 4096];
    let mut left = n;
    while left > 0 {
        let k = left.min(Z.len() as u64) as usize;
        w.write_all(&Z[..k])?;
        left -= k as u64;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// Reading

/// Random access to the bytes being read: a slice, or a file read piece by piece so
/// that the file is never held twice in memory.
pub(crate) trait ByteSource {
    fn len(&self) -> u64;
    /// Fill `buf` from `offset`; the caller has checked the range against `len`.
    fn read_at(&mut self, offset: u64, buf: &mut [u8]) -> std::io::Result<()>;
}

impl ByteSource for &[u8] {
    fn len(&self) -> u64 {
        <[u8]>::len(self) as u64
    }
    fn read_at(&mut self, offset: u64, buf: &mut [u8]) -> std::io::Result<()> {
        let start = usize::try_from(offset).map_err(std::io::Error::other)?;
        let src = self
            .get(start..start.saturating_add(buf.len()))
            .ok_or_else(|| std::io::Error::from(std::io::ErrorKind::UnexpectedEof))?;
        buf.copy_from_slice(src);
        Ok(())
    }
}

/// A file read piece by piece.
pub(crate) struct FileSource {
    pub file: std::fs::File,
    pub len: u64,
}

impl ByteSource for FileSource {
    fn len(&self) -> u64 {
        self.len
    }
    fn read_at(&mut self, offset: u64, buf: &mut [u8]) -> std::io::Result<()> {
        self.file.seek(SeekFrom::Start(offset))?;
        self.file.read_exact(buf)
    }
}

pub(crate) fn read_exact_at(src: &mut dyn ByteSource, offset: u64, buf: &mut [u8], what: &str) -> R<()> {
    let end = offset.saturating_add(buf.len() as u64);
    if end > src.len() {
        return Err(FileErrorKind::Truncated { what: what.into(), end, len: src.len() });
    }
    src.read_at(offset, buf).map_err(|source| FileErrorKind::Io { op: "read failed", source })
}

/// Read and check the framing: magic, version, header and table checksums, every section's
/// bounds and alignment, overlaps, padding, duplicates and unknown required sections.
/// Returns the format version and the section table; no section payload is read.
pub(crate) fn read_container(src: &mut dyn ByteSource) -> R<(u32, Vec<SectionInfo>)> {
    let len = src.len();
    if len == 0 {
        return Err(FileErrorKind::Empty);
    }
    // Magic first: a file too short for it is truncated only if it starts like one.
    let mut head = vec![0u8; len.min(HEADER_BYTES as u64) as usize];
    read_exact_at(src, 0, &mut head, "header")?;
    let n = head.len().min(8);
    if head[..n] != MAGIC[..n] {
        return Err(if looks_mangled(&head) { FileErrorKind::Mangled } else { FileErrorKind::NotEsvo });
    }
    if head.len() < 12 {
        return Err(FileErrorKind::Truncated { what: "header".into(), end: HEADER_BYTES as u64, len });
    }
    // The version sits at offset 8 in every version; check it before the header layout.
    let version = le32(&head, 8);
    if version != FORMAT_VERSION {
        return Err(FileErrorKind::UnsupportedVersion { found: version, supported: FORMAT_VERSION });
    }
    if head.len() < HEADER_BYTES as usize {
        return Err(FileErrorKind::Truncated { what: "header".into(), end: HEADER_BYTES as u64, len });
    }
    let stored = le32(&head, 60);
    let computed = crc32fast::hash(&head[..60]);
    if stored != computed {
        return Err(FileErrorKind::Checksum { what: "header".into(), stored, computed });
    }
    let header_size = le32(&head, 12);
    let count = le32(&head, 16);
    let declared_size = le64(&head, 24);
    let table_off = le64(&head, 32);
    let table_crc = le32(&head, 56);
    if header_size != HEADER_BYTES {
        return corrupt(format!("header size {header_size} (version 1 has {HEADER_BYTES})"));
    }
    if count > MAX_SECTIONS {
        return corrupt(format!("{count} sections (at most {MAX_SECTIONS})"));
    }
    if table_off < HEADER_BYTES as u64 || !table_off.is_multiple_of(SECTION_ALIGN) {
        return corrupt(format!("section table at byte {table_off}"));
    }
    let table_len = count as u64 * SECTION_ENTRY_BYTES as u64;
    let table_end = table_off.saturating_add(table_len);
    if table_end > len {
        return Err(FileErrorKind::Truncated { what: "section table".into(), end: table_end, len });
    }
    let mut table = vec![0u8; table_len as usize];
    read_exact_at(src, table_off, &mut table, "section table")?;
    let computed = crc32fast::hash(&table);
    if computed != table_crc {
        return Err(FileErrorKind::Checksum { what: "section table".into(), stored: table_crc, computed });
    }

    let mut sections = Vec::with_capacity(count as usize);
    for e in table.chunks_exact(SECTION_ENTRY_BYTES as usize) {
        let t: [u8; 4] = [e[0], e[1], e[2], e[3]];
        sections.push(SectionInfo {
            tag: t,
            name: section_name(t),
            flags: le32(e, 4),
            offset: le64(e, 8),
            length: le64(e, 16),
            crc32: le32(e, 24),
        });
    }
    // Bounds, alignment, overlaps and duplicates, before anything is allocated.
    for s in &sections {
        let end = s.offset.saturating_add(s.length);
        if end > len {
            return Err(FileErrorKind::Truncated { what: format!("section '{}'", s.name), end, len });
        }
        if s.offset < table_end {
            return corrupt(format!(
                "section '{}' at byte {} overlaps the header or table",
                s.name, s.offset
            ));
        }
        let align = section_align(s.tag);
        if s.offset % align != 0 {
            return corrupt(format!("section '{}' at byte {} is not {align}-byte aligned", s.name, s.offset));
        }
    }
    if declared_size != len {
        return corrupt(format!("header says the file has {declared_size} bytes, it has {len}"));
    }
    let mut order: Vec<&SectionInfo> = sections.iter().collect();
    order.sort_by_key(|s| (s.offset, s.length));
    for w in order.windows(2) {
        if w[0].offset + w[0].length > w[1].offset {
            return corrupt(format!("sections '{}' and '{}' overlap", w[0].name, w[1].name));
        }
    }
    // Bytes outside every section are alignment padding: shorter than the alignment of
    // the section that follows (nothing follows the last one), and zero, so that no flipped
    // bit anywhere in the file goes unnoticed. The bound keeps the scan short.
    let mut cursor = table_end;
    for (from, to, align, name) in order
        .iter()
        .map(|s| (s.offset, s.offset + s.length, section_align(s.tag), format!("section '{}'", s.name)))
        .chain([(len, len, 1, "the end of the file".to_string())])
    {
        if from > cursor && from - cursor >= align {
            return corrupt(format!(
                "{} bytes of padding before {name} at byte {from} (at most {})",
                from - cursor,
                align - 1
            ));
        }
        check_zero(src, cursor, from)?;
        cursor = cursor.max(to);
    }
    for (i, s) in sections.iter().enumerate() {
        if sections[..i].iter().any(|p| p.tag == s.tag) {
            return corrupt(format!("section '{}' appears twice", s.name));
        }
        if !KNOWN.contains(&s.tag) && s.flags & SECTION_REQUIRED != 0 {
            return Err(FileErrorKind::UnknownRequired(s.name.clone()));
        }
    }
    Ok((version, sections))
}

fn check_zero(src: &mut dyn ByteSource, from: u64, to: u64) -> R<()> {
    let mut buf = [0u8; 4096];
    let mut at = from;
    while at < to {
        let k = (to - at).min(buf.len() as u64) as usize;
        read_exact_at(src, at, &mut buf[..k], "padding")?;
        if let Some(i) = buf[..k].iter().position(|&b| b != 0) {
            return corrupt(format!("non-zero padding byte at {}", at + i as u64));
        }
        at += k as u64;
    }
    Ok(())
}

/// Compare a section's bytes with the CRC-32 its table entry stores.
pub(crate) fn check_crc(s: &SectionInfo, bytes: &[u8]) -> R<()> {
    let computed = crc32fast::hash(bytes);
    if computed != s.crc32 {
        return Err(FileErrorKind::Checksum {
            what: format!("section '{}'", s.name),
            stored: s.crc32,
            computed,
        });
    }
    Ok(())
}

/// Bytes of memory the system can still give (`MemAvailable`), where it says.
fn available_memory() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib.saturating_mul(1024))
}

/// Refuse to allocate more than the machine has: a sparse file can claim terabytes of
/// sections that its length check lets through.
pub(crate) fn check_memory(what: &str, bytes: u64) -> R<()> {
    match available_memory() {
        Some(available) if bytes > available => {
            Err(FileErrorKind::Memory { what: what.into(), bytes, available })
        }
        _ => Ok(()),
    }
}

/// `n` default values, or an error instead of an abort when the allocation fails.
pub(crate) fn zeroed<T: Clone + Default>(n: usize, what: &str) -> R<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| FileErrorKind::Memory {
        what: what.into(),
        bytes: (n as u64).saturating_mul(std::mem::size_of::<T>() as u64),
        available: available_memory().unwrap_or(0),
    })?;
    v.resize(n, T::default());
    Ok(v)
}

/// A section's bytes, checksum verified.
pub(crate) fn read_section(src: &mut dyn ByteSource, s: &SectionInfo) -> R<Vec<u8>> {
    // `length` was checked against the file size (and, for the large sections, against
    // the metadata and the free memory), so this allocation is bounded by them.
    let mut buf: Vec<u8> = zeroed(s.length as usize, &format!("section '{}'", s.name))?;
    read_exact_at(src, s.offset, &mut buf, &format!("section '{}'", s.name))?;
    check_crc(s, &buf)?;
    Ok(buf)
}

/// A section of little-endian u32 words, checksum verified.
pub(crate) fn read_words(src: &mut dyn ByteSource, s: &SectionInfo) -> R<Vec<u32>> {
    if !s.length.is_multiple_of(4) {
        return corrupt(format!("section '{}' has {} bytes, not a multiple of 4", s.name, s.length));
    }
    let mut words: Vec<u32> = zeroed((s.length / 4) as usize, &format!("section '{}'", s.name))?;
    read_exact_at(src, s.offset, bytemuck::cast_slice_mut(&mut words), &format!("section '{}'", s.name))?;
    check_crc(s, bytemuck::cast_slice(&words))?;
    if cfg!(target_endian = "big") {
        words.iter_mut().for_each(|w| *w = u32::from_le(*w));
    }
    Ok(words)
}

/// Does `head` look like the magic after a text-mode transfer (CR LF → LF, LF → CR LF,
/// a stripped NUL or end-of-file byte)?
fn looks_mangled(head: &[u8]) -> bool {
    let variants: [&[u8]; 4] = [b"ESVO\0\n\x1a", b"ESVO\0\r\r\n", b"ESVO\r\n\x1a", b"ESVO\0\r\n"];
    head.starts_with(b"ESVO") && variants.iter().any(|v| head.starts_with(v))
}
