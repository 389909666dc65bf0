//! The `.esvo` file: round trips, layout, and clear errors on damaged input.

use crate::common::file as file_common;

use esvo::format::file::{self, ExtraSection, FileErrorKind, BLOCKS_ALIGN, HEADER_BYTES, MAGIC};
use esvo::format::AttributeMode;
use file_common::sample;
use rand::{Rng, SeedableRng};

fn bytes(mode: AttributeMode) -> Vec<u8> {
    file::to_bytes(&sample(mode, 1)).expect("serialise")
}

fn kind(b: &[u8]) -> FileErrorKind {
    file::read_from_bytes(b).expect_err("must fail").kind
}

/// Recompute the header and table CRCs after editing header or table fields.
fn reseal(b: &mut [u8]) {
    let count = u32::from_le_bytes(b[16..20].try_into().unwrap()) as usize;
    let table = crc32fast::hash(&b[64..64 + 32 * count]);
    b[56..60].copy_from_slice(&table.to_le_bytes());
    let h = crc32fast::hash(&b[..60]);
    b[60..64].copy_from_slice(&h.to_le_bytes());
}

#[test]
fn round_trip_in_memory_both_modes() {
    for mode in [AttributeMode::Palette, AttributeMode::Compact, AttributeMode::Compact6] {
        for seed in 0..4 {
            let o = sample(mode, seed);
            let b = file::to_bytes(&o).expect("serialise");
            let back = file::read_from_bytes(&b).expect("read back");
            assert_eq!(back, o);
        }
    }
}

#[test]
fn round_trip_through_a_file_both_modes() {
    let dir = tempfile::tempdir().expect("tempdir");
    for mode in [AttributeMode::Palette, AttributeMode::Compact] {
        let o = sample(mode, 9);
        let path = dir.path().join("x.esvo");
        file::write(&o, &path).expect("write");
        assert_eq!(std::fs::read(&path).expect("bytes"), file::to_bytes(&o).expect("bytes"));
        let (back, layout) = file::read_with_layout(&path).expect("read");
        assert_eq!(back, o);
        assert_eq!(layout.file_size, std::fs::metadata(&path).expect("stat").len());
        let blocks = layout.sections.iter().find(|s| s.name == "blocks").expect("blocks section");
        assert_eq!(blocks.offset % BLOCKS_ALIGN, 0, "blocks must start on an 8 KiB boundary");
        assert_eq!(blocks.length, o.words.len() as u64 * 4);
        // The words are in the file verbatim, little-endian, at that offset.
        let raw = std::fs::read(&path).expect("bytes");
        let at = blocks.offset as usize;
        for (i, w) in o.words.iter().enumerate().step_by(97) {
            assert_eq!(&raw[at + 4 * i..at + 4 * i + 4], &w.to_le_bytes());
        }
        let names: Vec<&str> = layout.sections.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names.contains(&"compact base"), mode == AttributeMode::Compact);
        // Only the output file is left in the folder (no temporary).
        assert_eq!(std::fs::read_dir(dir.path()).expect("ls").count(), 1);
    }
}

#[test]
fn every_prefix_is_a_truncation_error() {
    for mode in [AttributeMode::Palette, AttributeMode::Compact, AttributeMode::Compact6] {
        let b = bytes(mode);
        assert!(matches!(kind(&[]), FileErrorKind::Empty));
        for n in 1..b.len() {
            match kind(&b[..n]) {
                FileErrorKind::Truncated { len, .. } => assert_eq!(len, n as u64),
                other => panic!("prefix {n}: expected a truncation, got {other}"),
            }
        }
    }
    // The message names the section and both sizes.
    let b = bytes(AttributeMode::Palette);
    let msg = file::read_from_bytes(&b[..b.len() - 3]).expect_err("truncated").to_string();
    assert!(msg.contains("truncated: section 'blocks' ends at byte"), "{msg}");
    assert!(msg.contains(&format!("file has {}", b.len() - 3)), "{msg}");
}

#[test]
fn every_header_and_table_bit_flip_is_caught() {
    let b = bytes(AttributeMode::Compact);
    let count = u32::from_le_bytes(b[16..20].try_into().unwrap()) as usize;
    for bit in 0..(64 + 32 * count) * 8 {
        let mut m = b.clone();
        m[bit / 8] ^= 1 << (bit % 8);
        assert!(file::read_from_bytes(&m).is_err(), "flip of bit {bit} went unnoticed");
    }
}

#[test]
fn random_bit_flips_anywhere_are_caught() {
    let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
    for mode in [AttributeMode::Palette, AttributeMode::Compact, AttributeMode::Compact6] {
        let b = bytes(mode);
        for _ in 0..3000 {
            let mut m = b.clone();
            let bit = rng.gen_range(0..b.len() * 8);
            m[bit / 8] ^= 1 << (bit % 8);
            let e = file::read_from_bytes(&m).expect_err("flip must be caught");
            // Past the header every flip lands in a checksummed section or zero padding.
            if bit / 8 >= 64 + 32 * 5 {
                assert!(
                    matches!(e.kind, FileErrorKind::Checksum { .. } | FileErrorKind::Corrupt(_)),
                    "bit {bit}: {e}"
                );
            }
        }
    }
}

