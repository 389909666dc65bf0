//! The `.esvo` file: a versioned, checksummed container around the runtime blocks.
//!
//! Layout (all little-endian; `docs/FORMAT.md` is the normative description):
//!
//! ```text
//! 0      header (64 bytes): magic, version, header size, section count, file size, CRCs
//! 64     section table: 32 bytes per section (tag, flags, offset, length, CRC-32)
//! ...    sections, each 8-byte aligned; the `BLKS` section (Octree::words verbatim) starts
//!        at a multiple of 8 KiB so that a mapping of the file can be bound as it is.
//! ```
//!
//! Three layers: `container` frames tagged, checksummed sections; `sections` turns an
//! octree into sections and back, checking them against each other; `load` holds the entry
//! points ([`write()`], [`read`], [`load()`], ...). The reader never panics on hostile input and
//! allocates no more than the file holds (every length is checked against the file size
//! before anything is allocated).

mod container;
mod load;
mod sections;

pub(crate) use container::{
    check_crc, check_memory, corrupt, read_container, read_exact_at, read_section, read_words,
    write_container, zeroed, ByteSource, FileSource, Payload, Section, Streamed, R,
};
pub use container::{
    BLOCKS_ALIGN, FORMAT_VERSION, HEADER_BYTES, MAGIC, SECTION_ALIGN, SECTION_ENTRY_BYTES, SECTION_REQUIRED,
};
pub use load::{
    load, load_from_bytes, read, read_from_bytes, read_layout_from_bytes, read_with_layout, to_bytes,
    to_bytes_with_extra, write, write_with_extra,
};
pub use sections::{section_name, tag};

use serde::Serialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// What went wrong, without the file name (see [`FileError`]).
#[derive(Debug, thiserror::Error)]
pub enum FileErrorKind {
    /// The operating system refused an operation (`op` names it).
    #[error("{op}: {source}")]
    Io {
        /// What was being done ("cannot open", "read failed", ...).
        op: &'static str,
        /// The system's error.
        #[source]
        source: std::io::Error,
    },
    /// The file has no bytes.
    #[error("empty file")]
    Empty,
    /// The path names a folder, device or pipe.
    #[error("not a regular file")]
    NotAFile,
    /// The magic bytes are missing.
    #[error("not an .esvo file (the first 8 bytes are not the ESVO magic)")]
    NotEsvo,
    /// The magic bytes were altered by a text-mode transfer.
    #[error("not a valid .esvo file: the magic bytes look altered by a text-mode transfer (line endings or end-of-file marker)")]
    Mangled,
    /// A format version this build does not read.
    #[error("unsupported format version {found} (this build reads {supported})")]
    UnsupportedVersion {
        /// The version in the file.
        found: u32,
        /// The version this build reads.
        supported: u32,
    },
    /// A part of the file ends past the end of the file.
    #[error("truncated: {what} ends at byte {end}, file has {len}")]
    Truncated {
        /// The part (header, section table, a section).
        what: String,
        /// Where it should end.
        end: u64,
        /// The file's length.
        len: u64,
    },
    /// A stored CRC-32 does not match the bytes.
    #[error("checksum mismatch in {what} (stored {stored:#010x}, computed {computed:#010x})")]
    Checksum {
        /// The checksummed part.
        what: String,
        /// The CRC the file stores.
        stored: u32,
        /// The CRC of the bytes read.
        computed: u32,
    },
    /// A section the octree needs is absent.
    #[error("missing required section '{0}'")]
    MissingSection(String),
    /// A section marked required that this build does not know.
    #[error("requires section '{0}', which this build does not know")]
    UnknownRequired(String),
    /// The container or its sections contradict each other.
    #[error("corrupt: {0}")]
    Corrupt(String),
    /// The metadata section is not the JSON this build expects.
    #[error("bad metadata: {0}")]
    Metadata(String),
    /// The octree handed to the writer is not consistent.
    #[error("cannot write an inconsistent octree: {0}")]
    Invalid(String),
    /// The atomic output file could not be made.
    #[error("{0}")]
    Output(crate::output::OutputErrorKind),
    /// The container is sound but its words are not a well-formed tree ([`load()`]).
    #[error("invalid octree: {0}")]
    Structure(#[source] super::ValidateError),
    /// Reading would need more memory than the machine has.
    #[error("{what} needs {bytes} bytes of memory, {available} are available")]
    Memory {
        /// What would be allocated.
        what: String,
        /// How much.
        bytes: u64,
        /// What the system reports as available.
        available: u64,
    },
    #[error("an SVDAG file (spec §11), not an ESVO octree")]
    /// The file holds an SVDAG where an ESVO octree was expected.
    IsSvdag,
    #[error("an ESVO octree, not an SVDAG file (spec §11)")]
    /// The file holds an ESVO octree where an SVDAG was expected.
    NotSvdag,
    #[error("invalid SVDAG: {0}")]
    /// The SVDAG sections are malformed.
    Dag(#[source] crate::dag::DagError),
}

/// An error of reading or writing an `.esvo` file: the file and the problem, on one line.
#[derive(Debug)]
pub struct FileError {
    /// The file, or `None` for [`read_from_bytes`].
    pub path: Option<PathBuf>,
    /// The problem.
    pub kind: FileErrorKind,
}

impl fmt::Display for FileError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.path {
            Some(p) => write!(f, "{}: {}", p.display(), self.kind),
            None => write!(f, "<memory>: {}", self.kind),
        }
    }
}

impl std::error::Error for FileError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match &self.kind {
            FileErrorKind::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

impl FileError {
    pub(crate) fn at(path: Option<&Path>, kind: FileErrorKind) -> Self {
        Self { path: path.map(Path::to_path_buf), kind }
    }
}

/// One entry of the section table, as read.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct SectionInfo {
    /// Four ASCII bytes, e.g. `BLKS`.
    #[serde(serialize_with = "ser_tag")]
    pub tag: [u8; 4],
    /// Readable name (`blocks`, `metadata`, ...).
    pub name: String,
    /// Section flags ([`SECTION_REQUIRED`]).
    pub flags: u32,
    /// Byte offset of the section in the file.
    pub offset: u64,
    /// Length in bytes.
    pub length: u64,
    /// CRC-32 of the section's bytes.
    pub crc32: u32,
}

fn ser_tag<S: serde::Serializer>(t: &[u8; 4], s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&String::from_utf8_lossy(t))
}

/// The container around an octree: what `esvo info` reports besides the octree.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct FileLayout {
    /// Format version of the file.
    pub version: u32,
    /// Length of the file in bytes.
    pub file_size: u64,
    /// The section table in file order.
    pub sections: Vec<SectionInfo>,
}

/// A section other than those of version 1, for tools that attach their own data and for
/// testing forward compatibility. Tags must differ from the version-1 tags.
#[derive(Clone, Debug)]
pub struct ExtraSection {
    /// Four bytes naming the section.
    pub tag: [u8; 4],
    /// `true`: readers that do not know the tag must reject the file.
    pub required: bool,
    /// The section's bytes.
    pub data: Vec<u8>,
}
