//! The entry points: write and serialise an octree, read a file (the container), load it
//! (read, then prove it a tree).

use super::container::{read_container, write_container, ByteSource, FileSource};
use super::sections::{decode, encode, section_name, validate, KNOWN};
use super::{ExtraSection, FileError, FileErrorKind, FileLayout};
use crate::format::{Octree, ValidOctree};
use std::io::Write;
use std::path::Path;

/// Write `octree` to `path` atomically through [`crate::output`]: the bytes go to a
/// temporary file in the same folder, which is synced and renamed over `path` (a symlink is
/// followed, permissions are kept, a device or pipe is streamed into). On any failure
/// nothing is left behind.
pub fn write(octree: &Octree, path: &Path) -> Result<(), FileError> {
    write_with_extra(octree, &[], path)
}

/// [`write()`] with extra sections after the version-1 sections (tags as in
/// [`to_bytes_with_extra`]).
pub fn write_with_extra(octree: &Octree, extra: &[ExtraSection], path: &Path) -> Result<(), FileError> {
    let err = |kind| FileError::at(Some(path), kind);
    validate(octree).map_err(|m| err(FileErrorKind::Invalid(m)))?;
    if let Some(e) = extra.iter().find(|e| KNOWN.contains(&e.tag)) {
        return Err(err(FileErrorKind::Invalid(format!(
            "extra section tag '{}' is a version-1 tag",
            section_name(e.tag)
        ))));
    }
    crate::output::write_file(path, |w| write_to(octree, extra, w)).map_err(|e| match e.kind {
        crate::output::OutputErrorKind::Io { op, source } => err(FileErrorKind::Io { op, source }),
        other => err(FileErrorKind::Output(other)),
    })
}

/// Serialise `octree` into a byte vector (the exact bytes [`write()`] puts in a file).
pub fn to_bytes(octree: &Octree) -> Result<Vec<u8>, FileError> {
    to_bytes_with_extra(octree, &[])
}

/// [`to_bytes`] with extra sections appended after the version-1 sections.
pub fn to_bytes_with_extra(octree: &Octree, extra: &[ExtraSection]) -> Result<Vec<u8>, FileError> {
    let invalid = |m| FileError::at(None, FileErrorKind::Invalid(m));
    validate(octree).map_err(invalid)?;
    if let Some(e) = extra.iter().find(|e| KNOWN.contains(&e.tag)) {
        return Err(invalid(format!("extra section tag '{}' is a version-1 tag", section_name(e.tag))));
    }
    let mut out = Vec::new();
    write_to(octree, extra, &mut out)
        .map_err(|source| FileError::at(None, FileErrorKind::Io { op: "write", source }))?;
    Ok(out)
}

fn write_to(octree: &Octree, extra: &[ExtraSection], w: &mut dyn Write) -> std::io::Result<()> {
    write_container(&encode(octree, extra)?, w)
}

/// Read an `.esvo` file and prove it a well-formed tree ([`Octree::validate`]): what every
/// host that casts rays through a file it did not make must use.
pub fn load(path: &Path) -> Result<ValidOctree, FileError> {
    let octree = read(path)?;
    octree.into_valid().map_err(|e| FileError::at(Some(path), FileErrorKind::Structure(e)))
}

/// [`load`] for a file held in memory.
pub fn load_from_bytes(bytes: &[u8]) -> Result<ValidOctree, FileError> {
    let octree = read_from_bytes(bytes)?;
    octree.into_valid().map_err(|e| FileError::at(None, FileErrorKind::Structure(e)))
}

/// Read an `.esvo` file: the container only (checksums, sections, counts). The words
/// are not proven a tree; see [`load`].
pub fn read(path: &Path) -> Result<Octree, FileError> {
    read_with_layout(path).map(|(o, _)| o)
}

/// Read an `.esvo` file and describe its sections.
pub fn read_with_layout(path: &Path) -> Result<(Octree, FileLayout), FileError> {
    let io = |op| move |source| FileError::at(Some(path), FileErrorKind::Io { op, source });
    let file = std::fs::File::open(path).map_err(io("cannot open"))?;
    let meta = file.metadata().map_err(io("cannot stat"))?;
    if !meta.is_file() {
        return Err(FileError::at(Some(path), FileErrorKind::NotAFile));
    }
    let len = meta.len();
    let mut src = FileSource { file, len };
    read_source(&mut src).map_err(|kind| FileError::at(Some(path), kind))
}

/// Decode an `.esvo` file held in memory.
pub fn read_from_bytes(bytes: &[u8]) -> Result<Octree, FileError> {
    read_layout_from_bytes(bytes).map(|(o, _)| o)
}

/// Decode an `.esvo` file held in memory and describe its sections.
pub fn read_layout_from_bytes(bytes: &[u8]) -> Result<(Octree, FileLayout), FileError> {
    let mut src = bytes;
    read_source(&mut src).map_err(|kind| FileError::at(None, kind))
}

fn read_source(src: &mut dyn ByteSource) -> Result<(Octree, FileLayout), FileErrorKind> {
    let (version, sections) = read_container(src)?;
    if sections.iter().any(|s| s.tag == super::tag::DAG_HEADER) {
        return Err(FileErrorKind::IsSvdag);
    }
    let octree = decode(src, &sections)?;
    Ok((octree, FileLayout { version, file_size: src.len(), sections }))
}