#[test]
fn wrong_version_magic_and_text_mode_damage() {
    let b = bytes(AttributeMode::Palette);
    let mut v = b.clone();
    v[8..12].copy_from_slice(&7u32.to_le_bytes());
    let msg = file::read_from_bytes(&v).expect_err("version").to_string();
    assert!(msg.contains("unsupported format version 7 (this build reads 1)"), "{msg}");

    let mut m = b.clone();
    m[..4].copy_from_slice(b"GLTF");
    assert!(matches!(kind(&m), FileErrorKind::NotEsvo));
    assert!(file::read_from_bytes(b"hello world, this is a text file\n")
        .expect_err("text")
        .to_string()
        .contains("not an .esvo file"));

    // CR LF -> LF, as a text-mode transfer does.
    let mut t = Vec::new();
    t.extend_from_slice(b"ESVO\0\n\x1a");
    t.extend_from_slice(&b[8..]);
    assert!(matches!(kind(&t), FileErrorKind::Mangled));
    assert_eq!(&b[..8], &MAGIC);
}

#[test]
fn errors_name_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let empty = dir.path().join("empty.esvo");
    std::fs::write(&empty, b"").expect("write");
    let msg = file::read(&empty).expect_err("empty").to_string();
    assert!(msg.starts_with(&empty.display().to_string()) && msg.ends_with("empty file"), "{msg}");
    let missing = dir.path().join("missing.esvo");
    let msg = file::read(&missing).expect_err("missing").to_string();
    assert!(msg.contains("missing.esvo") && msg.contains("cannot open"), "{msg}");
    assert!(!msg.contains('\n'));
    let msg = file::read(dir.path()).expect_err("a folder").to_string();
    assert!(msg.ends_with("not a regular file"), "{msg}");
}

#[test]
fn huge_lengths_are_rejected_before_allocating() {
    let b = bytes(AttributeMode::Palette);
    let count = u32::from_le_bytes(b[16..20].try_into().unwrap()) as usize;
    for i in 0..count {
        for huge in [u64::MAX, 1 << 40, u64::MAX - 7] {
            let mut m = b.clone();
            let e = 64 + 32 * i;
            m[e + 16..e + 24].copy_from_slice(&huge.to_le_bytes());
            reseal(&mut m);
            assert!(matches!(kind(&m), FileErrorKind::Truncated { .. }), "section {i}, length {huge}");
        }
    }
    let mut m = b.clone();
    m[16..20].copy_from_slice(&u32::MAX.to_le_bytes());
    reseal_header_only(&mut m);
    assert!(file::read_from_bytes(&m).is_err());
}

fn reseal_header_only(b: &mut [u8]) {
    let h = crc32fast::hash(&b[..60]);
    b[60..64].copy_from_slice(&h.to_le_bytes());
}

#[test]
fn unknown_sections_optional_skipped_required_rejected() {
    let o = sample(AttributeMode::Compact, 3);
    let opt = ExtraSection { tag: *b"XTRA", required: false, data: vec![1, 2, 3, 4, 5] };
    let b = file::to_bytes_with_extra(&o, std::slice::from_ref(&opt)).expect("serialise");
    assert_eq!(file::read_from_bytes(&b).expect("optional section is skipped"), o);
    let req = ExtraSection { required: true, ..opt };
    let b = file::to_bytes_with_extra(&o, &[req]).expect("serialise");
    let msg = file::read_from_bytes(&b).expect_err("required unknown").to_string();
    assert!(msg.contains("requires section 'XTRA'"), "{msg}");
    let clash = ExtraSection { tag: *b"BLKS", required: false, data: vec![] };
    assert!(file::to_bytes_with_extra(&o, &[clash]).is_err());
}

#[test]
fn structural_checks() {
    // Root outside the words, misaligned blocks, a short compact base: the writer refuses.
    let mut o = sample(AttributeMode::Compact, 4);
    o.root = o.words.len() as u32 + 10;
    assert!(matches!(file::to_bytes(&o).expect_err("root").kind, FileErrorKind::Invalid(_)));
    let mut o = sample(AttributeMode::Palette, 4);
    o.blocks[1].start = 2000;
    assert!(file::to_bytes(&o).is_err());
    let mut o = sample(AttributeMode::Compact, 4);
    o.attributes.compact_mut().unwrap().base.pop();
    let msg = file::to_bytes(&o).expect_err("base").to_string();
    assert!(msg.contains("compact base has"), "{msg}");

    // The same rules on read: a block table entry past the words, sealed with valid CRCs.
    let o = sample(AttributeMode::Palette, 4);
    let mut b = file::to_bytes(&o).expect("serialise");
    let (_, layout) = file::read_layout_from_bytes(&b).expect("read");
    let bt = layout.sections.iter().find(|s| s.name == "block table").expect("btab");
    let at = bt.offset as usize + 12; // block 1's len
    b[at..at + 4].copy_from_slice(&100_000u32.to_le_bytes());
    let crc = crc32fast::hash(&b[bt.offset as usize..(bt.offset + bt.length) as usize]);
    let idx = layout.sections.iter().position(|s| s.name == "block table").unwrap();
    b[64 + 32 * idx + 24..64 + 32 * idx + 28].copy_from_slice(&crc.to_le_bytes());
    reseal(&mut b);
    let msg = file::read_from_bytes(&b).expect_err("block past the words").to_string();
    assert!(msg.contains("corrupt: block 1"), "{msg}");
    assert_eq!(HEADER_BYTES, 64);
}

#[test]
fn failed_writes_leave_nothing_behind() {
    let o = sample(AttributeMode::Palette, 5);
    let dir = tempfile::tempdir().expect("tempdir");
    // Into a folder that does not exist.
    let missing = dir.path().join("no/such/folder/x.esvo");
    let msg = file::write(&o, &missing).expect_err("no folder").to_string();
    assert!(msg.contains("x.esvo"), "{msg}");
    assert!(!missing.exists());
    // Over a directory: the rename fails after the data was written; the temporary goes.
    let target = dir.path().join("occupied");
    std::fs::create_dir(&target).expect("mkdir");
    std::fs::write(target.join("keep"), b"k").expect("write");
    assert!(file::write(&o, &target).is_err());
    let left: Vec<_> =
        std::fs::read_dir(dir.path()).expect("ls").map(|e| e.expect("entry").file_name()).collect();
    assert_eq!(left, vec![std::ffi::OsString::from("occupied")], "temporary left behind");
    // An inconsistent octree is refused before anything is created.
    let mut bad = o.clone();
    bad.root = 1;
    let out = dir.path().join("bad.esvo");
    assert!(file::write(&bad, &out).is_err());
    assert!(!out.exists());
    // A failed write does not replace an existing good file.
    let good = dir.path().join("good.esvo");
    file::write(&o, &good).expect("write");
    assert!(file::write(&bad, &good).is_err());
    assert_eq!(file::read(&good).expect("still good"), o);
}

#[test]
fn built_scenes_round_trip_and_stay_valid() {
    use esvo::format::{build, BuildOptions};
    for name in esvo::scene::names() {
        for mode in [AttributeMode::Palette, AttributeMode::Compact] {
            let s = esvo::scene::by_name(name, 5).expect("scene");
            let opts = BuildOptions {
                attributes: mode,
                cube: s.cube(),
                source_name: name.into(),
                block_dwords: 256,
            };
            let o = build(s.as_ref(), &opts).expect("build");
            let b = file::to_bytes(&o).expect("serialise");
            let back = file::read_from_bytes(&b).expect("read");
            assert_eq!(back, o, "{name} {mode:?}");
            back.validate().expect("the read octree passes the format's own validation");
            assert_eq!(back.source, name);
        }
    }
}

/// The `compact6` file: its records in their own required section `CRE6` beside `CBAS`; a
/// file whose sections disagree with its mode or whose record count disagrees with the
/// metadata is refused in one line.
#[test]
fn compact6_sections_and_hostile_files() {
    let o = sample(AttributeMode::Compact6, 5);
    let b = file::to_bytes(&o).expect("serialise");
    let (back, layout) = file::read_layout_from_bytes(&b).expect("read");
    assert_eq!(back, o);
    let rec = layout.sections.iter().find(|s| s.name == "compact6 records").expect("CRE6");
    assert_eq!(rec.length, 6 * 40);
    assert!(rec.flags & 1 != 0, "CRE6 is required");
    assert!(!layout.sections.iter().any(|s| s.name == "compact records"));
    let one_line = |m: &[u8], want: &str| {
        let msg = file::read_from_bytes(m).expect_err("hostile").to_string();
        assert!(msg.contains(want) && !msg.contains('\n'), "{msg}");
    };
    // The record section under the 5-byte tag: the compact6 reader misses its section.
    let entry = 64 + 32 * layout.sections.iter().position(|s| s.name == "compact6 records").expect("index");
    let mut m = b.clone();
    m[entry..entry + 4].copy_from_slice(b"CREC");
    reseal(&mut m);
    one_line(&m, "compact6 records");
    // One record short: the section no longer matches the metadata's count.
    let mut m = b.clone();
    let len = u64::from_le_bytes(m[entry + 16..entry + 24].try_into().unwrap());
    m[entry + 16..entry + 24].copy_from_slice(&(len - 6).to_le_bytes());
    let start = rec.offset as usize;
    let crc = crc32fast::hash(&m[start..start + len as usize - 6]);
    m[entry + 24..entry + 28].copy_from_slice(&crc.to_le_bytes());
    m.truncate(start + len as usize - 6);
    let size = m.len() as u64;
    m[24..32].copy_from_slice(&size.to_le_bytes());
    reseal(&mut m);
    one_line(&m, "compact6 records section has 234 bytes, metadata says Some(40) records of 6 bytes");
    // A base entry past the records (written by hand, so the writer is asked first).
    let mut bad = o.clone();
    bad.attributes.compact6_mut().expect("compact6").base[0] = 40;
    assert!(file::to_bytes(&bad)
        .expect_err("base past the records")
        .to_string()
        .contains("points past the 40"));
}
